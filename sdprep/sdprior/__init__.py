"""The SD prior as it really is: a seeded corruption suite of the per-sample SD polylines (torch-free).

- :mod:`sdprep.sdprior.spec`: the suite's members and magnitudes, ``parse_corruption_spec``;
- :mod:`sdprep.sdprior.polylines`: :class:`SdPolylines`, one sample's packed polylines, and
  :class:`SdBatch`, several samples' in one;
- :mod:`sdprep.sdprior.corrupt`: ``corrupt_polylines`` / ``corrupt_batch``, the pure corruption functions,
  with their keyed draws in :mod:`sdprep.sdprior.keys` and the warp field in :mod:`sdprep.sdprior.warp`;
- :mod:`sdprep.sdprior.draw`: ``draw_sd`` / ``draw_sd_batch``, the ``sd`` tile redrawn from polylines,
  the raster members' edits of a tile (``mask_tiles``, ``perturb_sd``), and ``corrupt_and_draw``, a
  batch's corrupted tiles (what the Dataset calls).

The spec's names load at once; the others (numpy, shapely, OpenCV) on first use (PEP 562), so that
``sdprep train --help`` and ``evaluate --help``, which list the suite, stay quick. docs/model.md,
"SD corruptions".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports
from sdprep.sdprior.spec import CORRUPTIONS, NAMES, SEVERITIES, CorruptionSpec, parse_corruption_spec

if TYPE_CHECKING:
    from sdprep.sdprior.corrupt import corrupt_batch, corrupt_polylines
    from sdprep.sdprior.draw import CorruptedSd, corrupt_and_draw, draw_sd, draw_sd_batch
    from sdprep.sdprior.polylines import SdBatch, SdPolylines

_LAZY = {
    "corrupt_batch": "sdprep.sdprior.corrupt",
    "corrupt_polylines": "sdprep.sdprior.corrupt",
    "draw_sd": "sdprep.sdprior.draw",
    "CorruptedSd": "sdprep.sdprior.draw",
    "corrupt_and_draw": "sdprep.sdprior.draw",
    "draw_sd_batch": "sdprep.sdprior.draw",
    "SdBatch": "sdprep.sdprior.polylines",
    "SdPolylines": "sdprep.sdprior.polylines",
}


__getattr__ = lazy_exports(__name__, _LAZY)


__all__ = [
    "CORRUPTIONS",
    "NAMES",
    "SEVERITIES",
    "CorruptedSd",
    "CorruptionSpec",
    "SdBatch",
    "SdPolylines",
    "corrupt_and_draw",
    "corrupt_batch",
    "corrupt_polylines",
    "draw_sd",
    "draw_sd_batch",
    "parse_corruption_spec",
]
