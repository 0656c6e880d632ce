"""The corruptions of the SD prior: pure functions of a sample's clean polylines (no torch, no files).

:func:`corrupt_polylines` applies a :class:`sdprep.sdprior.spec.CorruptionSpec` to one sample's
polylines (:class:`sdprep.sdprior.polylines.SdPolylines`, ego frame) and returns the corrupted ones,
clipped to the sample's SD range; :func:`corrupt_batch` does the same for a batch of samples
(:class:`sdprep.sdprior.polylines.SdBatch`) in one numpy pass per member, and
:func:`corrupt_stages` in the two stages the Dataset uses (the polylines a tile is drawn from, then
the raster members, :data:`RASTER_MEMBERS`, whose tile edits :mod:`sdprep.sdprior.draw` makes). Its
draws are keyed, never taken from a global generator:

- city-level members (``outdated``, ``delete``, ``reclass``, ``offset``, ``warp``) by (seed, epoch,
  city, member) and the way's ``osm_id`` (a 64-bit mix of them,
  :func:`sdprep.sdprior.keys.way_uniforms`), or a field of the map frame (``warp``,
  :mod:`sdprep.sdprior.warp`): a way deleted, re-classed or moved is so in every sample that sees it,
  as in a stale or wrong map;
- per-sample members (``simplify``, which draws nothing, ``mask``, ``pose``) by (seed, epoch, sample
  token, member): what changes from one drive to the next (the prior's coverage, the localisation).

``epoch`` is 0 for evaluation; training passes its epoch so that augmentation draws anew.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final, NamedTuple

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sdprep.frames.tile import TileSpec
from sdprep.raster.vectors import VECTOR_CLASSES
from sdprep.sdprior.keys import BatchContext, way_uniforms
from sdprep.sdprior.polylines import F64, SdBatch, SdPolylines, cut_on_grids, douglas_peucker
from sdprep.sdprior.spec import BY_NAME, NAMES, CorruptionSpec, level_magnitudes
from sdprep.sdprior.warp import warp_displacement

#: Phantom ways of ``outdated``: a copy of a real way moved this far (metres, uniform), to its side.
PHANTOM_DISTANCE_M: Final[tuple[float, float]] = (20.0, 60.0)
#: P-MapNet's mask grids: cells a side of the prior (its ``mask_ratio`` patches).
MASK_GRIDS: Final[tuple[int, ...]] = (25, 20, 10, 8)


def pose_shifts(u: F64, max_shift_m: ArrayLike, max_yaw_deg: ArrayLike) -> F64:
    """(n, 3) (dx_m, dy_m, yaw_rad) of uniforms ``u`` (n, 3).

    A shift uniform in a disc of ``max_shift_m``, a yaw uniform in +-``max_yaw_deg`` (the bounds
    broadcast against n).
    """
    shift = np.asarray(max_shift_m, np.float64)
    yaw_max = np.asarray(max_yaw_deg, np.float64)
    r = shift * np.sqrt(u[:, 0])
    a = 0.0 + (2.0 * math.pi - 0.0) * u[:, 1]  # rng.uniform(0, 2 pi)'s arithmetic
    yaw = np.radians(-yaw_max + (yaw_max - -yaw_max) * u[:, 2])
    out: F64 = np.stack([r * np.cos(a), r * np.sin(a), yaw], axis=1)
    return out


def draw_pose_shift(
    rng: np.random.Generator, max_shift_m: float, max_yaw_deg: float
) -> tuple[float, float, float]:
    """(dx_m, dy_m, yaw_rad): a shift uniform in a disc of ``max_shift_m``, a yaw in +-``max_yaw_deg``.

    The paper's SD-position noise (its Table IV protocol); :class:`sdprep.bev.noise.SdNoise` draws it,
    the suite's ``pose`` member draws the same :func:`pose_shifts` from hashed uniforms.
    """
    dx, dy, yaw = pose_shifts(rng.random(3)[None, :], max_shift_m, max_yaw_deg)[0].tolist()
    return dx, dy, yaw


def _shifted(xy: F64, shift: F64) -> F64:
    """``xy`` (V, 2) seen from egos displaced by ``shift`` (V, 3): q -> R(yaw)^T (q - d).

    The move :func:`sdprep.sdprior.draw.perturb_sd` makes of the tile (docs/model.md, SD noise).
    """
    c, s = np.cos(shift[:, 2]), np.sin(shift[:, 2])
    px, py = xy[:, 0] - shift[:, 0], xy[:, 1] - shift[:, 1]
    out: F64 = np.stack([c * px + s * py, -s * px + c * py], axis=1)
    return out


def then_shift(
    first: tuple[float, float, float], second: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The one ego displacement that is ``first``, then ``second`` in the displaced ego's frame.

    q -> R2^T (R1^T (q - d1) - d2) = (R1 R2)^T (q - (d1 + R1 d2)): the ``pose`` member's draw
    followed by the SD noise's, as one move of the tile.
    """
    dx1, dy1, yaw1 = first
    dx2, dy2, yaw2 = second
    c, s = math.cos(yaw1), math.sin(yaw1)
    return dx1 + c * dx2 - s * dy2, dy1 + s * dx2 + c * dy2, yaw1 + yaw2


