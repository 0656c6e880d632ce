"""Alignment of OSM road skeletons to a dataset's map frame, with measured residuals.

The city-wide similarity and the local correction on top of it: docs/contract.md sections 2 and 5,
docs/align.md.

The names are loaded on first use (PEP 562), so importing one module of the package (its light
configuration, say) does not load the others' dependencies.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sdprep import lazy_exports

if TYPE_CHECKING:
    from sdprep.align.config import AlignConfig, Bounds, LocalConfig
    from sdprep.align.local import GridField
    from sdprep.align.pipeline import AlignResult, align_city
    from sdprep.align.register import Residual
    from sdprep.align.skeleton import Skeleton, read_skeleton
    from sdprep.frames.similarity import Similarity

_EXPORTS = {
    "GridField": "sdprep.align.local",
    "LocalConfig": "sdprep.align.config",
    "AlignConfig": "sdprep.align.config",
    "AlignResult": "sdprep.align.pipeline",
    "align_city": "sdprep.align.pipeline",
    "Bounds": "sdprep.align.config",
    "Residual": "sdprep.align.register",
    "Skeleton": "sdprep.align.skeleton",
    "read_skeleton": "sdprep.align.skeleton",
    "Similarity": "sdprep.frames.similarity",
}

__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "AlignConfig",
    "AlignResult",
    "Bounds",
    "GridField",
    "LocalConfig",
    "Residual",
    "Similarity",
    "Skeleton",
    "align_city",
    "read_skeleton",
]
