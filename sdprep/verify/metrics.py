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
  about the OSM centreline) cancel out, and one-way roads enter balanced between opposite
  directions of travel (their road centre may lie to one side of the traffic);
- ``divider_shift_m``: the same registration of the two-way SD centreline pixels on the HD road
  dividers along them (:func:`estimate_divider_shift`), where the store has a road_divider layer
  and SD polylines (which say which ways are one-way). Which one the shift check reads:
  :func:`sdprep.verify.checks.shift_decision`.

Road centres (for the offsets and the coverage) are the ridge of the distance-to-edge field inside
the road mask (a pixel whose depth is a local maximum across the road). A 4 m offset keeps most SD
pixels within 5 m of GT road, so it is scored (not hidden as "outside"); with it, most OSM pixels
still fall on a 14 m arterial, so ``sd_on_road`` and the median offset are weak alarms on real maps:
the shift is what separates aligned from displaced stores (measured on real av2 and nuScenes data:
docs/verify.md).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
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
# One-way SD pixels enter the road-centre estimate balanced between opposite directions of travel, in
# HEADING_BINS sectors (:func:`balanced_weights`).
HEADING_BINS: Final = 12
# The second pass of the road-centre estimate, from the first one's t, leaves out sections more than
# REFINE_GATE_M from where that t puts the pixel (another carriageway, the far side of a wide road).
REFINE_GATE_M: Final = 4.0
# The divider shift (:func:`estimate_divider_shift`) registers the same SD pixels on the HD road
# dividers that run along them (a divider's direction within DIVIDER_MAX_ANGLE_DEG of the SD line's;
# its run along the pixel's normal at most MAX_DIVIDER_RUN_M long), starting from the road-centre
# estimate; a divider more than DIVIDER_GATE_M from where the current estimate puts the pixel is not
# its divider (the centreline of a one-way carriageway beside a median, another road's divider).
# It decides where it has MIN_DIVIDER_SUPPORT pixels' worth of normals in its weakest direction.
DIVIDER_MAX_ANGLE_DEG: Final = 20.0
MAX_DIVIDER_RUN_M: Final = 5.0
DIVIDER_GATE_M: Final = 3.0
DIVIDER_HUBER_M: Final = 0.5
MIN_DIVIDER_SUPPORT: Final = 100.0
_SHIFT_BITS: Final = 4  # sub-pixel bits of cv2.polylines in :func:`polyline_mask`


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
    # The divider shift's terms (the runs of the GT road_divider layer), one entry per sample; empty
    # where the store has no road_divider layer.
    divider_sections: list[SectionTerms] = field(default_factory=list)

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
        out = _shift_fields("sd_shift", est)
        if self.divider_sections:
            t0 = est[0] if est is not None else np.zeros(2)
            out.update(
                _shift_fields(
                    "divider_shift",
                    estimate_divider_shift(SectionTerms.concatenate(self.divider_sections), t0),
                )
            )
        return out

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
            total.divider_sections.extend(b.divider_sections)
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

    ``normal`` (K, 2): unit normals of K SD pixels in the map frame; ``heading`` (K,): the direction
    of travel (map frame, radians) where the pixel lies on a one-way SD road, NaN elsewhere (two-way
    roads, or not known: a store without SD polylines); ``pixel`` (R,): the pixel each of R sections
    belongs to; ``lo_m`` / ``hi_m`` (R,): where the section starts and ends along that pixel's
    normal, metres from the pixel (a pixel has 0, 1 or several sections within reach).
    """

    normal: NDArray[np.float64]
    pixel: NDArray[np.int64]
    lo_m: NDArray[np.float64]
    hi_m: NDArray[np.float64]
    heading: NDArray[np.float64] | None = None

    @property
    def headings(self) -> NDArray[np.float64]:
        """``heading``, NaN where it was not given."""
        return np.full(len(self.normal), np.nan) if self.heading is None else self.heading

    @classmethod
    def concatenate(cls, parts: Iterable[SectionTerms]) -> SectionTerms:
        """The terms of ``parts`` together (pixel indices renumbered)."""
        parts = list(parts)
        if not parts:
            return cls(np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))
        offsets = np.cumsum([0] + [len(p.normal) for p in parts])
        return cls(
            np.concatenate([p.normal for p in parts]),
            np.concatenate([p.pixel + o for p, o in zip(parts, offsets, strict=False)]),
            np.concatenate([p.lo_m for p in parts]),
            np.concatenate([p.hi_m for p in parts]),
            np.concatenate([p.headings for p in parts]),
        )

    def subset(self, keep: NDArray[np.bool_]) -> SectionTerms:
        """The terms of the pixels where ``keep`` (K,) is True."""
        new_index = np.cumsum(keep) - 1
        runs = keep[self.pixel]
        return SectionTerms(
            self.normal[keep],
            new_index[self.pixel[runs]],
            self.lo_m[runs],
            self.hi_m[runs],
            self.headings[keep],
        )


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

    The section containing the moved position, else the nearest one. ``n_run`` (R, len(t)): each
    run's regressors (its pixel's normal, and its side where ``t`` holds the lateral offset too).
    """
    pos = n_run @ t
    gap = np.maximum(terms.lo_m - pos, 0.0) + np.maximum(pos - terms.hi_m, 0.0)
    order = np.lexsort((gap, terms.pixel))
    first = np.ones(order.size, bool)
    first[1:] = terms.pixel[order][1:] != terms.pixel[order][:-1]
    chosen = order[first]
    return chosen, 0.5 * (terms.lo_m[chosen] + terms.hi_m[chosen]) - pos[chosen]


