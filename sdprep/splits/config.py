"""The configuration of ``sdprep split`` and the leakage report's radii, importable without numpy.

The CLI builds its options from here (``sdprep split --help`` loads no array library);
:mod:`sdprep.splits.run` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from sdprep.errors import ConfigError

#: The radii of the leakage report (metres): Lilja et al. report 5 m.
RADII_M: Final[tuple[float, ...]] = (5.0, 10.0, 50.0)


@dataclass(frozen=True)
class SplitConfig:
    """One ``sdprep split`` run.

    ``train`` / ``val``: the pair to report (official split names; default: the version's pair);
    ``pair_file``: report this split file's train / val instead; ``lilja``: Lilja et al.'s files
    (reported, and written to ``out`` as an sdprep split file); ``out``: where the disjoint pair
    (or the Lilja pair) is written; ``frame_stride``: av2 poses kept (5: 2 Hz, nuScenes' keyframe rate).
    """

    dataset: str
    dataroot: Path
    version: str | None = "v1.0-mini"
    train: str | None = None
    val: str | None = None
    pair_file: Path | None = None
    lilja: tuple[Path, ...] = ()
    out: Path | None = None
    min_distance_m: float = 50.0
    val_share: float = 0.2
    seed: int = 0
    frame_stride: int = 5
    radii_m: tuple[float, ...] = RADII_M

    def __post_init__(self) -> None:
        if not (self.min_distance_m >= 0 and math.isfinite(self.min_distance_m)):
            raise ConfigError(
                f"min_distance_m (--min-distance) must be a number >= 0 m, got {self.min_distance_m!r}"
            )
        if not 0 < self.val_share < 1:
            raise ConfigError(f"val_share (--val-share) must lie in (0, 1), got {self.val_share!r}")
        if self.frame_stride < 1:
            raise ConfigError(
                f"frame_stride (--stride) must be a whole number >= 1, got {self.frame_stride!r}"
            )


__all__ = ["RADII_M", "SplitConfig"]