def _delete(b: SdBatch, share: F64, ctx: BatchContext) -> SdBatch:
    """Ways deleted with probability ``share`` each, uniformly over ways (docs/model.md says why)."""
    ls = b.line_sample
    u = way_uniforms(b.polys.osm_id, ctx.line_keys("delete", ls), 0)
    return b.select(u >= share[ls])


def _side_normals(polys: SdPolylines) -> F64:
    """(L, 2) each polyline's unit left normal of its span: first vertex to the vertex farthest from it.

    A polyline whose vertices all coincide gets (0, 1).
    """
    first = np.take(polys.xy_m, polys.offsets[:-1], axis=0)
    line = polys.line_of_vertex
    d = polys.xy_m - np.take(first, line, axis=0)
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]  # column by column: a (V, 2) axis sum costs more
    starts = polys.offsets[:-1]
    if bool((polys.lengths > 0).all()):  # per line, its last vertex of the largest d2, in O(V)
        top = np.maximum.reduceat(d2, starts)[line]
        far = np.maximum.reduceat(np.where(d2 == top, np.arange(len(d2)), -1), starts)
    else:
        far = np.lexsort((d2, line))[polys.offsets[1:] - 1]
    span = np.take(polys.xy_m, far, axis=0) - first
    sx, sy = span[:, 0], span[:, 1]
    length = np.sqrt(sx * sx + sy * sy)
    inv = np.divide(1.0, length, out=np.zeros(len(length)), where=length > 0)
    out: F64 = np.empty((len(length), 2))
    out[:, 0] = -sy * inv
    out[:, 1] = np.where(length > 0, sx * inv, 1.0)  # all vertices at one point: (0, 1)
    return out


def _outdated(b: SdBatch, share: F64, ctx: BatchContext) -> SdBatch:
    """A stale map: ways deleted (``share``) and phantom ways added (``share`` of the ways).

    A phantom is a copy of a real way moved sideways (along the left normal of the piece's span, to
    a side and by a distance in :data:`PHANTOM_DISTANCE_M` drawn per way): the street that was
    planned, moved or closed. It keeps the way's attributes and takes the negated ``osm_id``.
    """
    polys, ls = b.polys, b.line_sample
    u_del, u_new, u_dist, u_side = way_uniforms(polys.osm_id, ctx.line_keys("outdated", ls), (1, 2, 3, 4))
    level = share[ls]
    kept = u_del >= level
    copy = np.flatnonzero(u_new < level)
    if copy.size == 0:
        return b.select(kept)
    lo, hi = PHANTOM_DISTANCE_M
    dist = lo + (hi - lo) * u_dist[copy]
    side = np.where(u_side[copy] < 0.5, 1.0, -1.0)
    kept_lines = np.flatnonzero(kept)
    owner = np.concatenate([ls[kept_lines], ls[copy]])
    order = np.argsort(owner, kind="stable")  # each sample's kept ways, then its phantoms
    out = polys.take(np.concatenate([kept_lines, copy])[order])  # one gather: kept ways and the copies
    ghost = order >= kept_lines.size  # out's line r is a phantom: the copy of way copy[order[r] - kept]
    move = np.zeros((out.n_lines, 2))
    k = order[ghost] - kept_lines.size  # the ghosts' copies, in out's order
    move[ghost] = (_side_normals(polys.take(copy)) * (side * dist)[:, None])[k]
    xy = out.xy_m + np.repeat(move, out.lengths, axis=0)
    phantom_id = np.where(ghost, -out.osm_id, out.osm_id)
    moved = SdPolylines(xy, out.offsets, out.road_class, phantom_id, out.oneway, out.lanes)
    return b.with_polys(moved, owner[order])


