"""Seeded SD-position noise (the paper's protocol: shift <= 10 m, yaw <= 10 deg). GT is never touched."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.errors import ConfigError
from sdprep.frames.poses import rotation_2d


@dataclass(frozen=True)
class SdNoise:
    """Shift uniform in a disc of ``max_shift_m``, yaw in +-``max_yaw_deg``; fixed per (seed, index)."""

    max_shift_m: float = 10.0
    max_yaw_deg: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name, value in (("max_shift_m", self.max_shift_m), ("max_yaw_deg", self.max_yaw_deg)):
            if not value >= 0:
                raise ConfigError(f"SD noise bound {name} must be >= 0, got {value!r}")

    def draw(self, index: int, epoch: int = 0) -> tuple[float, float, float]:
        """(dx_m, dy_m, yaw_rad) for sample ``index`` (and ``epoch``, for training augmentation)."""
        rng = np.random.default_rng([self.seed, epoch, index])
        r = self.max_shift_m * math.sqrt(rng.uniform())
        a = rng.uniform(0.0, 2.0 * math.pi)
        yaw = math.radians(rng.uniform(-self.max_yaw_deg, self.max_yaw_deg))
        return r * math.cos(a), r * math.sin(a), yaw


def perturb_sd(
    sd: NDArray[np.uint8],
    margin_px: int,
    res_m: float,
    shift: tuple[float, float, float],
    out_hw: tuple[int, int],
    ego_px: tuple[float, float],
) -> NDArray[np.uint8]:
    """The SD tile as seen from an ego displaced by ``shift`` (ego frame), cropped to ``out_hw``.

    ``sd`` (C, H + 2m, W + 2m) carries ``margin_px`` around the tile; content from outside it is 0.
    Rows grow to the left (+y), columns forward (+x); rotation about the ego at ``ego_px`` (u, v) of the
    margin-free tile.
    """
    dx, dy, yaw = shift
    h, w = out_hw
    # output pixel (u, v) at ego point p -> source point R p + t, in margin-tile pixels
    cx, cy = ego_px
    m = np.zeros((2, 3))
    m[:, :2] = rotation_2d(yaw)
    m[:, 2] = (
        np.array([cx + margin_px, cy + margin_px])
        - m[:, :2] @ np.array([cx, cy])
        + np.array([dx, dy]) / res_m
    )
    out = np.empty((sd.shape[0], h, w), np.uint8)
    for k in range(sd.shape[0]):
        out[k] = cv2.warpAffine(
            sd[k],
            m,
            (w, h),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
    return out
