"""The configuration of ``sdprep align``: the run, the refinement's bounds, the local correction's fit.

Importable without the stage's array libraries (no shapely, OpenCV or pyarrow), so the CLI builds its
options and defaults from here alone; :mod:`sdprep.align.pipeline` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Final, Literal

from sdprep.errors import ConfigError
from sdprep.frames.projection import METHODS, Method

if TYPE_CHECKING:
    from sdprep.frames.similarity import Similarity

Correction = Literal["similarity", "local"]
CORRECTIONS: Final[tuple[str, ...]] = ("similarity", "local")


@dataclass(frozen=True)
class LocalConfig:
    """How the local correction is fitted; candidates of cell size and smoothness are searched."""

    cell_sizes_m: tuple[float, ...] = (50.0, 100.0, 200.0, 400.0)
    smoothness: tuple[float, ...] = (0.01, 0.1, 1.0)
    iterations: int = 4
    huber_m: float = 0.5
    max_shift_m: float = 10.0
    holdout_piece_m: float = 200.0
    max_segment_m: float = 10.0
    min_points: int = 200

    def __post_init__(self) -> None:
        if not self.cell_sizes_m or min(self.cell_sizes_m) < 10:
            raise ConfigError(
                f"local cell_sizes_m must be one or more sizes >= 10 m, got {self.cell_sizes_m}"
            )
        if not self.smoothness or min(self.smoothness) <= 0:
            raise ConfigError(f"local smoothness must be one or more values > 0, got {self.smoothness}")
        for name in ("huber_m", "max_shift_m", "holdout_piece_m", "max_segment_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"local {name} must be > 0, got {getattr(self, name)!r}")
        if self.iterations < 1:
            raise ConfigError(f"local iterations must be >= 1, got {self.iterations}")


@dataclass(frozen=True)
class Bounds:
    """The accepted range of a refinement (docs/align.md: |t| <= 30 m, |yaw| <= 2 deg, |scale - 1| <= 1 %)."""

    max_shift_m: float = 30.0
    max_yaw_deg: float = 2.0
    max_scale_dev: float = 0.01

    def violation(self, sim: Similarity) -> str | None:
        """Why ``sim`` is outside the bounds, or None."""
        if math.hypot(sim.dx_m, sim.dy_m) > self.max_shift_m:
            return f"|t| = {math.hypot(sim.dx_m, sim.dy_m):.1f} m > {self.max_shift_m} m"
        if abs(sim.yaw_deg) > self.max_yaw_deg:
            return f"|yaw| = {abs(sim.yaw_deg):.2f} deg > {self.max_yaw_deg} deg"
        if abs(sim.scale - 1) > self.max_scale_dev:
            return f"|scale - 1| = {abs(sim.scale - 1):.4f} > {self.max_scale_dev}"
        return None


@dataclass(frozen=True)
class AlignConfig:
    """One ``sdprep align`` run. ``margin_m``: how far beyond the map OSM ways are kept.

    ``correction`` says what ``refine`` fits: ``similarity`` (one per city) or ``local`` (that, then a
    smooth field on top, configured by ``local``).
    """

    dataset: str
    city: str
    dataroot: Path
    osm: Path
    out: Path
    method: Method = "mercator"
    refine: bool = False
    bounds: Bounds = field(default_factory=Bounds)
    margin_m: float = 300.0
    spacing_m: float = 2.0
    # 1.5 x the worst residual median of a real city after --refine (av2 PIT: 0.85 m; MIA 0.28 m), so an
    # aligned real city stays quiet and one left as projected (PIT: 1.34 m) is told to --refine
    warn_residual_m: float = 1.25
    correction: Correction = "local"
    local: LocalConfig = field(default_factory=LocalConfig)

    def __post_init__(self) -> None:
        if self.correction not in CORRECTIONS:
            raise ConfigError(f"unknown correction {self.correction!r}; known: {', '.join(CORRECTIONS)}")
        if self.method not in METHODS:
            raise ConfigError(f"unknown method {self.method!r}; known: {', '.join(METHODS)}")
        if not self.margin_m >= 0:
            raise ConfigError(f"margin_m must be >= 0, got {self.margin_m!r}")
        if not self.spacing_m > 0:
            raise ConfigError(f"spacing_m must be > 0, got {self.spacing_m!r}")


__all__ = ["CORRECTIONS", "AlignConfig", "Bounds", "Correction", "LocalConfig"]
