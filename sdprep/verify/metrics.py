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
- ``sd_shift_m``: the one translation (map frame) that puts the SD centreline pixels on the centres
  of the GT road's cross-sections along their normals, by an iterated, Huber-weighted registration
  (:func:`estimate_shift`): a store whose SD layer is displaced as a whole reads its displacement
  here, while offsets that vary in direction from road to road (HD surfaces that are asymmetric
  about the OSM centreline) cancel out.

Road centres (for the offsets and the coverage) are the ridge of the distance-to-edge field inside
the road mask (a pixel whose depth is a local maximum across the road). A 4 m offset keeps most SD
pixels within 5 m of GT road, so it is scored (not hidden as "outside"); with it, most OSM pixels
still fall on a 14 m arterial, so ``sd_on_road`` and the median offset are weak alarms on real maps:
the shift is what separates aligned from displaced stores (measured on real av2 and nuScenes data:
docs/verify.md).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Final

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.datasets.base import get_adapter
from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import DISTANCE_BANDS_M, TileSpec
from sdprep.records import StoreManifest

B = NDArray[np.bool_]
# A GT road-centre pixel is covered within NEAR_M of an SD road pixel; the centre offset counts the SD
# centreline pixels within OFFSET_REACH_M of a GT road centre (see the module docstring).
NEAR_M: Final = 3.0
OFFSET_REACH_M: Final = 15.0
# SD pixels with no GT road within ON_MAP_M are outside the HD map; GT centres with no SD road within
# OSM_REACH_M have no OSM road. Both are counted, not scored (see the module docstring).
ON_MAP_M: Final = 5.0
OSM_REACH_M: Final = 10.0
# The shift estimate registers the SD centreline pixels on the centres of the GT road's cross-sections
# along their normals (see :func:`cross_sections` and :func:`estimate_shift`): pixels whose normal is
# well defined (coherence of the structure tensor >= MIN_COHERENCE: not at junctions or line ends),
# sections within SECTION_REACH_M of the pixel, at most MAX_SECTION_WIDTH_M wide (wider: along a
# crossing road) and closed inside the tile; a pixel whose section centre lies more than SHIFT_GATE_M
# from where the current estimate puts it is left out of that iteration. The estimate needs
# MIN_SHIFT_SUPPORT pixels' worth of normals in its weakest direction.
SECTION_REACH_M: Final = 16.0
SECTION_STEP_M: Final = 0.5
MAX_SECTION_WIDTH_M: Final = 40.0
SHIFT_GATE_M: Final = 8.0
SHIFT_ITERATIONS: Final = 30
SHIFT_TOLERANCE_M: Final = 0.005
HUBER_M: Final = 1.0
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
    # The shift estimate's terms, one entry per sample (see :class:`SectionTerms`).
    sections: list[SectionTerms] = field(default_factory=list)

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

    def shift(self) -> dict[str, float | list[float] | int | None]:
        """The translation (map frame, metres) from the SD centrelines to the GT road centres.

        None where the roads measured do not fix both directions (all parallel, or too few pixels).
        """
        est = estimate_shift(SectionTerms.concatenate(self.sections))
        if est is None:
            return {"sd_shift_m": None, "sd_shift_xy_m": None, "sd_shift_pixels": 0}
        t, n_used = est
        return {
            "sd_shift_m": float(np.hypot(t[0], t[1])),
            "sd_shift_xy_m": [float(t[0]), float(t[1])],
            "sd_shift_pixels": n_used,
        }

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
            total.sections.extend(b.sections)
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


