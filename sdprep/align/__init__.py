"""Alignment of OSM road skeletons to a dataset's map frame, with measured residuals (SPEC 2, 5)."""

from sdprep.align.pipeline import AlignConfig, AlignResult, align_city
from sdprep.align.register import Bounds, Residual
from sdprep.align.skeleton import Skeleton, read_skeleton
from sdprep.frames.similarity import Similarity

__all__ = [
    "AlignConfig",
    "AlignResult",
    "Bounds",
    "Residual",
    "Similarity",
    "Skeleton",
    "align_city",
    "read_skeleton",
]
