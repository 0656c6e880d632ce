"""Planar similarities in the map frame: the OSM correction of docs/contract.md section 5.

A :class:`Similarity` maps p to p' = scale * R(yaw) * p + (dx_m, dy_m), rotating about the map frame's
origin. ``a.compose(b)`` is "b, then a" (the matrix product A @ B), so
``a.compose(b).apply(p) == a.apply(b.apply(p))`` up to rounding. A rotation about another point is
built with :meth:`Similarity.about`, which returns the equivalent similarity about the origin.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sdprep.errors import ConfigError
from sdprep.frames.poses import rotation_2d

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Similarity:
    """p' = scale * R(yaw) * p + (dx_m, dy_m), rotation about the map frame's origin."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    yaw_deg: float = 0.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value):
                raise ConfigError(f"similarity {name} must be a finite number, got {value!r}")
        if not self.scale > 0:
            raise ConfigError(f"similarity scale must be > 0, got {self.scale!r}")

    @classmethod
    def about(
        cls,
        centre_xy: ArrayLike,
        yaw_deg: float,
        scale: float = 1.0,
        dx_m: float = 0.0,
        dy_m: float = 0.0,
    ) -> Similarity:
        """Rotation and scale about the point c: q = scale * R(yaw) * (p - c) + c + (dx_m, dy_m).

        ``centre_xy`` (2,) metres, map frame. Returned as the equivalent similarity about the origin
        (same yaw and scale, translation c - scale * R c + (dx_m, dy_m)).
        """
        return cls._about(centre_xy, math.radians(yaw_deg), yaw_deg, scale, dx_m, dy_m)

    @classmethod
    def about_radians(
        cls,
        centre_xy: ArrayLike,
        yaw_rad: float,
        scale: float = 1.0,
        dx_m: float = 0.0,
        dy_m: float = 0.0,
    ) -> Similarity:
        """:meth:`about` with the yaw in radians (a solver's unit); the record keeps its degrees.

        The translation is formed with R(``yaw_rad``) itself: converting to degrees and back is not
        exact in floating point.
        """
        return cls._about(centre_xy, yaw_rad, math.degrees(yaw_rad), scale, dx_m, dy_m)

    @classmethod
    def _about(
        cls, centre_xy: ArrayLike, yaw_rad: float, yaw_deg: float, scale: float, dx_m: float, dy_m: float
    ) -> Similarity:
        centre = np.asarray(centre_xy, dtype=np.float64)
        t = centre - scale * rotation_2d(yaw_rad) @ centre + np.array([dx_m, dy_m])
        return cls(float(t[0]), float(t[1]), yaw_deg, scale)

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> Similarity:
        """From a ``refinement`` object (docs/contract.md section 5); errors name a missing or unknown key."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in doc]
        unknown = sorted(set(doc) - set(names))
        if missing or unknown:
            raise ConfigError(
                f"a refinement needs the keys {', '.join(names)}; "
                f"missing {missing or 'none'}, unknown {unknown or 'none'}"
            )
        values: dict[str, float] = {}
        for n in names:
            value = doc[n]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"refinement {n} must be a number, got {value!r}")
            values[n] = float(value)
        return cls(**values)

    def to_dict(self) -> dict[str, float]:
        """The docs/contract.md section 5 ``refinement`` object."""
        return {k: float(v) for k, v in asdict(self).items()}

    def rotation(self) -> F64:
        """(2, 2) R(yaw), no scale."""
        return rotation_2d(math.radians(self.yaw_deg))

    def matrix(self) -> F64:
        """(2, 3) affine [scale * R | t]."""
        out = np.empty((2, 3))
        out[:, :2] = self.scale * self.rotation()
        out[:, 2] = (self.dx_m, self.dy_m)
        return out

    def compose(self, other: Similarity) -> Similarity:
        """``self`` after ``other``: p -> self.apply(other.apply(p)) (the matrix product self @ other)."""
        m = np.vstack([self.matrix(), [0, 0, 1]]) @ np.vstack([other.matrix(), [0, 0, 1]])
        scale = math.hypot(m[0, 0], m[1, 0])
        return Similarity(float(m[0, 2]), float(m[1, 2]), math.degrees(math.atan2(m[1, 0], m[0, 0])), scale)

    def inverse(self) -> Similarity:
        """The similarity that undoes this one: p = R(-yaw) (p' - t) / scale."""
        t = -(self.rotation().T @ np.array([self.dx_m, self.dy_m])) / self.scale
        return Similarity(float(t[0]), float(t[1]), -self.yaw_deg, 1.0 / self.scale)

    def apply(self, points: F64) -> F64:
        """Points (N, 2) -> corrected points (N, 2)."""
        m = self.matrix()
        out: F64 = np.asarray(points, dtype=np.float64) @ m[:, :2].T + m[:, 2]
        return out

    def inverse_apply(self, points: F64) -> F64:
        """The points (N, 2) that :meth:`apply` maps onto ``points``."""
        return self.inverse().apply(points)

    def rotate(self, vectors: F64) -> F64:
        """Directions (N, 2) rotated by yaw (no scale, no translation)."""
        out: F64 = np.asarray(vectors, dtype=np.float64) @ self.rotation().T
        return out

    def apply_to_geometry(self, geometry: NDArray[np.object_]) -> NDArray[np.object_]:
        """Shapely geometries transformed (vectorised)."""
        return np.asarray(shapely.transform(geometry, self.apply), dtype=object)
