"""Planar similarities in the map frame: the OSM correction of SPEC section 5."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.errors import ConfigError

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Similarity:
    """p' = scale * R(yaw) * p + (dx_m, dy_m), rotation about the map frame's origin."""

    dx_m: float = 0.0
    dy_m: float = 0.0
    yaw_deg: float = 0.0
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not (self.scale > 0 and all(math.isfinite(v) for v in asdict(self).values())):
            raise ConfigError(f"a similarity needs finite values and scale > 0, got {self}")

    def matrix(self) -> F64:
        """(2, 3) affine."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return np.array(
            [[self.scale * c, -self.scale * s, self.dx_m], [self.scale * s, self.scale * c, self.dy_m]]
        )

    def apply(self, points: F64) -> F64:
        """Points (N, 2) -> corrected points (N, 2)."""
        m = self.matrix()
        out: F64 = np.asarray(points, dtype=np.float64) @ m[:, :2].T + m[:, 2]
        return out

    def rotate(self, vectors: F64) -> F64:
        """Directions (N, 2) rotated by yaw (no scale, no translation)."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        out: F64 = np.asarray(vectors, dtype=np.float64) @ np.array([[c, -s], [s, c]]).T
        return out

    def apply_to_geometry(self, geometry: NDArray[np.object_]) -> NDArray[np.object_]:
        """Shapely geometries transformed (vectorised)."""
        return np.asarray(shapely.transform(geometry, self.apply), dtype=object)

    def to_dict(self) -> dict[str, float]:
        """The SPEC section 5 ``refinement`` object."""
        return {k: float(v) for k, v in asdict(self).items()}

    def inverse_apply(self, points: F64) -> F64:
        """The points (N, 2) that :meth:`apply` maps onto ``points``: R^T (p' - t) / scale."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        rot = np.array([[c, -s], [s, c]])
        out: F64 = ((np.asarray(points, dtype=np.float64) - [self.dx_m, self.dy_m]) @ rot) / self.scale
        return out