def _reclass(b: SdBatch, share: F64, ctx: BatchContext) -> SdBatch:
    """A ``share`` of the ways given the class next up or down the table (a tagging error is one step off)."""
    polys, ls = b.polys, b.line_sample
    u_hit, u_up = way_uniforms(polys.osm_id, ctx.line_keys("reclass", ls), (1, 2))
    hit = u_hit < share[ls]
    if not hit.any():
        return b
    top, bottom = 0, len(VECTOR_CLASSES) - 1
    cls = polys.road_class.astype(np.int64)
    step = np.where(u_up < 0.5, -1, 1)
    step = np.where(cls == top, 1, np.where(cls == bottom, -1, step))
    new = np.where(hit, cls + step, cls).astype(np.int8)
    return SdBatch(
        SdPolylines(polys.xy_m, polys.offsets, new, polys.osm_id, polys.oneway, polys.lanes), b.sample_offsets
    )


def vertex_normals(polys: SdPolylines) -> F64:
    """(V, 2) unit left normals at every vertex: the mean of its segments' normals (ends: their one)."""
    xy = polys.xy_m
    v = len(xy)
    if v == 0:
        return np.zeros((0, 2))
    x, y = xy[:, 0], xy[:, 1]
    dx, dy = x[1:] - x[:-1], y[1:] - y[:-1]  # column by column: (V, 2) axis operations cost 3x more
    length = np.sqrt(dx * dx + dy * dy)  # np.hypot costs 9x more
    on = length > 0
    on[polys.offsets[1:-1] - 1] = False  # segment k joins vertices k and k + 1 of one polyline
    inv = np.divide(1.0, length, out=np.zeros(v - 1), where=on)
    nx, ny = -dy * inv, dx * inv
    ax, ay = np.zeros(v), np.zeros(v)
    ax[:-1] = nx  # the segment after each vertex
    ay[:-1] = ny
    ax[1:] += nx  # the segment before it
    ay[1:] += ny
    norm = np.sqrt(ax * ax + ay * ay)
    scale = np.divide(1.0, norm, out=np.zeros(v), where=norm > 0)
    out: F64 = np.empty((v, 2))
    out[:, 0], out[:, 1] = ax * scale, ay * scale
    return out


def way_offsets_m(osm_id: NDArray[np.int64], sigma_m: F64, key: int | NDArray[np.uint64]) -> F64:
    """(L,) the signed lateral offset of each way: normal with ``sigma_m`` (L,), a function of the way."""
    u1, u2 = way_uniforms(osm_id, key, (1, 2))
    out: F64 = sigma_m * np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * math.pi * u2)  # Box-Muller
    return out


def _offset(b: SdBatch, sigma_m: F64, ctx: BatchContext) -> SdBatch:
    """Every way moved sideways by its own offset (:func:`way_offsets_m`), along its vertex normals."""
    polys, ls = b.polys, b.line_sample
    d = way_offsets_m(polys.osm_id, sigma_m[ls], ctx.line_keys("offset", ls))
    moved = polys.xy_m + vertex_normals(polys) * d[polys.line_of_vertex][:, None]
    return SdBatch(polys.with_xy(moved), b.sample_offsets)