@dataclass(frozen=True)
class SectionTerms:
    """The GT road's cross-sections along the normals of SD centreline pixels (what the shift reads).

    ``normal`` (K, 2): unit normals of K SD pixels in the map frame; ``pixel`` (R,): the pixel each of
    R sections belongs to; ``lo_m`` / ``hi_m`` (R,): where the section starts and ends along that
    pixel's normal, metres from the pixel (a pixel has 0, 1 or several sections within reach).
    """

    normal: NDArray[np.float64]
    pixel: NDArray[np.int64]
    lo_m: NDArray[np.float64]
    hi_m: NDArray[np.float64]

    @classmethod
    def concatenate(cls, parts: Iterable[SectionTerms]) -> SectionTerms:
        """The terms of ``parts`` together (pixel indices renumbered)."""
        parts = list(parts)
        offsets = np.cumsum([0] + [len(p.normal) for p in parts])
        return cls(
            np.concatenate([p.normal for p in parts]) if parts else np.zeros((0, 2)),
            np.concatenate([p.pixel + o for p, o in zip(parts, offsets, strict=False)])
            if parts
            else np.zeros(0, np.int64),
            np.concatenate([p.lo_m for p in parts]) if parts else np.zeros(0),
            np.concatenate([p.hi_m for p in parts]) if parts else np.zeros(0),
        )

    def subset(self, keep: NDArray[np.bool_]) -> SectionTerms:
        """The terms of the pixels where ``keep`` (K,) is True."""
        new_index = np.cumsum(keep) - 1
        runs = keep[self.pixel]
        return SectionTerms(self.normal[keep], new_index[self.pixel[runs]], self.lo_m[runs], self.hi_m[runs])


