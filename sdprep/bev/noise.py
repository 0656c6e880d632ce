"""Seeded SD-position noise (the paper's protocol: shift <= 10 m, yaw <= 10 deg). GT is never touched.

The draw is :func:`sdprep.sdprior.corrupt.draw_pose_shift`: :func:`sdprep.sdprior.corrupt.pose_shifts`
of a generator's uniforms, the formula the corruption suite's ``pose`` member applies to hashed ones;
the tile moves by :func:`perturb_sd` (:mod:`sdprep.sdprior.draw`), as the ``pose`` member moves it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdprep.bev.config import SD_NOISE_MAX_SHIFT_M, SD_NOISE_MAX_YAW_DEG, SD_NOISE_SEED
from sdprep.errors import ConfigError
from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.records import StoreManifest
from sdprep.sdprior.corrupt import draw_pose_shift
from sdprep.sdprior.draw import perturb_sd as perturb_sd  # the tile move of the noise, re-exported


@dataclass(frozen=True)
class SdNoise:
    """Shift uniform in a disc of ``max_shift_m``, yaw in +-``max_yaw_deg``; fixed per (seed, index)."""

    max_shift_m: float = SD_NOISE_MAX_SHIFT_M
    max_yaw_deg: float = SD_NOISE_MAX_YAW_DEG
    seed: int = SD_NOISE_SEED

    def __post_init__(self) -> None:
        for name, value in (("max_shift_m", self.max_shift_m), ("max_yaw_deg", self.max_yaw_deg)):
            if not value >= 0:
                raise ConfigError(f"SD noise bound {name} must be >= 0, got {value!r}")

    def draw(self, index: int, epoch: int = 0) -> tuple[float, float, float]:
        """(dx_m, dy_m, yaw_rad) for sample ``index`` (and ``epoch``, for training augmentation)."""
        rng = np.random.default_rng([self.seed, epoch, index])
        return draw_pose_shift(rng, self.max_shift_m, self.max_yaw_deg)


def required_margin_m(noise: SdNoise, tile: TileSpec) -> float:
    """Metres of SD margin that ``noise`` needs on ``tile`` so that no perturbed tile reads past it.

    The perturbed tile shows, at ego point p, the SD content at R(yaw) p + t (:func:`perturb_sd`):
    rotation about the ego, then the shift. The worst point is a tile corner (the overshoot is linear
    in p), the worst shift points straight out (|t| = ``max_shift_m``), and the yaw is searched over
    its whole range. On the default 400 m x 96 m tile a 10 deg yaw and a 10 m shift need 44.0 m: the
    far corner (200, 48) rotated by 10 deg lands at y = 82.0 m, 34.0 m beyond the tile's 48 m, plus
    the 10 m shift (the bound r * theta + shift = 204.9 m x 0.1745 + 10 m = 45.8 m is a little more).
    """
    corners = np.array(
        [[x, y] for x in (tile.x_min_m, tile.x_max_m) for y in (tile.y_min_m, tile.y_max_m)], dtype=np.float64
    )
    worst = 0.0
    for yaw in np.radians(np.linspace(-noise.max_yaw_deg, noise.max_yaw_deg, 2001)):
        moved = corners @ rotation_2d(float(yaw)).T
        over = np.concatenate(
            [
                moved[:, 0] - tile.x_max_m,
                tile.x_min_m - moved[:, 0],
                moved[:, 1] - tile.y_max_m,
                tile.y_min_m - moved[:, 1],
            ]
        )
        worst = max(worst, float(over.max()))
    return worst + noise.max_shift_m


def required_margin_px(noise: SdNoise, tile: TileSpec) -> int:
    """:func:`required_margin_m` in whole pixels of ``tile`` (what ``rasterize --sd-margin`` takes)."""
    return math.ceil(required_margin_m(noise, tile) / tile.res_m_per_px - 1e-9)


def sd_margin_warning(manifest: StoreManifest, store: str | Path, noise: SdNoise | None = None) -> str | None:
    """One line when the SD margin of ``store`` (its ``manifest``) is smaller than ``noise`` needs.

    None where the margin is enough.

    Past the margin the perturbed tiles read 0 (no road): training then sees SD roads that stop short
    of the tile's corners. The margin enters the store's config hash, so fixing it means
    rasterizing again with ``--sd-margin`` (docs/real-data.md).
    """
    noise = noise or SdNoise()
    need = required_margin_px(noise, manifest.tile)
    have = manifest.sd_margin_px
    if have >= need:
        return None
    return (
        f"warning: store {store} has an SD margin of {have} px but --noise (shift {noise.max_shift_m:g} m, "
        f"yaw {noise.max_yaw_deg:g} deg) needs {need} px on its tile: the corners of perturbed SD tiles "
        f"read no road (rasterize again with --sd-margin {need}; docs/real-data.md)"
    )