def _warp(b: SdBatch, rms_m: F64, ctx: BatchContext) -> SdBatch:
    """Vertices moved by their city's warp field (:func:`warp_displacement`) where they lie (map frame).

    In complex numbers (a vertex x + iy, a rotation e^(i yaw)): the (V, 2) rows are viewed, not copied.
    """
    polys = b.polys
    vs = b.vertex_sample
    z = np.ascontiguousarray(polys.xy_m).view(np.complex128).ravel()  # ego frame
    turn = np.exp(1j * ctx.poses[:, 2])[vs]  # map_R_ego per vertex
    p_map = turn * z + (ctx.poses[:, 0] + 1j * ctx.poses[:, 1])[vs]
    d_map = np.zeros(len(z), np.complex128)
    city = np.asarray(ctx.cities, dtype=object)[vs] if len(set(ctx.cities)) > 1 else None
    for name in sorted(set(ctx.cities)):
        at = slice(None) if city is None else np.flatnonzero(city == name)
        pts = np.ascontiguousarray(p_map[at]).view(np.float64).reshape(-1, 2)
        d_map[at] = warp_displacement(ctx.city_key(name, "warp"), pts).view(np.complex128).ravel()
    moved = z + np.conj(turn) * (d_map * rms_m[vs])  # ego_R_map d = R^T d
    return SdBatch(polys.with_xy(moved.view(np.float64).reshape(-1, 2)), b.sample_offsets)


def _simplify(b: SdBatch, tolerance_m: F64, ctx: BatchContext) -> SdBatch:
    """Douglas-Peucker at ``tolerance_m`` (shapely's ``simplify``, no topology check): a navigation map.

    :func:`sdprep.sdprior.polylines.douglas_peucker`, the same vertices as shapely's without a
    GEOS geometry per polyline.
    """
    tol = tolerance_m[b.line_sample]
    return SdBatch(b.polys.with_vertices(douglas_peucker(b.polys, tol)), b.sample_offsets)


@dataclass(frozen=True)
class MaskGrid:
    """P-MapNet's patch mask of a sample's SD range: cell edges (metres, ego frame) and the masked cells."""

    xs_m: F64  # (grid + 1,) column edges
    ys_m: F64  # (grid + 1,) row edges
    masked: NDArray[np.bool_]  # (grid, grid) [row, column]

    @property
    def grid(self) -> int:
        """Cells a side."""
        return len(self.xs_m) - 1

    def boxes(self) -> NDArray[np.object_]:
        """The masked cells as shapely boxes."""
        i, j = np.nonzero(self.masked)
        out: NDArray[np.object_] = np.asarray(
            shapely.box(self.xs_m[j], self.ys_m[i], self.xs_m[j + 1], self.ys_m[i + 1]), dtype=object
        )
        return out


