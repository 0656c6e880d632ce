"""Alignment and coverage metrics of stored tiles, per distance band. Pure numpy / OpenCV on arrays.

- ``sd_on_road``: fraction of SD road pixels that fall on GT road (nuScenes road_segment or lane,
  av2 drivable_area);
- ``gt_centre_covered``: fraction of GT road-centre pixels within 3 m of an SD road pixel;
- ``sd_centre_offset_m``: distance of SD centreline pixels to the centre of the GT road surface
  (median, p90), for SD pixels within 15 m of a GT centre.

Road centres are the ridge of the distance-to-edge field inside the road mask (a pixel whose depth
is a local maximum across the road). With a 7 m offset left in, most OSM pixels still fall on a
14 m arterial, so ``sd_on_road`` alone is a weak alarm; the centre offset separates aligned from
misaligned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.frames.tile import DISTANCE_BANDS_M, TileSpec

B = NDArray[np.bool_]
ROAD_CHANNELS = {"nuscenes": ("road_segment", "lane"), "av2": ("drivable_area",)}
NEAR_M = 3.0
OFFSET_REACH_M = 15.0


def ridge(mask: B) -> B:
    """Centre pixels of a binary mask: depth local maxima across the shape (depth >= 1 px)."""
    depth = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    peak = cv2.dilate(depth, np.ones((3, 3), np.uint8))
    return np.asarray((depth >= peak - 0.5) & (depth >= 1.0) & mask, dtype=bool)


def distance_to(mask: B, res_m: float) -> NDArray[np.float32]:
    """Metres from every pixel to the nearest True pixel of ``mask`` (inf when it has none)."""
    if not mask.any():
        return np.full(mask.shape, np.inf, np.float32)
    return cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5) * res_m


@dataclass
class BandAccumulator:
    """Counts and offsets for one city and one distance band."""

    sd_pixels: int = 0
    sd_on_road: int = 0
    centre_pixels: int = 0
    centre_covered: int = 0
    offsets: list[NDArray[np.float32]] = field(default_factory=list)

    def result(self) -> dict[str, float | int | None]:
        """The JSON numbers of this band (None where nothing was measured)."""
        off = np.concatenate(self.offsets) if self.offsets else np.zeros(0, np.float32)
        return {
            "sd_pixels": self.sd_pixels,
            "sd_on_road": self.sd_on_road / self.sd_pixels if self.sd_pixels else None,
            "gt_centre_pixels": self.centre_pixels,
            "gt_centre_covered": self.centre_covered / self.centre_pixels if self.centre_pixels else None,
            "sd_centre_offset_median_m": float(np.median(off)) if off.size else None,
            "sd_centre_offset_p90_m": float(np.percentile(off, 90)) if off.size else None,
            "n_offsets": int(off.size),
        }


def band_masks(tile: TileSpec) -> list[NDArray[np.bool_]]:
    """Per distance band, the columns of the (margin-free) tile it covers, as (W,) masks."""
    x = np.abs(tile.column_centres_x_m())
    return [(x >= lo) & (x < hi) for lo, hi in DISTANCE_BANDS_M]


def accumulate(acc: list[BandAccumulator], sd_road: B, gt_road: B, tile: TileSpec) -> None:
    """Add one sample's SD road mask (H, W) and GT road mask (H, W) to the per-band accumulators."""
    res = tile.res_m_per_px
    centre = ridge(gt_road)
    sd_line = ridge(sd_road) if sd_road.any() else sd_road
    near_sd = distance_to(sd_road, res) <= NEAR_M
    to_centre = distance_to(centre, res)
    for band, cols in zip(acc, band_masks(tile), strict=True):
        sd_b = sd_road[:, cols]
        band.sd_pixels += int(sd_b.sum())
        band.sd_on_road += int((sd_b & gt_road[:, cols]).sum())
        c_b = centre[:, cols]
        band.centre_pixels += int(c_b.sum())
        band.centre_covered += int((c_b & near_sd[:, cols]).sum())
        d = to_centre[:, cols][sd_line[:, cols]]
        d = d[d <= OFFSET_REACH_M]
        if d.size:
            band.offsets.append(d.astype(np.float32))
