"""The SD prior as it really is: a seeded corruption suite of the per-sample SD polylines (torch-free).

- :mod:`sdprep.sdprior.spec`: the suite's members and magnitudes, ``parse_corruption_spec``;
- :mod:`sdprep.sdprior.polylines`: :class:`SdPolylines`, one sample's packed polylines;
- :mod:`sdprep.sdprior.corrupt`: ``corrupt_polylines``, the pure corruption functions;
- :mod:`sdprep.sdprior.draw`: ``draw_sd``, the ``sd`` tile redrawn from polylines.

The spec's names load at once; the others (numpy, shapely, OpenCV) on first use (PEP 562), so that
``sdprep train --help`` and ``evaluate --help``, which list the suite, stay quick. docs/model.md,
"SD corruptions".
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports
from sdprep.sdprior.spec import CORRUPTIONS, NAMES, SEVERITIES, CorruptionSpec, parse_corruption_spec

if TYPE_CHECKING:
    from sdprep.sdprior.corrupt import corrupt_polylines
    from sdprep.sdprior.draw import draw_sd
    from sdprep.sdprior.polylines import SdPolylines

_LAZY = {
    "corrupt_polylines": "sdprep.sdprior.corrupt",
    "draw_sd": "sdprep.sdprior.draw",
    "SdPolylines": "sdprep.sdprior.polylines",
}


__getattr__ = lazy_exports(__name__, _LAZY)


__all__ = [
    "CORRUPTIONS",
    "NAMES",
    "SEVERITIES",
    "CorruptionSpec",
    "SdPolylines",
    "corrupt_polylines",
    "draw_sd",
    "parse_corruption_spec",
]