def cross_sections(
    road: B,
    rows: NDArray[np.int64],
    cols: NDArray[np.int64],
    ex: NDArray[np.float64],
    ey: NDArray[np.float64],
    res_m: float,
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The runs of ``road`` along each pixel's normal (ex along columns, ey along rows) within reach.

    Returns (pixel index, start m, end m) per run, sampled every :data:`SECTION_STEP_M`. A run that
    reaches the end of the search window or the tile's edge (its other end unknown) or is wider than
    :data:`MAX_SECTION_WIDTH_M` is dropped.
    """
    s = np.arange(-SECTION_REACH_M, SECTION_REACH_M + SECTION_STEP_M / 2, SECTION_STEP_M)
    cc = np.rint(cols[:, None] + ex[:, None] * (s[None, :] / res_m)).astype(np.int64)
    rr = np.rint(rows[:, None] + ey[:, None] * (s[None, :] / res_m)).astype(np.int64)
    h, w = road.shape
    in_tile = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    inside = np.zeros(rr.shape, bool)
    inside[in_tile] = road[rr[in_tile], cc[in_tile]]
    # An out-of-tile sample counts as "unknown": a run touching one is dropped, like one cut by the window.
    unknown = ~in_tile
    pad = np.zeros((len(rows), 1), bool)
    edge = np.diff(np.concatenate([pad, inside, pad], axis=1).astype(np.int8), axis=1)
    k_start, i_start = np.nonzero(edge == 1)
    k_end, i_end = np.nonzero(edge == -1)  # one past the run's last sample
    n = s.size
    before = np.clip(i_start - 1, 0, n - 1)
    after = np.clip(i_end, 0, n - 1)
    closed = (i_start > 0) & (i_end < n) & ~unknown[k_start, before] & ~unknown[k_end, after]
    lo = s[i_start] - SECTION_STEP_M / 2
    hi = s[np.maximum(i_end - 1, 0)] + SECTION_STEP_M / 2
    keep = closed & (hi - lo <= MAX_SECTION_WIDTH_M)
    return k_start[keep], lo[keep], hi[keep]


def _nearest_sections(
    terms: SectionTerms, n_run: NDArray[np.float64], t: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Per pixel, its section with the SD layer moved by ``t``: (run index, residual m along the normal).

    The section containing the moved position, else the nearest one.
    """
    pos = n_run @ t
    gap = np.maximum(terms.lo_m - pos, 0.0) + np.maximum(pos - terms.hi_m, 0.0)
    order = np.lexsort((gap, terms.pixel))
    first = np.ones(order.size, bool)
    first[1:] = terms.pixel[order][1:] != terms.pixel[order][:-1]
    chosen = order[first]
    return chosen, 0.5 * (terms.lo_m[chosen] + terms.hi_m[chosen]) - pos[chosen]


def _register(terms: SectionTerms, t0: NDArray[np.float64]) -> tuple[NDArray[np.float64], int] | None:
    centre = 0.5 * (terms.lo_m + terms.hi_m)
    n_run = terms.normal[terms.pixel]
    t = t0
    used = np.zeros(0, np.int64)
    for _ in range(SHIFT_ITERATIONS):
        chosen, residual = _nearest_sections(terms, n_run, t)
        near = np.abs(residual) <= SHIFT_GATE_M
        used = chosen[near]
        normals = n_run[used]
        if np.linalg.eigvalsh(normals.T @ normals)[0] < MIN_SHIFT_SUPPORT:
            return None
        # Huber weights: a section centre far from the pixel counts as much as one HUBER_M away.
        weight = np.minimum(1.0, HUBER_M / np.maximum(np.abs(residual[near]), 1e-9))
        a = (normals * weight[:, None]).T @ normals
        t_new = np.asarray(np.linalg.solve(a, (normals * weight[:, None]).T @ centre[used]), dtype=np.float64)
        moved = float(np.hypot(*(t_new - t)))
        t = t_new
        if moved < SHIFT_TOLERANCE_M:
            break
    return t, int(used.size)


def estimate_shift(terms: SectionTerms) -> tuple[NDArray[np.float64], int] | None:
    """The translation t (map frame) that puts the SD pixels on their road sections' centres.

    An iterated registration (like ICP, one dimension per pixel): with the current t each pixel
    sits ``n . t`` along its normal; its section is the one containing that position, else the
    nearest; the section's centre minus ``n . t`` is its residual. t is then the least-squares
    solution of ``n . t = centre`` over the pixels whose residual is within :data:`SHIFT_GATE_M`,
    and the sections are chosen again, until t moves less than :data:`SHIFT_TOLERANCE_M`. The least
    squares are Huber-weighted (:data:`HUBER_M`): a section centre far from where the pixel sits
    (a wider surface beside the road, a parking lane) counts as one at ``HUBER_M``, so it does not
    drag the estimate, while every pixel still pulls towards its centre.
    Choosing the sections again is what makes it a measurement: a one-shot estimate from t = 0
    pairs a displaced pixel with whatever centre is nearest to it (another road, the far side of a
    wide one) and read a 4 m shift as 1.3-2.2 m on real maps (docs/verify.md). Returns (t, pixels
    used) or None when the pixels used do not fix both directions.
    """
    if not len(terms.pixel):
        return None
    return _register(terms, np.zeros(2))


def _section_terms(
    line_on: B, road: B, yaw_rad: float, res_m: float
) -> tuple[SectionTerms, NDArray[np.int64]]:
    """The shift's terms of one tile's usable SD centreline pixels, and each pixel's column."""
    nx, ny, coherence = line_normals(line_on)
    r, c = np.nonzero(line_on & (coherence >= MIN_COHERENCE))
    ex, ey = nx[r, c].astype(np.float64), ny[r, c].astype(np.float64)
    pixel, lo, hi = cross_sections(road, r, c, ex, ey, res_m)
    normal = np.column_stack([ex, ey]) @ rotation_2d(yaw_rad).T  # ego -> map
    return SectionTerms(normal, pixel, lo, hi), c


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
    terms, term_cols = _section_terms(sd_line & on_map, gt_road, yaw_rad, res)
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
        band.sections.append(terms.subset(cols[term_cols]))


def road_channel_indices(manifest: StoreManifest) -> list[int]:
    """Indices in ``gt`` of the channels that are road surface (the dataset adapter's road_channels)."""
    indices = (manifest.gt_channel_index(c) for c in get_adapter(manifest.dataset).road_channels)
    return [i for i in indices if i is not None]
