"""Alignment and coverage metrics of stored tiles, per distance band. Pure numpy / OpenCV on arrays.

The metrics are coverage-aware: OSM always holds roads the HD map does not (service roads, parking
aisles, everything beyond the map's edge) and the HD map roads OSM lacks. Those are counted and
reported, never scored as misalignment:
- an SD road pixel is *on the HD map* when a GT road pixel lies within ``ON_MAP_M`` (5 m) of it;
  ``sd_outside_hd_map`` is the fraction of SD centreline pixels that are not;
- a GT road-centre pixel *has an OSM road* when an SD road pixel lies within ``OSM_REACH_M`` (10 m);
  ``gt_centre_without_osm`` is the fraction that has none.
On what is left:
- ``sd_on_road``: fraction of the SD road pixels on the HD map that fall on GT road (the dataset
  adapter's ``road_channels``: nuScenes road_segment or lane, av2 drivable_area);
- ``gt_centre_covered``: fraction of the GT road-centre pixels with an OSM road that lie within 3 m of
  an SD road pixel;
- ``sd_centre_offset_m``: distance of the SD centreline pixels on the HD map to the centre of the GT
  road surface (median, p90), for those within 15 m of a GT centre;
- ``sd_shift_m``: the one translation (map frame) that best explains those offsets along the SD
  roads' normals (least squares, like ``align --refine``'s objective): a store whose SD layer is
  displaced as a whole shows it here, while offsets that vary in direction from road to road (HD
  surfaces that are asymmetric about the OSM centreline) cancel out.

Road centres are the ridge of the distance-to-edge field inside the road mask (a pixel whose depth
is a local maximum across the road). A 4 m offset keeps most SD pixels within 5 m of GT road, so it
is scored (not hidden as "outside"); with it, most OSM pixels still fall on a 14 m arterial, so
``sd_on_road`` alone is a weak alarm: the median centre offset separates aligned from misaligned
(measured on real av2 logs with real SD roads: docs/verify.md).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Final

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.frames.tile import DISTANCE_BANDS_M, TileSpec

B = NDArray[np.bool_]
# A GT road-centre pixel is covered within NEAR_M of an SD road pixel; the centre offset counts the SD
# centreline pixels within OFFSET_REACH_M of a GT road centre (see the module docstring).
NEAR_M: Final = 3.0
OFFSET_REACH_M: Final = 15.0
# SD pixels with no GT road within ON_MAP_M are outside the HD map; GT centres with no SD road within
# OSM_REACH_M have no OSM road. Both are counted, not scored (see the module docstring).
ON_MAP_M: Final = 5.0
OSM_REACH_M: Final = 10.0
# The shift estimate uses SD centreline pixels within SHIFT_REACH_M of a GT centre whose normal is
# well defined (coherence of the structure tensor >= MIN_COHERENCE: not at junctions or line ends),
# and needs MIN_SHIFT_SUPPORT pixels' worth of normals in its weakest direction.
SHIFT_REACH_M: Final = 8.0
MIN_COHERENCE: Final = 0.5
MIN_SHIFT_SUPPORT: Final = 50.0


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
    sd_line_pixels: int = 0
    sd_line_outside: int = 0
    centre_all: int = 0
    offsets: list[NDArray[np.float32]] = field(default_factory=list)
    # Normal equations of the shift estimate: sum of n n^T (2, 2) and of n * offset (2,), map frame.
    shift_normal: NDArray[np.float64] = field(default_factory=lambda: np.zeros((2, 2)))
    shift_rhs: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))

    def result(self) -> dict[str, float | int | list[float] | None]:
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
            "sd_outside_hd_map": self.sd_line_outside / self.sd_line_pixels if self.sd_line_pixels else None,
            "gt_centre_without_osm": 1.0 - self.centre_pixels / self.centre_all if self.centre_all else None,
            **self.shift(),
        }

    def shift(self) -> dict[str, float | list[float] | None]:
        """The translation (map frame, metres) from the SD centrelines to the GT road centres.

        None where the roads measured do not fix both directions (all parallel, or too few pixels).
        """
        a = self.shift_normal
        eig = np.linalg.eigvalsh(a)
        if eig[0] < MIN_SHIFT_SUPPORT:
            return {"sd_shift_m": None, "sd_shift_xy_m": None}
        t = np.linalg.solve(a, self.shift_rhs)
        return {"sd_shift_m": float(np.hypot(t[0], t[1])), "sd_shift_xy_m": [float(t[0]), float(t[1])]}

    @classmethod
    def pooled(cls, bands: Iterable[BandAccumulator]) -> BandAccumulator:
        """The counts and offsets of ``bands`` together (a city over every band)."""
        total = cls()
        for b in bands:
            total.sd_pixels += b.sd_pixels
            total.sd_on_road += b.sd_on_road
            total.centre_pixels += b.centre_pixels
            total.centre_covered += b.centre_covered
            total.sd_line_pixels += b.sd_line_pixels
            total.sd_line_outside += b.sd_line_outside
            total.centre_all += b.centre_all
            total.offsets.extend(b.offsets)
            total.shift_normal = total.shift_normal + b.shift_normal
            total.shift_rhs = total.shift_rhs + b.shift_rhs
        return total


def band_accumulators() -> list[BandAccumulator]:
    """Empty accumulators, one per distance band of :data:`sdprep.frames.tile.DISTANCE_BANDS_M`."""
    return [BandAccumulator() for _ in DISTANCE_BANDS_M]


def band_masks(tile: TileSpec) -> list[NDArray[np.bool_]]:
    """Per distance band, the columns of the (margin-free) tile it covers, as (W,) masks."""
    x = np.abs(tile.column_centres_x_m())
    return [(x >= lo) & (x < hi) for lo, hi in DISTANCE_BANDS_M]


def line_normals(line: B) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """Unit normals (along columns, along rows) of a thin line mask at every pixel, and their coherence.

    The normal is the dominant gradient direction of the distance-to-line field in a 7 x 7 window
    (structure tensor); coherence (0-1) is low where directions mix (junctions, line ends).
    """
    d = cv2.distanceTransform((~line).astype(np.uint8), cv2.DIST_L2, 5)
    gx = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=3)
    jxx, jxy, jyy = (cv2.boxFilter(g, -1, (7, 7)) for g in (gx * gx, gx * gy, gy * gy))
    angle = 0.5 * np.arctan2(2.0 * jxy, jxx - jyy)
    coherence = np.sqrt((jxx - jyy) ** 2 + 4.0 * jxy**2) / np.maximum(jxx + jyy, 1e-6)
    return np.cos(angle), np.sin(angle), coherence


def _shift_terms(
    line_on: B, centre: B, yaw_rad: float, res_m: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], B]:
    """Per usable SD centreline pixel: its map-frame normal (K, 2), offset to the nearest centre (K,) m.

    Also the (H, W) mask of the pixels used. The offset is the vector to the nearest GT centre pixel
    projected on the SD line's normal; ego (x = columns forward, y = rows left) -> map by ``yaw_rad``.
    """
    dist, label = cv2.distanceTransformWithLabels(
        (~centre).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    rows, cols = np.nonzero(centre)
    lut_row = np.zeros(int(label.max()) + 1)
    lut_col = np.zeros(int(label.max()) + 1)
    lut_row[label[rows, cols]], lut_col[label[rows, cols]] = rows, cols
    nx, ny, coherence = line_normals(line_on)
    use = line_on & (dist * res_m <= SHIFT_REACH_M) & (coherence >= MIN_COHERENCE)
    r, c = np.nonzero(use)
    ex, ey = nx[r, c].astype(np.float64), ny[r, c].astype(np.float64)
    offset: NDArray[np.float64] = ((lut_col[label[r, c]] - c) * ex + (lut_row[label[r, c]] - r) * ey) * res_m
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    normal = np.column_stack([cy * ex - sy * ey, sy * ex + cy * ey])
    return normal, offset, use


def accumulate(
    acc: list[BandAccumulator], sd_road: B, gt_road: B, tile: TileSpec, yaw_rad: float = 0.0
) -> None:
    """Add one sample's SD road mask (H, W) and GT road mask (H, W) to the per-band accumulators.

    ``yaw_rad``: the sample's heading, to express the shift estimate in the map frame.
    """
    res = tile.res_m_per_px
    centre = ridge(gt_road)
    sd_line = ridge(sd_road) if sd_road.any() else sd_road
    to_sd = distance_to(sd_road, res)
    on_map = distance_to(gt_road, res) <= ON_MAP_M
    with_osm = centre & (to_sd <= OSM_REACH_M)
    to_centre = distance_to(centre, res)
    if centre.any() and (sd_line & on_map).any():
        normal, offset, used = _shift_terms(sd_line & on_map, centre, yaw_rad, res)
        used_cols = np.nonzero(used)[1]
    else:
        normal, offset, used_cols = np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64)
    for band, cols in zip(acc, band_masks(tile), strict=True):
        sd_b = sd_road[:, cols] & on_map[:, cols]
        band.sd_pixels += int(sd_b.sum())
        band.sd_on_road += int((sd_b & gt_road[:, cols]).sum())
        band.centre_all += int(centre[:, cols].sum())
        c_b = with_osm[:, cols]
        band.centre_pixels += int(c_b.sum())
        band.centre_covered += int((c_b & (to_sd[:, cols] <= NEAR_M)).sum())
        line_b = sd_line[:, cols]
        line_on = line_b & on_map[:, cols]
        band.sd_line_pixels += int(line_b.sum())
        band.sd_line_outside += int((line_b & ~on_map[:, cols]).sum())
        d = to_centre[:, cols][line_on]
        d = d[d <= OFFSET_REACH_M]
        if d.size:
            band.offsets.append(d.astype(np.float32))
        k = cols[used_cols]
        band.shift_normal = band.shift_normal + normal[k].T @ normal[k]
        band.shift_rhs = band.shift_rhs + normal[k].T @ offset[k]
