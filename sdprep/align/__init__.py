"""Alignment of OSM road skeletons to a dataset's map frame, with measured residuals.

The city-wide similarity and the local correction on top of it: docs/contract.md sections 2 and 5,
docs/align.md.

The names are loaded on first use (PEP 562), so importing one module of the package (its light
configuration, say) does not load the others' dependencies.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sdprep.align.local import GridField, LocalConfig
    from sdprep.align.pipeline import AlignConfig, AlignResult, align_city
    from sdprep.align.register import Bounds, Residual
    from sdprep.align.skeleton import Skeleton, read_skeleton
    from sdprep.frames.similarity import Similarity

_EXPORTS = {
    "GridField": "sdprep.align.local",
    "LocalConfig": "sdprep.align.local",
    "AlignConfig": "sdprep.align.pipeline",
    "AlignResult": "sdprep.align.pipeline",
    "align_city": "sdprep.align.pipeline",
    "Bounds": "sdprep.align.register",
    "Residual": "sdprep.align.register",
    "Skeleton": "sdprep.align.skeleton",
    "read_skeleton": "sdprep.align.skeleton",
    "Similarity": "sdprep.frames.similarity",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
