"""The corruptions of the SD prior: pure functions of a sample's clean polylines (no torch, no files).

:func:`corrupt_polylines` applies a :class:`sdprep.sdprior.spec.CorruptionSpec` to one sample's
polylines (:class:`sdprep.sdprior.polylines.SdPolylines`, ego frame) and returns the corrupted ones,
clipped to the sample's SD range. Its draws are keyed, never taken from a global generator:

- city-level members (``outdated``, ``delete``, ``reclass``, ``offset``, ``warp``) by (seed, epoch,
  city, member) and the way's ``osm_id`` (a 64-bit mix of them, :func:`way_uniforms`), or a field of
  the map frame (``warp``): a way deleted, re-classed or moved is so in every sample that sees it,
  as in a stale or wrong map;
- per-sample members (``simplify``, which draws nothing, ``mask``, ``pose``) by (seed, epoch, sample
  token, member): what changes from one drive to the next (the prior's coverage, the localisation).

``epoch`` is 0 for evaluation; training passes its epoch so that augmentation draws anew.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.raster.vectors import VECTOR_CLASSES
from sdprep.sdprior.polylines import F64, SdPolylines, cut_on_grid
from sdprep.sdprior.spec import BY_NAME, NAMES, CorruptionSpec

#: Phantom ways of ``outdated``: a copy of a real way moved this far (metres, uniform), to its side.
PHANTOM_DISTANCE_M: Final[tuple[float, float]] = (20.0, 60.0)
#: Correlation length of the ``warp`` field (its RBF kernel's scale), metres.
WARP_SCALE_M: Final[float] = 100.0
#: Random Fourier features of the warp field (per component).
WARP_FEATURES: Final[int] = 64
#: P-MapNet's mask grids: cells a side of the prior (its ``mask_ratio`` patches).
MASK_GRIDS: Final[tuple[int, ...]] = (25, 20, 10, 8)
_GOLDEN: Final = np.uint64(0x9E3779B97F4A7C15)
_M1: Final = np.uint64(0xBF58476D1CE4E5B9)
_M2: Final = np.uint64(0x94D049BB133111EB)


def stable_key(*parts: int | str) -> int:
    """A 64-bit integer of ``parts`` that is the same in every process (Python's ``hash`` is salted)."""
    digest = hashlib.blake2b("\x1f".join(str(p) for p in parts).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little")


def _mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """splitmix64's finaliser, elementwise (wrapping uint64 arithmetic)."""
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    out: NDArray[np.uint64] = z ^ (z >> np.uint64(31))
    return out


def _mix64_int(x: int) -> int:
    """:func:`_mix64` of one Python integer (the same bits)."""
    mask = (1 << 64) - 1
    z = (x + 0x9E3779B97F4A7C15) & mask
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    return z ^ (z >> 31)


def way_uniforms(osm_id: NDArray[np.int64], key: int, salt: int | tuple[int, ...]) -> F64:
    """(L,) uniforms in [0, 1), one per way: a function of (``key``, ``salt``, the way's id) only.

    With a tuple of salts, (len(salts), L): one row per salt, in one pass.
    """
    salts = (salt,) if isinstance(salt, int) else salt
    k = np.array([_mix64_int(key ^ (x * 0x632BE59BD9B4E019 % (1 << 64))) for x in salts], np.uint64)
    with np.errstate(over="ignore"):
        h = _mix64(np.asarray(osm_id, np.int64).view(np.uint64)[None, :] ^ k[:, None])
        h = h[0] if isinstance(salt, int) else h
    out: F64 = (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
    return out


def draw_pose_shift(
    rng: np.random.Generator, max_shift_m: float, max_yaw_deg: float
) -> tuple[float, float, float]:
    """(dx_m, dy_m, yaw_rad): a shift uniform in a disc of ``max_shift_m``, a yaw in +-``max_yaw_deg``.

    The paper's SD-position noise (its Table IV protocol); :class:`sdprep.bev.noise.SdNoise` draws it.
    """
    r = max_shift_m * math.sqrt(rng.uniform())
    a = rng.uniform(0.0, 2.0 * math.pi)
    yaw = math.radians(rng.uniform(-max_yaw_deg, max_yaw_deg))
    return r * math.cos(a), r * math.sin(a), yaw


def shift_polylines(polys: SdPolylines, shift: tuple[float, float, float]) -> SdPolylines:
    """The polylines seen from an ego displaced by ``shift`` = (dx_m, dy_m, yaw_rad): q -> R(yaw)^T (q - d).

    The move :func:`sdprep.bev.noise.perturb_sd` makes of the tile (docs/model.md, SD noise).
    """
    dx, dy, yaw = shift
    c, s = math.cos(yaw), math.sin(yaw)
    px, py = polys.xy_m[:, 0] - dx, polys.xy_m[:, 1] - dy
    return polys.with_xy(np.stack([c * px + s * py, -s * px + c * py], axis=1))


@dataclass(frozen=True)
class SampleContext:
    """What a corruption may key its draws on, and the range its output is clipped to."""

    seed: int
    epoch: int
    token: str
    city: str
    pose: tuple[float, float, float]  # the ego pose in the map frame (x_m, y_m, yaw_rad)
    tile: TileSpec  # the range of the polylines (the store's SD tile, margin included)

    def city_key(self, member: str) -> int:
        """The key of a city-level member's draws."""
        return stable_key("city", self.seed, self.epoch, self.city, member)

    def sample_rng(self, member: str) -> np.random.Generator:
        """The generator of a per-sample member's draws."""
        return np.random.default_rng(stable_key("sample", self.seed, self.epoch, self.token, member))

    def sample_uniforms(self, member: str, n: int) -> F64:
        """(n,) uniforms in [0, 1) of a per-sample member (hashed: cheaper than a generator)."""
        key = stable_key("sample", self.seed, self.epoch, self.token, member)
        return way_uniforms(np.arange(n, dtype=np.int64), key, 0)


def _delete(polys: SdPolylines, share: float, ctx: SampleContext) -> SdPolylines:
    """Ways deleted with probability ``share`` each, uniformly over ways (docs/model.md says why)."""
    u = way_uniforms(polys.osm_id, ctx.city_key("delete"), 0)
    return polys.take(u >= share)


def _side_normals(polys: SdPolylines) -> F64:
    """(L, 2) each polyline's unit left normal of its span: first vertex to the vertex farthest from it.

    A polyline whose vertices all coincide gets (0, 1).
    """
    first = polys.xy_m[polys.offsets[:-1]]
    line = polys.line_of_vertex
    d2 = np.sum((polys.xy_m - first[line]) ** 2, axis=1)
    far = np.lexsort((d2, line))[polys.offsets[1:] - 1]  # per line, its vertex of the largest d2
    span = polys.xy_m[far] - first
    length = np.hypot(span[:, 0], span[:, 1])
    out: F64 = np.stack([-span[:, 1], span[:, 0]], axis=1) / np.where(length > 0, length, 1.0)[:, None]
    out[length == 0] = (0.0, 1.0)
    return out


def _outdated(polys: SdPolylines, share: float, ctx: SampleContext) -> SdPolylines:
    """A stale map: ways deleted (``share``) and phantom ways added (``share`` of the ways).

    A phantom is a copy of a real way moved sideways (along the left normal of the piece's span, to
    a side and by a distance in :data:`PHANTOM_DISTANCE_M` drawn per way): the street that was
    planned, moved or closed. It keeps the way's attributes and takes the negated ``osm_id``.
    """
    u_del, u_new, u_dist, u_side = way_uniforms(polys.osm_id, ctx.city_key("outdated"), (1, 2, 3, 4))
    kept = polys.take(u_del >= share)
    copy = np.flatnonzero(u_new < share)
    if copy.size == 0:
        return kept
    lo, hi = PHANTOM_DISTANCE_M
    dist = lo + (hi - lo) * u_dist[copy]
    side = np.where(u_side[copy] < 0.5, 1.0, -1.0)
    move = _side_normals(polys)[copy] * (side * dist)[:, None]
    src = polys.take(copy)
    moved = src.xy_m + np.repeat(move, src.lengths, axis=0)
    phantom = SdPolylines(moved, src.offsets, src.road_class, -src.osm_id, src.oneway, src.lanes)
    return SdPolylines.concat([kept, phantom])


def _reclass(polys: SdPolylines, share: float, ctx: SampleContext) -> SdPolylines:
    """A ``share`` of the ways given the class next up or down the table (a tagging error is one step off)."""
    key = ctx.city_key("reclass")
    hit = way_uniforms(polys.osm_id, key, 1) < share
    if not hit.any():
        return polys
    up = way_uniforms(polys.osm_id, key, 2) < 0.5
    top, bottom = 0, len(VECTOR_CLASSES) - 1
    cls = polys.road_class.astype(np.int64)
    step = np.where(up, -1, 1)
    step = np.where(cls == top, 1, np.where(cls == bottom, -1, step))
    new = np.where(hit, cls + step, cls).astype(np.int8)
    return SdPolylines(polys.xy_m, polys.offsets, new, polys.osm_id, polys.oneway, polys.lanes)


def vertex_normals(polys: SdPolylines) -> F64:
    """(V, 2) unit left normals at every vertex: the mean of its segments' normals (ends: their one)."""
    xy = polys.xy_m
    v = len(xy)
    if v == 0:
        return np.zeros((0, 2))
    seg = xy[1:] - xy[:-1]
    last = np.zeros(v, bool)
    last[polys.offsets[1:] - 1] = True
    valid = ~last[:-1]  # segment k joins vertices k and k + 1 of one polyline
    length = np.hypot(seg[:, 0], seg[:, 1])
    n = np.stack([-seg[:, 1], seg[:, 0]], axis=1) / np.where(length > 0, length, 1.0)[:, None]
    n[~valid | (length == 0)] = 0.0
    acc = np.zeros((v, 2))
    acc[:-1] += n  # the segment after each vertex
    acc[1:] += n  # the segment before it
    norm = np.hypot(acc[:, 0], acc[:, 1])
    out: F64 = acc / np.where(norm > 0, norm, 1.0)[:, None]
    return out


def way_offsets_m(polys: SdPolylines, sigma_m: float, ctx: SampleContext) -> F64:
    """(L,) the signed lateral offset of each way: normal with ``sigma_m``, a function of the way."""
    u1, u2 = way_uniforms(polys.osm_id, ctx.city_key("offset"), (1, 2))
    out: F64 = sigma_m * np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * math.pi * u2)  # Box-Muller
    return out


def _offset(polys: SdPolylines, sigma_m: float, ctx: SampleContext) -> SdPolylines:
    """Every way moved sideways by its own offset (:func:`way_offsets_m`), along its vertex normals."""
    d = way_offsets_m(polys, sigma_m, ctx)
    return polys.with_xy(polys.xy_m + vertex_normals(polys) * d[polys.line_of_vertex][:, None])


def warp_field(ctx: SampleContext, rms_m: float) -> Callable[[F64], F64]:
    """The city's smooth displacement field (map frame -> (N, 2) metres) of RMS ``rms_m``.

    Random Fourier features of a Gaussian kernel of scale :data:`WARP_SCALE_M`, independent per
    component: E|D|^2 = rms_m^2, and the mean of |D|^2 over an area much larger than the scale is
    rms_m^2 whatever the draw (the features' cross terms average out).
    """
    rng = np.random.default_rng(ctx.city_key("warp"))
    w = rng.normal(0.0, 1.0 / WARP_SCALE_M, size=(2, WARP_FEATURES, 2))
    phase = rng.uniform(0.0, 2.0 * math.pi, size=(2, WARP_FEATURES))
    amp = rms_m / math.sqrt(2.0) * math.sqrt(2.0 / WARP_FEATURES)

    def field(p: F64) -> F64:
        out: F64 = np.stack([np.cos(p @ w[c].T + phase[c]).sum(axis=1) for c in range(2)], axis=1) * amp
        return out

    return field


def _warp(polys: SdPolylines, rms_m: float, ctx: SampleContext) -> SdPolylines:
    """Vertices moved by the city's warp field, evaluated where they lie in the map frame."""
    x, y, yaw = ctx.pose
    rot = rotation_2d(yaw)  # map_R_ego
    p_map = polys.xy_m @ rot.T + np.array([x, y])
    d_map = warp_field(ctx, rms_m)(p_map)
    return polys.with_xy(polys.xy_m + d_map @ rot)  # ego_R_map d = R^T d


def _simplify(polys: SdPolylines, tolerance_m: float, ctx: SampleContext) -> SdPolylines:
    """Douglas-Peucker at ``tolerance_m`` (shapely's ``simplify``, no topology check): a navigation map."""
    simple = shapely.simplify(polys.geometries(), tolerance_m, preserve_topology=False)
    return polys.from_geometries(np.asarray(simple, dtype=object), np.arange(polys.n_lines, dtype=np.int64))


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


def mask_cells(ctx: SampleContext, ratio: float) -> MaskGrid:
    """The sample's mask: a grid drawn from :data:`MASK_GRIDS`, ``round(ratio * grid^2)`` cells masked.

    The cells are drawn without replacement; their edges fall on the tile's pixel edges
    (``round(k * W / grid)`` columns, likewise rows). A piece of line along an edge belongs to the
    cell above it (or right of it).
    """
    grid = MASK_GRIDS[int(ctx.sample_uniforms("mask grid", 1)[0] * len(MASK_GRIDS))]
    t = ctx.tile
    h, w = t.shape
    xs = t.x_min_m + np.round(np.arange(grid + 1) * w / grid) * t.res_m_per_px
    ys = t.y_min_m + np.round(np.arange(grid + 1) * h / grid) * t.res_m_per_px
    masked = np.zeros(grid * grid, bool)
    masked[np.argsort(ctx.sample_uniforms("mask", grid * grid))[: round(ratio * grid * grid)]] = True
    return MaskGrid(xs, ys, masked.reshape(grid, grid))


def cut_by_mask(polys: SdPolylines, mask: MaskGrid) -> SdPolylines:
    """The polylines less their parts inside the masked cells, cut exactly at the cells' edges.

    :func:`sdprep.sdprior.polylines.cut_on_grid` (numpy only: a shapely difference with the union of
    the cells costs ten times more); what lies outside the grid is kept.
    """
    return cut_on_grid(polys, mask.xs_m, mask.ys_m, mask.masked, outside_hidden=False)


def _mask(polys: SdPolylines, ratio: float, ctx: SampleContext) -> SdPolylines:
    """The parts of the polylines inside the sample's masked cells (:func:`mask_cells`) removed."""
    if polys.n_lines == 0:
        return polys
    return cut_by_mask(polys, mask_cells(ctx, ratio))


def pose_bounds(level_magnitude: float) -> tuple[float, float]:
    """(max_shift_m, max_yaw_deg) of the ``pose`` member at a magnitude (both the same number)."""
    return level_magnitude, level_magnitude


def _pose(polys: SdPolylines, magnitude: float, ctx: SampleContext) -> SdPolylines:
    """The prior seen from a displaced ego (the SD noise, :func:`draw_pose_shift`), per sample."""
    shift = draw_pose_shift(ctx.sample_rng("pose"), *pose_bounds(magnitude))
    return shift_polylines(polys, shift)


Corruption = Callable[[SdPolylines, float, SampleContext], SdPolylines]
#: name -> function(polylines, magnitude, context), in the suite's order.
FUNCTIONS: Final[dict[str, Corruption]] = {
    "outdated": _outdated,
    "delete": _delete,
    "reclass": _reclass,
    "offset": _offset,
    "warp": _warp,
    "simplify": _simplify,
    "mask": _mask,
    "pose": _pose,
}
assert tuple(FUNCTIONS) == NAMES
#: The members that may move a vertex out of the range (the others delete, keep or cut vertices).
MOVERS: Final[frozenset[str]] = frozenset({"outdated", "offset", "warp", "pose"})


def active_levels(spec: CorruptionSpec, ctx: SampleContext) -> list[tuple[str, float]]:
    """The (member, level) pairs that apply to this sample: all of them, or one drawn in ``mix`` mode."""
    if not spec.mix:
        return [(n, lv) for n, lv in spec.levels if lv > 0]
    pick, level = ctx.sample_uniforms("mix", 2)
    name, top = spec.levels[int(pick * len(spec.levels))]
    return [(name, float(level * top))] if top > 0 else []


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
    polylines it returns to its own tile once). A spec whose levels are all 0 returns ``polylines``
    itself.
    """
    ctx = SampleContext(
        spec.seed if seed is None else int(seed), int(epoch), str(token), str(city), pose, tile
    )
    out = polylines
    levels = active_levels(spec, ctx)
    for name, level in levels:
        out = FUNCTIONS[name](out, BY_NAME[name].magnitude(level), ctx)
    return out.clipped(tile) if clip and any(n in MOVERS for n, _ in levels) else out


__all__ = [
    "FUNCTIONS",
    "MASK_GRIDS",
    "PHANTOM_DISTANCE_M",
    "WARP_FEATURES",
    "WARP_SCALE_M",
    "MaskGrid",
    "SampleContext",
    "active_levels",
    "corrupt_polylines",
    "cut_by_mask",
    "draw_pose_shift",
    "mask_cells",
    "pose_bounds",
    "shift_polylines",
    "stable_key",
    "vertex_normals",
    "warp_field",
    "way_offsets_m",
    "way_uniforms",
]
