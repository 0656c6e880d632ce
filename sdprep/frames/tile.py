"""The ego-centred tile and its pixel grid (docs/contract.md section 3).

Ego frame: x forward, y left, metres. Column j covers x in [x_min + j*res, x_min + (j+1)*res)
(columns increase forward); row i covers y in [y_min + i*res, y_min + (i+1)*res) (rows increase to
the LEFT). Pixel centres sit at half-integers of the continuous pixel coordinates (u, v) used here:

    u = (x - x_min) / res,  v = (y - y_min) / res,  pixel (i, j) = [j, j+1) x [i, i+1) in (u, v).

OpenCV draws with pixel centres on integers, so a drawing routine passes (u - 0.5, v - 0.5).
The nuScenes devkit's ``get_map_mask`` has the same orientation with centres on integers: it
matches this grid when its patch centre is moved half a pixel forward and left
(:meth:`TileSpec.devkit_patch`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdprep.errors import ConfigError
from sdprep.frames.poses import rotation_2d

F64 = NDArray[np.float64]

# Distance bands of the BLOS-BEV paper's evaluation, on |x| in metres (paper Table 1).
DISTANCE_BANDS_M: tuple[tuple[float, float], ...] = (
    (0.0, 50.0),
    (50.0, 100.0),
    (100.0, 150.0),
    (150.0, 200.0),
)


@dataclass(frozen=True)
class TileSpec:
    """Range (metres, ego frame) and resolution of a tile. Default: 400 m x 96 m at 1 m/px (96 x 400)."""

    x_min_m: float = -200.0
    x_max_m: float = 200.0
    y_min_m: float = -48.0
    y_max_m: float = 48.0
    res_m_per_px: float = 1.0

    def __post_init__(self) -> None:
        if not (self.res_m_per_px > 0 and math.isfinite(self.res_m_per_px)):
            raise ConfigError(f"tile resolution must be a finite number > 0 m/px, got {self.res_m_per_px!r}")
        for lo, hi, axis in ((self.x_min_m, self.x_max_m, "x"), (self.y_min_m, self.y_max_m, "y")):
            if not hi > lo:
                raise ConfigError(f"tile range {axis}: max ({hi}) must exceed min ({lo})")
            n = (hi - lo) / self.res_m_per_px
            if abs(n - round(n)) > 1e-6:
                raise ConfigError(
                    f"tile range {axis} [{lo}, {hi}) is not a whole number of {self.res_m_per_px} m pixels"
                )

    @property
    def width_px(self) -> int:
        """W: number of columns (along x, forward)."""
        return round((self.x_max_m - self.x_min_m) / self.res_m_per_px)

    @property
    def height_px(self) -> int:
        """H: number of rows (along y, left)."""
        return round((self.y_max_m - self.y_min_m) / self.res_m_per_px)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return self.height_px, self.width_px

    def with_margin(self, margin_px: int) -> TileSpec:
        """The same grid grown by ``margin_px`` pixels on every side (for SD noise augmentation)."""
        if margin_px < 0:
            raise ConfigError(f"margin must be >= 0 px, got {margin_px}")
        m = margin_px * self.res_m_per_px
        return TileSpec(
            self.x_min_m - m, self.x_max_m + m, self.y_min_m - m, self.y_max_m + m, self.res_m_per_px
        )

    def ego_to_pixel(self, points_ego: ArrayLike) -> F64:
        """(N, 2) metres, ego frame -> (N, 2) continuous pixel coordinates (u=col, v=row)."""
        p = np.asarray(points_ego, dtype=np.float64)
        return np.stack(
            [(p[..., 0] - self.x_min_m) / self.res_m_per_px, (p[..., 1] - self.y_min_m) / self.res_m_per_px],
            axis=-1,
        )

    def pixel_to_ego(self, uv: ArrayLike) -> F64:
        """(N, 2) continuous pixel coordinates (u=col, v=row) -> (N, 2) metres, ego frame."""
        q = np.asarray(uv, dtype=np.float64)
        return np.stack(
            [self.x_min_m + q[..., 0] * self.res_m_per_px, self.y_min_m + q[..., 1] * self.res_m_per_px],
            axis=-1,
        )

    def pixel_centres_ego(self) -> F64:
        """(H, W, 2) ego coordinates (x, y) of every pixel centre."""
        jj, ii = np.meshgrid(np.arange(self.width_px) + 0.5, np.arange(self.height_px) + 0.5)
        return self.pixel_to_ego(np.stack([jj, ii], axis=-1))

    def column_centres_x_m(self) -> F64:
        """(W,) ego x of each column centre (for distance bands)."""
        return self.x_min_m + (np.arange(self.width_px, dtype=np.float64) + 0.5) * self.res_m_per_px

    def map_to_pixel_affine(self, pose_xy_yaw: ArrayLike) -> F64:
        """(2, 3) affine A: [u, v] = A @ [x_map, y_map, 1] for the ego pose (x, y, yaw_rad), map frame."""
        out: F64 = self.map_to_pixel_affines(np.asarray(pose_xy_yaw, dtype=np.float64).reshape(1, 3))[0]
        return out

    def map_to_pixel_affines(self, poses: ArrayLike) -> F64:
        """(n, 2, 3) the :meth:`map_to_pixel_affine` of each ego pose (n, 3), vectorised."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        rot_t = rotation_2d(p[:, 2]).transpose(0, 2, 1)  # ego_R_map
        a = np.zeros((len(p), 2, 3))
        a[:, :, :2] = rot_t / self.res_m_per_px
        shift = rot_t[:, :, 0] * p[:, :1] + rot_t[:, :, 1] * p[:, 1:2]  # ego_R_map @ (x, y)
        a[:, :, 2] = (-shift - np.array([self.x_min_m, self.y_min_m])) / self.res_m_per_px
        return a

    def devkit_patch(self, pose_xy_yaw: ArrayLike) -> tuple[tuple[float, float, float, float], float]:
        """``(patch_box, patch_angle_deg)`` for the devkit's ``get_map_mask`` that reproduces this grid.

        The tile's centre in the ego frame, moved half a pixel forward and left (the devkit's pixel
        centres sit on integers), expressed in the map frame. Pass ``canvas_size=self.shape``.
        """
        x, y, yaw = (float(v) for v in np.asarray(pose_xy_yaw, dtype=np.float64).reshape(3))
        half = 0.5 * self.res_m_per_px
        centre_ego = np.array(
            [0.5 * (self.x_min_m + self.x_max_m) + half, 0.5 * (self.y_min_m + self.y_max_m) + half]
        )
        cx, cy = rotation_2d(yaw) @ centre_ego + np.array([x, y])
        height_m = self.y_max_m - self.y_min_m
        width_m = self.x_max_m - self.x_min_m
        return (float(cx), float(cy), float(height_m), float(width_m)), math.degrees(yaw)