def _register(
    terms: SectionTerms,
    t0: NDArray[np.float64],
    gate_m: float = SHIFT_GATE_M,
    huber_m: float = HUBER_M,
    min_support: float = MIN_SHIFT_SUPPORT,
    pixel_weight: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], int] | None:
    """The iterated registration of :func:`estimate_shift`: (t, pixels used) or None (too little support).

    ``pixel_weight`` (K,): each pixel's weight before the Huber weights (None: 1); the support is
    counted with it, in pixels' worth of normals.
    """
    centre = 0.5 * (terms.lo_m + terms.hi_m)
    n_run = terms.normal[terms.pixel]
    w_run = np.ones(len(terms.pixel)) if pixel_weight is None else pixel_weight[terms.pixel]
    t = np.asarray(t0, dtype=np.float64)
    used = np.zeros(0, np.int64)
    for _ in range(SHIFT_ITERATIONS):
        chosen, residual = _nearest_sections(terms, n_run, t)
        near = (np.abs(residual) <= gate_m) & (w_run[chosen] > 0)
        used = chosen[near]
        normals = n_run[used]
        prior = w_run[used]
        if np.linalg.eigvalsh((normals * prior[:, None]).T @ normals)[0] < min_support:
            return None
        # Huber weights: a section centre far from the pixel counts as much as one huber_m away.
        weight = prior * np.minimum(1.0, huber_m / np.maximum(np.abs(residual[near]), 1e-9))
        a = (normals * weight[:, None]).T @ normals
        t_new = np.asarray(np.linalg.solve(a, (normals * weight[:, None]).T @ centre[used]), dtype=np.float64)
        moved = float(np.hypot(*(t_new - t)))
        t = t_new
        if moved < SHIFT_TOLERANCE_M:
            break
    return t, int(used.size)


