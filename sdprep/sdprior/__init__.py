"""The SD prior as it really is: a seeded corruption suite of the per-sample SD polylines (torch-free).

- :mod:`sdprep.sdprior.spec`: the suite's members and magnitudes, ``parse_corruption_spec``;
- :mod:`sdprep.sdprior.polylines`: :class:`SdPolylines`, one sample's packed polylines;
- :mod:`sdprep.sdprior.corrupt`: ``corrupt_polylines``, the pure corruption functions;
- :mod:`sdprep.sdprior.draw`: ``draw_sd``, the ``sd`` tile redrawn from polylines.

docs/model.md, "SD corruptions".
"""

from sdprep.sdprior.corrupt import corrupt_polylines
from sdprep.sdprior.draw import draw_sd
from sdprep.sdprior.polylines import SdPolylines
from sdprep.sdprior.spec import CORRUPTIONS, NAMES, SEVERITIES, CorruptionSpec, parse_corruption_spec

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
