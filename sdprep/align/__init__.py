"""Alignment of OSM road skeletons to a dataset's map frame, with measured residuals.

The city-wide similarity and the local correction on top of it: docs/contract.md sections 2 and 5,
docs/align.md.
"""

from sdprep.align.local import GridField, LocalConfig
from sdprep.align.pipeline import AlignConfig, AlignResult, align_city
from sdprep.align.register import Bounds, Residual
from sdprep.align.skeleton import Skeleton, read_skeleton
from sdprep.frames.similarity import Similarity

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