def balanced_weights(heading_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per pixel, the weight that balances the one-way SD pixels' opposite directions of travel.

    ``heading_rad`` (K,): the direction of travel (map frame) of pixels on one-way SD roads, NaN on
    two-way roads (weight 1). One-way headings fall into :data:`HEADING_BINS` sectors; a sector and
    the opposite one both get the smaller of their two pixel counts, shared among their pixels, so
    that an offset of the road centre to one side of the traffic (the same for every one-way road of
    a city) cancels between them instead of reading as a shift.
    """
    w = np.ones(len(heading_rad))
    one_way = np.isfinite(heading_rad)
    if not one_way.any():
        return w
    turns = np.mod(heading_rad[one_way], 2 * np.pi) / (2 * np.pi)
    sector = np.minimum((turns * HEADING_BINS).astype(np.int64), HEADING_BINS - 1)
    count = np.bincount(sector, minlength=HEADING_BINS).astype(np.float64)
    opposite = np.roll(count, -HEADING_BINS // 2)
    share = np.divide(np.minimum(count, opposite), count, out=np.zeros(HEADING_BINS), where=count > 0)
    w[one_way] = share[sector]
    return w


def _shift_fields(
    prefix: str, est: tuple[NDArray[np.float64], int] | None
) -> dict[str, float | list[float] | int | None]:
    """``<prefix>_m``, ``<prefix>_xy_m``, ``<prefix>_pixels`` of one estimate (None, None, 0: none)."""
    if est is None:
        return {f"{prefix}_m": None, f"{prefix}_xy_m": None, f"{prefix}_pixels": 0}
    t, n_used = est
    return {
        f"{prefix}_m": float(np.hypot(t[0], t[1])),
        f"{prefix}_xy_m": [float(t[0]), float(t[1])],
        f"{prefix}_pixels": n_used,
    }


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
    wide one) and read a 4 m shift as 1.3-2.2 m on real maps (docs/verify.md).
    Two more rules, both measured on real maps (docs/verify.md, "Why the road centres can mislead"):
    the pixels of one-way SD roads are weighted so that opposite directions of travel balance
    (:func:`balanced_weights`): the GT road centre lies to one side of the traffic on them (1.5 m
    right of travel, median, on the real singapore-onenorth excerpt), which reads as a shift
    wherever one direction outnumbers the other; and a second pass from the first one's t gates at
    :data:`REFINE_GATE_M` (where the tighter gate leaves too little support, the first pass's t
    stands). Returns (t, pixels used) or None when the pixels used do not fix both directions.
    """
    if not len(terms.pixel):
        return None
    weight = balanced_weights(terms.headings)
    first = _register(terms, np.zeros(2), pixel_weight=weight)
    if first is None:
        return None
    second = _register(terms, first[0], gate_m=REFINE_GATE_M, pixel_weight=weight)
    return first if second is None else second


def _section_terms(
    line_on: B, road: B, yaw_rad: float, res_m: float, travel: NDArray[np.float32] | None = None
) -> tuple[SectionTerms, NDArray[np.int64]]:
    """The shift's terms of one tile's usable SD centreline pixels, and each pixel's column.

    ``travel``: the one-way direction image of :class:`SdWays` (gives each pixel its ``side``).
    """
    nx, ny, coherence = line_normals(line_on)
    r, c = np.nonzero(line_on & (coherence >= MIN_COHERENCE))
    ex, ey = nx[r, c].astype(np.float64), ny[r, c].astype(np.float64)
    pixel, lo, hi = cross_sections(road, r, c, ex, ey, res_m)
    normal = np.column_stack([ex, ey]) @ rotation_2d(yaw_rad).T  # ego -> map
    heading = None
    if travel is not None:
        du, dv = travel[r, c, 0].astype(np.float64), travel[r, c, 1].astype(np.float64)
        # (du, dv) is along (columns, rows) = (forward, left): the ego frame's (x, y)
        heading = np.where((du != 0) | (dv != 0), np.arctan2(dv, du) + yaw_rad, np.nan)
    return SectionTerms(normal, pixel, lo, hi, heading), c


def estimate_divider_shift(
    terms: SectionTerms, t0: NDArray[np.float64]
) -> tuple[NDArray[np.float64], int] | None:
    """The translation t (map frame) that puts the SD pixels on the HD road dividers along them.

    The registration of :func:`estimate_shift` with the divider runs as sections, started from
    ``t0`` (the road-centre estimate, which finds a large displacement), gated at
    :data:`DIVIDER_GATE_M` and Huber-weighted at :data:`DIVIDER_HUBER_M`. A road divider is where the
    OSM centreline of a two-way road lies, whatever the road surface beside it (turn pockets, parking
    lanes, a carriageway the HD map holds only one direction of); the centrelines of one-way
    carriageways sit half a carriageway beside their median's divider, outside the gate or in pairs
    that cancel. Returns (t, pixels used) or None when fewer than :data:`MIN_DIVIDER_SUPPORT` pixels'
    worth of matched dividers fix the weaker direction.
    """
    if not len(terms.pixel):
        return None
    return _register(terms, t0, DIVIDER_GATE_M, DIVIDER_HUBER_M, MIN_DIVIDER_SUPPORT)


def _divider_terms(
    line_on: B, divider: B, yaw_rad: float, res_m: float
) -> tuple[SectionTerms, NDArray[np.int64]]:
    """The divider shift's terms: the road-divider runs along the usable SD pixels' normals.

    A run is kept when it is at most :data:`MAX_DIVIDER_RUN_M` long and the divider there runs
    within :data:`DIVIDER_MAX_ANGLE_DEG` of the SD line (its own structure-tensor normal against
    the pixel's).
    """
    nx, ny, coherence = line_normals(line_on)
    r, c = np.nonzero(line_on & (coherence >= MIN_COHERENCE))
    ex, ey = nx[r, c].astype(np.float64), ny[r, c].astype(np.float64)
    pixel, lo, hi = cross_sections(divider, r, c, ex, ey, res_m)
    dx, dy, d_coh = line_normals(divider)
    mid = 0.5 * (lo + hi) / res_m
    mc = np.clip(np.rint(c[pixel] + ex[pixel] * mid).astype(np.int64), 0, divider.shape[1] - 1)
    mr = np.clip(np.rint(r[pixel] + ey[pixel] * mid).astype(np.int64), 0, divider.shape[0] - 1)
    cos = np.abs(dx[mr, mc] * ex[pixel] + dy[mr, mc] * ey[pixel])
    keep = (
        (hi - lo <= MAX_DIVIDER_RUN_M)
        & (cos >= np.cos(np.radians(DIVIDER_MAX_ANGLE_DEG)))
        & (d_coh[mr, mc] >= MIN_COHERENCE)
    )
    normal = np.column_stack([ex, ey]) @ rotation_2d(yaw_rad).T  # ego -> map
    return SectionTerms(normal, pixel[keep], lo[keep], hi[keep]), c


@dataclass(frozen=True)
class SdWays:
    """What a sample's SD polylines say about its SD road pixels (on the GT grid).

    ``two_way`` (H, W): pixels of two-way ways; ``travel`` (H, W, 2): the unit direction of travel
    (along columns, along rows) on one-way ways, zero elsewhere (and where a two-way way overlaps).
    """

    two_way: B
    travel: NDArray[np.float32]

    @classmethod
    def draw(
        cls, lines: Sequence[NDArray[np.float32]], oneway: NDArray[np.int8], tile: TileSpec, width_m: float
    ) -> SdWays:
        """The masks of ego-frame ``lines`` (``oneway``: +1 along the vertices, -1 against, 0 both)."""
        two_way = np.zeros(tile.shape, np.uint8)
        travel = np.zeros((*tile.shape, 3), np.float32)
        scale = 1 << _SHIFT_BITS
        thickness = max(1, round(width_m / tile.res_m_per_px))
        for xy, way in zip(lines, oneway, strict=True):
            if len(xy) < 2:
                continue
            uv = np.rint((tile.ego_to_pixel(np.asarray(xy, np.float64)) - 0.5) * scale).astype(np.int32)
            if way == 0:
                cv2.polylines(two_way, [uv], False, 1, thickness, cv2.LINE_8, _SHIFT_BITS)
                continue
            d = np.diff(uv.astype(np.float64), axis=0) * float(way)
            length = np.hypot(d[:, 0], d[:, 1])
            for p0, p1, (du, dv), n in zip(uv[:-1], uv[1:], d, length, strict=True):
                if n > 0:
                    colour = (float(du / n), float(dv / n), 1.0)
                    cv2.line(
                        travel,
                        (int(p0[0]), int(p0[1])),
                        (int(p1[0]), int(p1[1])),
                        colour,
                        thickness,
                        cv2.LINE_8,
                        _SHIFT_BITS,
                    )
        mask = two_way.astype(bool)
        direction = travel[..., :2]
        direction[mask | (travel[..., 2] == 0)] = 0.0
        return cls(mask, np.ascontiguousarray(direction))


def accumulate(
    acc: list[BandAccumulator],
    sd_road: B,
    gt_road: B,
    tile: TileSpec,
    yaw_rad: float = 0.0,
    divider: B | None = None,
    ways: SdWays | None = None,
) -> None:
    """Add one sample's SD road mask (H, W) and GT road mask (H, W) to the per-band accumulators.

    ``yaw_rad``: the sample's heading, to express the shift estimates in the map frame; ``divider``:
    the GT road-divider mask (H, W) where the store has one; ``ways``: what the sample's SD polylines
    say (:class:`SdWays`), None where the store holds none. With ``ways`` the road-centre estimate
    knows the one-way pixels (its lateral offset); with both, the SD centreline pixels on two-way
    roads are registered on the dividers (the divider shift); else that is not measured.
    """
    res = tile.res_m_per_px
    centre = ridge(gt_road)
    sd_line = ridge(sd_road) if sd_road.any() else sd_road
    to_sd = distance_to(sd_road, res)
    on_map = distance_to(gt_road, res) <= ON_MAP_M
    with_osm = centre & (to_sd <= OSM_REACH_M)
    to_centre = distance_to(centre, res)
    terms, term_cols = _section_terms(
        sd_line & on_map, gt_road, yaw_rad, res, None if ways is None else ways.travel
    )
    divider_terms, divider_cols = (
        _divider_terms(sd_line & on_map & ways.two_way, divider, yaw_rad, res)
        if divider is not None and ways is not None
        else (None, term_cols)
    )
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
        if divider_terms is not None:
            band.divider_sections.append(divider_terms.subset(cols[divider_cols]))


def road_channel_indices(manifest: StoreManifest) -> list[int]:
    """Indices in ``gt`` of the channels that are road surface (the dataset adapter's road_channels)."""
    indices = (manifest.gt_channel_index(c) for c in get_adapter(manifest.dataset).road_channels)
    return [i for i in indices if i is not None]