@functools.lru_cache(maxsize=32)
def cell_pixel_edges(t: TileSpec, grid: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(column edges, row edges) in pixels of ``t`` of a ``grid`` x ``grid`` mask: ``round(k * W / grid)``."""
    h, w = t.shape
    cols = np.round(np.arange(grid + 1) * w / grid).astype(np.int64)
    rows = np.round(np.arange(grid + 1) * h / grid).astype(np.int64)
    cols.flags.writeable = rows.flags.writeable = False  # kept and shared
    return cols, rows


@functools.lru_cache(maxsize=32)
def _cell_edges(t: TileSpec, grid: int) -> tuple[F64, F64]:
    """(column edges, row edges) in metres of a ``grid`` x ``grid`` mask on ``t``: on pixel edges."""
    cols, rows = cell_pixel_edges(t, grid)
    xs: F64 = t.x_min_m + cols.astype(np.float64) * t.res_m_per_px
    ys: F64 = t.y_min_m + rows.astype(np.float64) * t.res_m_per_px
    xs.flags.writeable = ys.flags.writeable = False  # shared by every MaskGrid of this grid
    return xs, ys


def mask_cells(ctx: BatchContext, ratio: F64) -> list[MaskGrid | None]:
    """Each sample's mask (None where its ``ratio`` is 0).

    A grid drawn from :data:`MASK_GRIDS`, ``round(ratio * grid^2)`` of its cells masked.
    The cells are drawn without replacement (the smallest of a uniform per cell); their edges fall
    on the tile's pixel edges (``round(k * W / grid)`` columns, likewise rows). A piece of line
    along an edge belongs to the cell above it (or right of it).
    """
    t = ctx.tile
    on = ratio > 0
    pick = np.full(ctx.n_samples, -1, np.int64)
    at = np.flatnonzero(on)
    pick[at] = (ctx.sample_uniforms("mask grid", 1, at)[:, 0] * len(MASK_GRIDS)).astype(np.int64)
    out: list[MaskGrid | None] = [None] * ctx.n_samples
    # a sample's first n cell draws are the same whatever n: draw the most cells once for them all
    every = ctx.sample_uniforms("mask", max(MASK_GRIDS) ** 2, at) if at.size else np.zeros((0, 0))
    for g, grid in enumerate(MASK_GRIDS):
        mine = np.flatnonzero(pick[at] == g)
        if mine.size == 0:
            continue
        rows = at[mine]
        cells = grid * grid
        xs, ys = _cell_edges(t, grid)
        draws = every[mine, :cells]
        count = np.round(ratio[rows] * cells).astype(np.int64)
        nth = np.sort(draws, axis=1)[np.arange(rows.size), np.maximum(count - 1, 0)]
        masked = (draws <= nth[:, None]) & (count[:, None] > 0)  # the count smallest (53-bit: no ties)
        for r, k in enumerate(rows.tolist()):
            out[k] = MaskGrid(xs, ys, masked[r].reshape(grid, grid))
    return out


def cut_masked(b: SdBatch, grids: Sequence[MaskGrid | None]) -> SdBatch:
    """The parts of each sample's polylines inside its masked cells (``grids[k]``, None: none) removed.

    :func:`sdprep.sdprior.polylines.cut_on_grids` (numpy only: a shapely difference with the union
    of the cells costs ten times more), one pass per grid size in the batch (the samples of a size
    share its edges); what lies outside the grid is kept.
    """
    size = np.array([0 if g is None else g.grid for g in grids])
    cut_any = size[b.line_sample] > 0
    if not cut_any.any():
        return b
    parts, sources = [], []
    for grid in sorted(set(size.tolist()) - {0}):
        rows = np.flatnonzero(size == grid)
        first = grids[int(rows[0])]
        assert first is not None
        index = np.full(len(grids), -1, np.int64)
        index[rows] = np.arange(len(rows))  # sample -> its mask among this size's
        lines = np.flatnonzero(size[b.line_sample] == grid)
        hidden = np.stack([g.masked for g in (grids[k] for k in rows.tolist()) if g is not None])
        pieces, src = cut_on_grids(
            b.polys.take(lines),
            first.xs_m,
            first.ys_m,
            hidden,
            index[b.line_sample[lines]],
            outside_hidden=False,
        )
        parts.append(pieces)
        sources.append(lines[src])
    return b.merged(~cut_any, SdPolylines.concat(parts), np.concatenate(sources))


def pose_bounds(level_magnitude: F64) -> tuple[F64, F64]:
    """(max_shift_m, max_yaw_deg) of the ``pose`` member at a magnitude (both the same number)."""
    return level_magnitude, level_magnitude


def pose_draws(magnitude: F64, ctx: BatchContext) -> F64:
    """(B, 3) each sample's (dx_m, dy_m, yaw_rad) of the ``pose`` member (0 where ``magnitude`` is)."""
    return pose_shifts(ctx.sample_uniforms("pose", 3), *pose_bounds(magnitude))


def moved_by(b: SdBatch, shifts: F64, which: NDArray[np.bool_] | None = None) -> SdBatch:
    """Each sample's polylines seen from its ego displaced by ``shifts[k]`` (B, 3); ``which``: those only."""
    vs = b.vertex_sample
    xy = _shifted(b.polys.xy_m, np.take(shifts, vs, axis=0))  # every vertex: cheaper than a masked write
    if which is not None:
        xy = np.where(which[vs][:, None], xy, b.polys.xy_m)
    return SdBatch(b.polys.with_xy(xy), b.sample_offsets)


#: The members that come last and change a tile as a raster, not by drawing it again: ``mask``
#: zeroes its masked cells (P-MapNet masks its prior's raster so), ``pose`` moves the tile as the SD
#: noise moves it (:func:`sdprep.sdprior.draw.perturb_sd`); :func:`corrupt_stages` cuts and moves
#: their polylines (:func:`cut_masked`, :func:`moved_by`).
RASTER_MEMBERS: Final[tuple[str, ...]] = ("mask", "pose")

Corruption = Callable[[SdBatch, F64, BatchContext], SdBatch]
#: name -> function(batch, per-sample magnitudes (B,), context) of the members a tile is drawn from
#: (all but :data:`RASTER_MEMBERS`), in the suite's order.
FUNCTIONS: Final[dict[str, Corruption]] = {
    "outdated": _outdated,
    "delete": _delete,
    "reclass": _reclass,
    "offset": _offset,
    "warp": _warp,
    "simplify": _simplify,
}
assert (*FUNCTIONS, *RASTER_MEMBERS) == NAMES
#: The members that may move a vertex out of the range (the others delete, keep or cut vertices).
MOVERS: Final[frozenset[str]] = frozenset({"outdated", "offset", "warp", "pose"})
#: The members that may leave a sample's lines exactly as they were at a level > 0 (none of its
#: ways drawn, nothing to simplify); the others move every vertex.
MAY_KEEP: Final[frozenset[str]] = frozenset({"outdated", "delete", "simplify"})
#: The members that change the polylines' classes only (not where any line runs).
CLASS_ONLY: Final[frozenset[str]] = frozenset({"reclass"})


class CorruptedBatch(NamedTuple):
    """What :func:`corrupt_batch` returns: the polylines and, per sample (B,), what changed."""

    batch: SdBatch
    changed: NDArray[np.bool_]  # some member applied to the sample (its level > 0)
    lines_changed: NDArray[np.bool_]  # where its lines run changed (moved, added, deleted or cut)


@dataclass(frozen=True)
class TileEdits:
    """What the raster members (:data:`RASTER_MEMBERS`) do to each sample's tile of a batch."""

    masks: list[MaskGrid | None]  # per sample its ``mask`` grid (None: not masked)
    shifts: F64  # (B, 3) its ``pose`` draw (dx_m, dy_m, yaw_rad); 0 where not posed
    posed: NDArray[np.bool_]  # (B,) ``pose`` applies

    @property
    def masked(self) -> NDArray[np.bool_]:
        """(B,) ``mask`` applies."""
        return np.array([g is not None for g in self.masks], bool)


class CorruptionStages(NamedTuple):
    """:func:`corrupt_stages`: a batch's polylines before and after the raster members, and what changed."""

    lines: SdBatch  # after the members before RASTER_MEMBERS: what a tile is drawn from
    final: SdBatch | None  # after every member (None when not asked for)
    changed: NDArray[np.bool_]  # (B,) some member applied (its level > 0)
    lines_changed: NDArray[np.bool_]  # (B,) ``lines`` may run elsewhere than the clean polylines
    classes_changed: NDArray[np.bool_]  # (B,) a member that changes classes only applied
    edits: TileEdits


def member_magnitudes(spec: CorruptionSpec, ctx: BatchContext) -> dict[str, F64]:
    """Per member that applies to some sample of the batch, its magnitude per sample (B,).

    Every member of ``spec`` at its level; in ``mix`` mode one member per sample, drawn uniformly
    among the spec's, at a level drawn uniformly in [0, its LEVEL] (0 elsewhere).
    """
    n = ctx.n_samples
    if not spec.mix:
        return {name: np.full(n, BY_NAME[name].magnitude(level)) for name, level in spec.levels if level > 0}
    u = ctx.sample_uniforms("mix", 2)
    pick = (u[:, 0] * len(spec.levels)).astype(np.int64)
    top = np.array([lv for _, lv in spec.levels])[pick]
    level = u[:, 1] * top
    anchors = np.array([BY_NAME[name].anchors for name, _ in spec.levels])[pick]  # (B, 4)
    mag = level_magnitudes(anchors, level)  # every sample's magnitude of the member it drew, at once
    out: dict[str, F64] = {}
    for m in np.unique(pick[level > 0]).tolist():
        name = spec.levels[m][0]
        out[name] = np.where((pick == m) & (level > 0), mag, 0.0)
    return {name: out[name] for name, _ in spec.levels if name in out}  # in the suite's order


def _apply_all(batch: SdBatch, mags: dict[str, F64], ctx: BatchContext) -> SdBatch:
    """Every member of ``mags`` on the whole batch, in the suite's order."""
    out = batch
    for name, mag in mags.items():
        out = FUNCTIONS[name](out, mag, ctx)
    return out


def _apply_mix(batch: SdBatch, mags: dict[str, F64], ctx: BatchContext) -> SdBatch:
    """``mix``: each member on the samples that drew it only (one member per sample).

    The samples are grouped by member (one reorder), each member runs on its group's contiguous
    slice, and the groups are joined and put back in order (one more): a member's fixed cost is
    paid once per batch, not once per sample.
    """
    groups = [(name, np.flatnonzero(mag > 0)) for name, mag in mags.items()]
    drawn = np.concatenate([rows for _, rows in groups])
    taken = np.bincount(drawn, minlength=ctx.n_samples)
    assert int(taken.max(initial=0)) <= 1, "mix draws one member per sample"
    rest = np.flatnonzero(taken == 0)
    order = np.concatenate([drawn, rest])
    grouped = batch.take_samples(order)
    parts, at = [], 0
    for name, rows in groups:
        part = grouped.slice_samples(at, at + len(rows))
        parts.append(FUNCTIONS[name](part, mags[name][rows], ctx.subset(rows)))
        at += len(rows)
    parts.append(grouped.slice_samples(at, ctx.n_samples))
    return SdBatch.concat(parts).take_samples(np.argsort(order))


def corrupt_stages(
    batch: SdBatch,
    spec: CorruptionSpec,
    *,
    tokens: Sequence[str],
    cities: Sequence[str],
    poses: ArrayLike,
    tile: TileSpec,
    seed: int | None = None,
    epoch: int = 0,
    clip: bool = True,
    final: bool = True,
) -> CorruptionStages:
    """:func:`corrupt_batch` in its two stages: the polylines a tile is drawn from, then the raster members.

    ``lines``: the polylines after every member but :data:`RASTER_MEMBERS` (unclipped); ``edits``:
    each sample's mask grid and pose draw; ``final`` (when asked for): ``lines`` cut by the masks and
    moved by the poses, clipped to ``tile`` when ``clip`` and a member moved vertices. A sample's
    ``lines_changed`` is False where no member before the raster ones changed where its lines run:
    none applied, or those that may leave them as they were (:data:`MAY_KEEP`: a deletion that drew
    none of its ways) left them vertex for vertex the clean ones.
    """
    ctx = BatchContext.create(
        spec.seed if seed is None else int(seed),
        int(epoch),
        tuple(str(t) for t in tokens),
        tuple(str(c) for c in cities),
        np.asarray(poses, np.float64).reshape(-1, 3),
        tile,
    )
    if not (ctx.n_samples == batch.n_samples == len(ctx.cities) == len(ctx.poses)):
        raise ValueError(
            f"corrupt_batch: {batch.n_samples} samples, {ctx.n_samples} tokens, {len(ctx.cities)} cities, "
            f"{len(ctx.poses)} poses"
        )
    mags = member_magnitudes(spec, ctx)
    changed = np.zeros(ctx.n_samples, bool)
    moved = np.zeros(ctx.n_samples, bool)
    classes = np.zeros(ctx.n_samples, bool)
    surely = np.zeros(ctx.n_samples, bool)  # a member that moves every line it is on applied
    for name, mag in mags.items():
        changed |= mag > 0
        if name in CLASS_ONLY:
            classes |= mag > 0
        elif name not in RASTER_MEMBERS:
            moved |= mag > 0
            if name not in MAY_KEEP:
                surely |= mag > 0
    before = {n: m for n, m in mags.items() if n not in RASTER_MEMBERS}
    if not spec.mix:
        lines = _apply_all(batch, before, ctx)
    else:
        lines = _apply_mix(batch, before, ctx) if (moved | classes).any() else batch
    lines_changed = moved
    maybe = moved & ~surely  # only members that may leave a sample's lines as they were applied
    if maybe.any():
        lines_changed = moved & ~lines.same_lines(batch, maybe)
    zero = np.zeros(ctx.n_samples)
    edits = TileEdits(
        mask_cells(ctx, mags["mask"]) if "mask" in mags else [None] * ctx.n_samples,
        pose_draws(mags["pose"], ctx) if "pose" in mags else np.zeros((ctx.n_samples, 3)),
        mags.get("pose", zero) > 0,
    )
    out = None
    if final:
        out = cut_masked(lines, edits.masks)
        if edits.posed.any():
            out = moved_by(out, edits.shifts, edits.posed)
        if clip and any(n in MOVERS for n in mags):
            out = out.clipped(tile)
    return CorruptionStages(lines, out, changed, lines_changed, classes, edits)


def corrupt_batch(
    batch: SdBatch,
    spec: CorruptionSpec,
    *,
    tokens: Sequence[str],
    cities: Sequence[str],
    poses: ArrayLike,
    tile: TileSpec,
    seed: int | None = None,
    epoch: int = 0,
    clip: bool = True,
) -> CorruptedBatch:
    """A batch's polylines under ``spec`` (module docstring), and which samples it changed and how.

    Per sample k: ``tokens[k]``, ``cities[k]`` (its map's name) and ``poses[k]`` (x_m, y_m, yaw_rad,
    map frame) key the draws as :func:`corrupt_polylines` says; the result is the same as corrupting
    each sample alone (tests/sdprior/test_batch.py), one numpy pass per member for the whole batch.
    A sample no member changes (every level 0, or ``mix`` drew level 0) keeps its polylines.
    """
    st = corrupt_stages(
        batch, spec, tokens=tokens, cities=cities, poses=poses, tile=tile, seed=seed, epoch=epoch, clip=clip
    )
    assert st.final is not None
    return CorruptedBatch(st.final, st.changed, st.lines_changed | st.edits.masked | st.edits.posed)


def corrupt_polylines(
    polylines: SdPolylines,
    spec: CorruptionSpec,
    *,
    token: str,
    city: str,
    pose: tuple[float, float, float],
    tile: TileSpec,
    seed: int | None = None,
    epoch: int = 0,
    clip: bool = True,
) -> SdPolylines:
    """The sample's polylines under ``spec`` (module docstring), clipped to ``tile``'s range.

    ``polylines``: the clean ones, ego frame; ``token``: the sample token; ``city``: its map's name;
    ``pose``: the ego pose (x_m, y_m, yaw_rad) in the map frame (``warp`` is a field of the map
    frame); ``tile``: the range they live in (the store's SD tile, margin included); ``seed``: instead
    of ``spec.seed``; ``epoch``: training augmentation's epoch (0 to evaluate); ``clip``: False leaves
    moved vertices beyond the range (for a caller that clips or draws anyway: the Dataset draws the
    tile from them, which lights the range's edge pixels as the rasterizer would, and clips the
    polylines it returns to its own tile once). A spec that changes nothing here (levels all 0, or
    ``mix`` drew level 0) returns ``polylines`` itself. :func:`corrupt_batch` of one sample.
    """
    bad, changed, _ = corrupt_batch(
        SdBatch.of([polylines]),
        spec,
        tokens=[token],
        cities=[city],
        poses=[pose],
        tile=tile,
        seed=seed,
        epoch=epoch,
        clip=clip,
    )
    return bad.polys if bool(changed[0]) else polylines


__all__ = [
    "CLASS_ONLY",
    "FUNCTIONS",
    "MASK_GRIDS",
    "MAY_KEEP",
    "MOVERS",
    "PHANTOM_DISTANCE_M",
    "RASTER_MEMBERS",
    "CorruptedBatch",
    "CorruptionStages",
    "MaskGrid",
    "TileEdits",
    "cell_pixel_edges",
    "corrupt_batch",
    "corrupt_polylines",
    "corrupt_stages",
    "cut_masked",
    "draw_pose_shift",
    "mask_cells",
    "member_magnitudes",
    "moved_by",
    "pose_bounds",
    "pose_draws",
    "pose_shifts",
    "then_shift",
    "vertex_normals",
    "way_offsets_m",
]
