"""One sample's SD polylines as the corruption suite reads and writes them: packed, torch-free.

:class:`SdPolylines` holds a sample's ways in its ego frame (x forward, y left, metres): every
polyline's vertices one after the other (``xy_m`` (V, 2) float64) with ``offsets`` (L + 1,) (polyline
l is ``xy_m[offsets[l]:offsets[l + 1]]``) and per-polyline attributes: ``road_class`` (an index into
:data:`sdprep.raster.vectors.VECTOR_CLASSES`), ``osm_id`` (negative: a phantom way the suite added,
the negated id of the way it copies), ``oneway`` (+1 / -1 / 0) and ``lanes`` (0 unknown). It converts
from a row of the store's :class:`sdprep.raster.vectors.PolylineShard` and from lists of arrays (what
an exporter holds); :class:`SdBatch` holds several samples' and converts to and from a shard.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sdprep.frames.tile import TileSpec
from sdprep.raster.tiles import ranges
from sdprep.raster.vectors import VECTOR_CLASSES, PolylineShard

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class SdPolylines:
    """A sample's polylines, packed (module docstring); arrays are never changed in place."""

    xy_m: F64  # (V, 2) ego frame, metres
    offsets: I64  # (L + 1,)
    road_class: NDArray[np.int8]  # (L,) index into VECTOR_CLASSES
    osm_id: I64  # (L,)
    oneway: NDArray[np.int8]  # (L,)
    lanes: NDArray[np.int16]  # (L,)

    def __post_init__(self) -> None:
        n = len(self.offsets) - 1
        if self.xy_m.ndim != 2 or self.xy_m.shape[1] != 2 or n < 0 or int(self.offsets[-1]) != len(self.xy_m):
            raise ValueError(f"SdPolylines: xy_m {self.xy_m.shape} and offsets {self.offsets.shape} disagree")
        if not len(self.road_class) == len(self.osm_id) == len(self.oneway) == len(self.lanes) == n:
            for name in ("road_class", "osm_id", "oneway", "lanes"):
                if len(getattr(self, name)) != n:
                    raise ValueError(
                        f"SdPolylines: {name} has {len(getattr(self, name))} values for {n} polylines"
                    )

    @property
    def n_lines(self) -> int:
        """L: polylines."""
        return len(self.offsets) - 1

    @cached_property
    def lengths(self) -> I64:
        """(L,) vertices per polyline."""
        out: I64 = self.offsets[1:] - self.offsets[:-1]  # np.diff's Python wrapper costs more
        return out

    @cached_property
    def line_of_vertex(self) -> I64:
        """(V,) the polyline each vertex belongs to."""
        out: I64 = np.repeat(np.arange(self.n_lines, dtype=np.int64), self.lengths)
        return out

    @property
    def lines(self) -> list[F64]:
        """The polylines as (n_l, 2) arrays (views of ``xy_m``)."""
        o = self.offsets.tolist()
        return [self.xy_m[a:b] for a, b in zip(o[:-1], o[1:], strict=True)]

    @property
    def class_names(self) -> list[str]:
        """Each polyline's road class by name."""
        return [VECTOR_CLASSES[int(c)] for c in self.road_class]

    def with_xy(self, xy_m: ArrayLike) -> SdPolylines:
        """The same polylines and attributes with moved vertices ``xy_m`` (V, 2)."""
        return SdPolylines(
            np.asarray(xy_m, np.float64), self.offsets, self.road_class, self.osm_id, self.oneway, self.lanes
        )

    def take(self, which: ArrayLike) -> SdPolylines:
        """The polylines ``which`` (indices or a boolean mask over L), in that order."""
        sel = np.asarray(which)
        if sel.dtype == bool:  # a mask keeps the order: the vertices by one repeat of it
            lengths = self.lengths[sel]
            return SdPolylines(
                np.compress(np.repeat(sel, self.lengths), self.xy_m, axis=0),
                np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                self.road_class[sel],
                self.osm_id[sel],
                self.oneway[sel],
                self.lanes[sel],
            )
        idx = sel.astype(np.int64)
        starts, stops = self.offsets[:-1][idx], self.offsets[1:][idx]
        return SdPolylines(
            np.take(self.xy_m, ranges(starts, stops), axis=0),
            np.concatenate([[0], np.cumsum(stops - starts)]).astype(np.int64),
            self.road_class[idx],
            self.osm_id[idx],
            self.oneway[idx],
            self.lanes[idx],
        )

    def geometries(self) -> NDArray[np.object_]:
        """(L,) shapely LineStrings of the polylines (each needs >= 2 vertices)."""
        if self.n_lines == 0:
            return np.array([], dtype=object)
        out: NDArray[np.object_] = np.asarray(
            shapely.linestrings(self.xy_m, indices=self.line_of_vertex), dtype=object
        )
        return out

    def with_vertices(self, keep: NDArray[np.bool_]) -> SdPolylines:
        """The same polylines and attributes with the vertices where ``keep`` (V,) is set only."""
        counts = np.add.reduceat(keep, self.offsets[:-1]) if self.n_lines else np.zeros(0, np.int64)
        counts = np.where(self.lengths > 0, counts, 0)  # reduceat of an empty range reads its start
        return SdPolylines(
            np.compress(keep, self.xy_m, axis=0),
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            self.road_class,
            self.osm_id,
            self.oneway,
            self.lanes,
        )

    def slice(self, a: int, b: int) -> SdPolylines:
        """Polylines ``a`` .. ``b - 1`` (views of the arrays)."""
        v0, v1 = int(self.offsets[a]), int(self.offsets[b])
        return SdPolylines(
            self.xy_m[v0:v1],
            self.offsets[a : b + 1] - v0,
            self.road_class[a:b],
            self.osm_id[a:b],
            self.oneway[a:b],
            self.lanes[a:b],
        )

    def clipped(self, tile: TileSpec) -> SdPolylines:
        """The polylines clipped to ``tile``'s range (a piece that leaves and re-enters gives two).

        :meth:`SdBatch.clipped` of this one sample; the pieces are shapely's ``clip_by_rect``'s
        (tests/sdprior/test_corrupt.py).
        """
        return SdBatch.of([self]).clipped(tile).polys

    @classmethod
    def concat(cls, parts: Sequence[SdPolylines]) -> SdPolylines:
        """The polylines of ``parts`` one after the other."""
        offsets = [np.zeros(1, np.int64)]
        n = 0
        for p in parts:
            offsets.append(p.offsets[1:] + n)
            n += len(p.xy_m)
        return cls(
            np.concatenate([p.xy_m for p in parts]).reshape(-1, 2).astype(np.float64),
            np.concatenate(offsets).astype(np.int64),
            np.concatenate([p.road_class for p in parts]).astype(np.int8),
            np.concatenate([p.osm_id for p in parts]).astype(np.int64),
            np.concatenate([p.oneway for p in parts]).astype(np.int8),
            np.concatenate([p.lanes for p in parts]).astype(np.int16),
        )

    @classmethod
    def from_lines(
        cls,
        lines: Sequence[ArrayLike],
        road_class: ArrayLike,
        osm_id: ArrayLike,
        oneway: ArrayLike | None = None,
        lanes: ArrayLike | None = None,
    ) -> SdPolylines:
        """From a list of (n_l, 2) arrays and per-line attributes (``road_class``: codes or class names)."""
        arrays = [np.asarray(line, np.float64).reshape(-1, 2) for line in lines]
        n = len(arrays)
        codes = np.asarray(road_class)
        if codes.dtype.kind in "USO":
            index = {c: k for k, c in enumerate(VECTOR_CLASSES)}
            unknown = sorted({str(c) for c in codes.tolist()} - set(index))
            if unknown:
                raise ValueError(
                    f"SdPolylines.from_lines: unknown road classes {unknown}; use {VECTOR_CLASSES}"
                )
            codes = np.array([index[str(c)] for c in codes.tolist()], np.int8)
        return cls(
            np.concatenate(arrays) if arrays else np.zeros((0, 2)),
            np.concatenate([[0], np.cumsum([len(a) for a in arrays])]).astype(np.int64),
            np.asarray(codes, np.int8).reshape(n),
            np.asarray(osm_id, np.int64).reshape(n),
            np.zeros(n, np.int8) if oneway is None else np.asarray(oneway, np.int8).reshape(n),
            np.zeros(n, np.int16) if lanes is None else np.asarray(lanes, np.int16).reshape(n),
        )

    @classmethod
    def from_shard(cls, shard: PolylineShard, j: int) -> SdPolylines:
        """Row ``j`` of a store's polyline shard (as stored: clipped to the SD tile, margin included)."""
        return SdBatch.from_shard(shard, [j]).polys


@dataclass(frozen=True, eq=False)
class SdBatch:
    """Several samples' polylines packed in one :class:`SdPolylines`, sample after sample.

    Sample k owns polylines ``sample_offsets[k] .. sample_offsets[k + 1]`` of ``polys``. The
    corruption suite and the ``sd`` drawing run on a whole batch at once (one numpy pass per member
    instead of one per sample, :func:`sdprep.sdprior.corrupt.corrupt_batch`).
    """

    polys: SdPolylines
    sample_offsets: I64  # (B + 1,)

    def __post_init__(self) -> None:
        o = self.sample_offsets
        if len(o) < 1 or int(o[0]) != 0 or int(o[-1]) != self.polys.n_lines:
            raise ValueError(
                f"SdBatch: sample_offsets {o.tolist()[:8]} do not split {self.polys.n_lines} polylines"
            )

    @property
    def n_samples(self) -> int:
        """B: samples."""
        return len(self.sample_offsets) - 1

    @cached_property
    def line_sample(self) -> I64:
        """(L,) the sample each polyline belongs to."""
        o = self.sample_offsets
        out: I64 = np.repeat(np.arange(self.n_samples, dtype=np.int64), o[1:] - o[:-1])
        return out

    @property
    def vertex_sample(self) -> I64:
        """(V,) the sample each vertex belongs to."""
        vo = self.polys.offsets[self.sample_offsets]  # sample k's vertices: vo[k] .. vo[k + 1]
        out: I64 = np.repeat(np.arange(self.n_samples, dtype=np.int64), vo[1:] - vo[:-1])
        return out

    def sample(self, k: int) -> SdPolylines:
        """Sample ``k``'s polylines."""
        return self.polys.slice(int(self.sample_offsets[k]), int(self.sample_offsets[k + 1]))

    def with_polys(self, polys: SdPolylines, line_sample: I64) -> SdBatch:
        """A batch of the same samples: ``polys``, whose polyline l belongs to sample ``line_sample[l]``.

        ``line_sample`` must not decrease (the samples' polylines stay in their order).
        """
        counts = np.bincount(np.asarray(line_sample, np.int64), minlength=self.n_samples)
        return SdBatch(polys, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))

    def select(self, keep: NDArray[np.bool_]) -> SdBatch:
        """The polylines where ``keep`` (L,) is set, each in its sample."""
        return self.with_polys(self.polys.take(keep), self.line_sample[keep])

    def take_samples(self, which: ArrayLike) -> SdBatch:
        """Samples ``which`` (indices), in that order."""
        idx = np.asarray(which, np.int64)
        lines = ranges(self.sample_offsets[idx], self.sample_offsets[idx + 1])
        counts = self.sample_offsets[idx + 1] - self.sample_offsets[idx]
        return SdBatch(self.polys.take(lines), np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))

    def slice_samples(self, a: int, b: int) -> SdBatch:
        """Samples ``a`` .. ``b - 1`` (views of the arrays)."""
        o = self.sample_offsets
        return SdBatch(self.polys.slice(int(o[a]), int(o[b])), o[a : b + 1] - o[a])

    @classmethod
    def concat(cls, parts: Sequence[SdBatch]) -> SdBatch:
        """The samples of ``parts`` one after the other."""
        offsets, n = [np.zeros(1, np.int64)], 0
        for p in parts:
            offsets.append(p.sample_offsets[1:] + n)
            n += p.polys.n_lines
        return cls(SdPolylines.concat([p.polys for p in parts]), np.concatenate(offsets).astype(np.int64))

    def clipped(self, tile: TileSpec) -> SdBatch:
        """Each sample's polylines clipped to ``tile`` (:meth:`SdPolylines.clipped`), inner ones untouched."""
        xy = self.polys.xy_m
        out_v = ~(
            (xy[:, 0] >= tile.x_min_m)
            & (xy[:, 0] <= tile.x_max_m)
            & (xy[:, 1] >= tile.y_min_m)
            & (xy[:, 1] <= tile.y_max_m)
        )
        if not bool(out_v.any()):
            return self
        leaves = np.zeros(self.polys.n_lines, bool)
        leaves[self.polys.line_of_vertex[out_v]] = True
        xs, ys = np.array([tile.x_min_m, tile.x_max_m]), np.array([tile.y_min_m, tile.y_max_m])
        cut = self.polys.take(leaves)
        pieces, src = cut_on_grids(
            cut, xs, ys, np.zeros((1, 1, 1), bool), np.zeros(cut.n_lines, np.int64), outside_hidden=True
        )
        return self.merged(~leaves, pieces, np.flatnonzero(leaves)[src])

    def same_lines(self, other: SdBatch, which: NDArray[np.bool_] | None = None) -> NDArray[np.bool_]:
        """(B,) where sample k's polylines run exactly where ``other``'s sample k's do, vertex for vertex.

        Classes and the other attributes are not compared. ``which`` (B,): compare those samples only
        (the others are reported False).
        """
        if other.n_samples != self.n_samples:
            raise ValueError(f"same_lines: {self.n_samples} samples against {other.n_samples}")
        lo, lo2 = self.sample_offsets, other.sample_offsets
        if np.array_equal(lo, lo2) and np.array_equal(self.polys.offsets, other.polys.offsets):
            moved = (self.polys.xy_m != other.polys.xy_m).any(axis=1)  # one structure: compare in place
            hits = np.bincount(self.vertex_sample[moved], minlength=self.n_samples)
            untouched: NDArray[np.bool_] = hits == 0
            return untouched if which is None else untouched & which
        vo, vo2 = self.polys.offsets[lo], other.polys.offsets[lo2]
        same: NDArray[np.bool_] = (lo[1:] - lo[:-1] == lo2[1:] - lo2[:-1]) & (
            vo[1:] - vo[:-1] == vo2[1:] - vo2[:-1]
        )
        if which is not None:
            same &= which
        k = np.flatnonzero(same)
        if k.size == 0:
            return same
        bad = np.zeros(k.size, np.int64)
        for counts, eq in (
            (
                lo[k + 1] - lo[k],
                self.polys.lengths[ranges(lo[k], lo[k + 1])]
                == other.polys.lengths[ranges(lo2[k], lo2[k + 1])],
            ),
            (
                vo[k + 1] - vo[k],
                (
                    np.take(self.polys.xy_m, ranges(vo[k], vo[k + 1]), axis=0)
                    == np.take(other.polys.xy_m, ranges(vo2[k], vo2[k + 1]), axis=0)
                ).all(axis=1),
            ),
        ):
            owner = np.repeat(np.arange(k.size), counts)
            bad += np.bincount(owner[~eq], minlength=k.size)
        same[k] = bad == 0
        return same

    def merged(self, keep: NDArray[np.bool_], new: SdPolylines, new_source: I64) -> SdBatch:
        """The polylines where ``keep`` is set and ``new``, whose polyline l replaces ``new_source[l]``.

        Each keeps the place (and the sample) of the polyline it comes from.
        """
        kept = np.flatnonzero(keep)
        source = np.concatenate([kept, np.asarray(new_source, np.int64)])
        order = np.argsort(source, kind="stable")
        both = SdPolylines.concat([self.polys.take(kept), new]).take(order)
        return self.with_polys(both, self.line_sample[source[order]])

    @classmethod
    def empty(cls, n_samples: int) -> SdBatch:
        """``n_samples`` samples without polylines."""
        none = SdPolylines(
            np.zeros((0, 2)),
            np.zeros(1, np.int64),
            np.zeros(0, np.int8),
            np.zeros(0, np.int64),
            np.zeros(0, np.int8),
            np.zeros(0, np.int16),
        )
        return cls(none, np.zeros(n_samples + 1, np.int64))

    @classmethod
    def of(cls, samples: Sequence[SdPolylines]) -> SdBatch:
        """A batch of ``samples``, in that order."""
        counts = [p.n_lines for p in samples]
        return cls(SdPolylines.concat(samples), np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))

    @classmethod
    def from_shard(cls, shard: PolylineShard, rows: ArrayLike) -> SdBatch:
        """Rows ``rows`` of a store's polyline shard (as stored: clipped to the SD tile, margin included)."""
        r = np.asarray(rows, np.int64)
        a, b = shard.sample_offsets[r], shard.sample_offsets[r + 1]
        lines = ranges(a, b)
        v0, v1 = shard.vertex_offsets[lines], shard.vertex_offsets[lines + 1]
        polys = SdPolylines(
            np.take(shard.xy_m, ranges(v0, v1), axis=0).astype(np.float64).reshape(-1, 2),
            np.concatenate([[0], np.cumsum(v1 - v0)]).astype(np.int64),
            shard.road_class[lines].astype(np.int8),
            shard.osm_id[lines].astype(np.int64),
            shard.oneway[lines].astype(np.int8),
            shard.lanes[lines].astype(np.int16),
        )
        return cls(polys, np.concatenate([[0], np.cumsum(b - a)]).astype(np.int64))

    def to_shard(self) -> PolylineShard:
        """The batch as a :class:`PolylineShard` (float32 vertices, as a store holds), sample k its row k."""
        p = self.polys
        return PolylineShard(
            self.sample_offsets.astype(np.int64),
            p.offsets.astype(np.int64),
            p.xy_m.astype(np.float32),
            p.road_class.astype(np.int8),
            p.osm_id.astype(np.int64),
            p.oneway.astype(np.int8),
            p.lanes.astype(np.int16),
        )


def _crossings(a: F64, b: F64, edges: F64) -> tuple[I64, F64]:
    """(segment, t) of every crossing of the segments a -> b (S, one axis each) with ``edges``."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    i0 = np.searchsorted(edges, lo, side="right")
    n = np.maximum(np.searchsorted(edges, hi, side="left") - i0, 0)
    seg = np.repeat(np.arange(len(a), dtype=np.int64), n)
    first = np.repeat(i0 - (np.cumsum(n) - n), n)
    e = np.arange(int(n.sum()), dtype=np.int64) + first
    t: F64 = (edges[e] - a[seg]) / (b[seg] - a[seg])
    return seg, t


def cut_on_grid(
    polys: SdPolylines, xs_m: F64, ys_m: F64, hidden: NDArray[np.bool_], outside_hidden: bool
) -> SdPolylines:
    """The polylines less their parts in the ``hidden`` cells of a grid, cut exactly at its edges.

    The grid's column edges are ``xs_m`` and row edges ``ys_m`` (increasing, ego frame), ``hidden``
    (rows, columns) its cells to remove; ``outside_hidden``: remove what lies outside the grid too (a
    one-cell grid then clips to a rectangle). Every segment is split where it crosses an edge; each
    piece lies in one cell (the one of its midpoint: a piece along an edge belongs to the cell above
    or right of it) and is kept unless that cell is hidden; consecutive kept pieces of a polyline
    join into one output polyline. :func:`cut_on_grids` with one mask.
    """
    if polys.n_lines == 0:
        return polys
    group = np.zeros(polys.n_lines, np.int64)
    return cut_on_grids(polys, xs_m, ys_m, hidden[None], group, outside_hidden)[0]


def cut_on_grids(
    polys: SdPolylines,
    xs_m: F64,
    ys_m: F64,
    hidden: NDArray[np.bool_],
    line_mask: I64,
    outside_hidden: bool,
) -> tuple[SdPolylines, I64]:
    """:func:`cut_on_grid` on one grid with a mask per polyline, in one pass.

    ``hidden`` (G, rows, columns) holds the masks, ``line_mask`` (L,) which one each polyline is cut by.
    Returns the pieces and, per piece, the polyline it comes from (increasing). The arithmetic is
    that of one grid and one mask, whatever the batch (a batch's pieces are each sample's alone).
    """
    xy, line = polys.xy_m, polys.line_of_vertex
    if polys.n_lines == 0 or len(xy) == 0:
        return polys.take(np.zeros(0, np.int64)), np.zeros(0, np.int64)
    joined = line[1:] == line[:-1]
    a, b, seg_line = (
        np.compress(joined, xy[:-1], axis=0),
        np.compress(joined, xy[1:], axis=0),
        line[:-1][joined],
    )
    n_seg = len(a)
    segs = [np.arange(n_seg, dtype=np.int64)] * 2
    ts = [np.zeros(n_seg), np.ones(n_seg)]
    for axis, edges in ((0, xs_m), (1, ys_m)):
        seg, t = _crossings(a[:, axis], b[:, axis], edges)
        segs.append(seg)
        ts.append(t)
    seg, t = np.concatenate(segs), np.concatenate(ts)
    order = np.lexsort((t, seg))
    seg, t = seg[order], t[order]
    same = (seg[1:] == seg[:-1]) & (t[1:] > t[:-1])  # pieces of one segment, not of zero length
    s, t0, t1 = seg[:-1][same], t[:-1][same], t[1:][same]
    a_s = np.take(a, s, axis=0)
    d = np.take(b, s, axis=0) - a_s
    p0, p1 = a_s + t0[:, None] * d, a_s + t1[:, None] * d
    mid = 0.5 * (p0 + p1)
    col = np.searchsorted(xs_m, mid[:, 0], side="right") - 1
    row = np.searchsorted(ys_m, mid[:, 1], side="right") - 1
    _, rows, cols = hidden.shape
    inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    gone = np.full(len(mid), outside_hidden)
    gone[inside] = hidden[line_mask[seg_line[s[inside]]], row[inside], col[inside]]
    kept = np.flatnonzero(~gone)
    if kept.size == 0:
        return polys.take(np.zeros(0, np.int64)), np.zeros(0, np.int64)
    kl = seg_line[s[kept]]
    start = np.ones(len(kept), bool)
    start[1:] = (kept[1:] != kept[:-1] + 1) | (kl[1:] != kl[:-1])
    end = np.append(start[1:], True)
    # a run's vertices: the start of each of its pieces, then the end of its last
    pts = np.concatenate([np.take(p0, kept, axis=0), np.take(p1, kept[end], axis=0)])
    key = np.concatenate([2 * np.arange(len(kept)), 2 * np.flatnonzero(end) + 1])
    run_len = np.bincount(np.cumsum(start) - 1) + 1
    src = kl[start]
    out = SdPolylines(
        np.take(pts, np.argsort(key, kind="stable"), axis=0),
        np.concatenate([[0], np.cumsum(run_len)]).astype(np.int64),
        polys.road_class[src],
        polys.osm_id[src],
        polys.oneway[src],
        polys.lanes[src],
    )
    return out, src.astype(np.int64)


def douglas_peucker(polys: SdPolylines, tolerance_m: F64) -> NDArray[np.bool_]:
    """(V,) the vertices Douglas-Peucker keeps of each polyline at its ``tolerance_m`` (L,).

    GEOS's ``DouglasPeuckerLineSimplifier`` (shapely's ``simplify(..., preserve_topology=False)`` of a
    LineString), every polyline of the batch at once: a section's end points are kept; of its inner
    vertices, the first farthest from the segment joining its ends (GEOS's point-to-segment
    distance, in its order of operations) splits it in two when farther than the tolerance, else
    they all go. The sections of one round are independent, so all of a round's are measured in one
    pass; rounds run until no section is left. A polyline whose tolerance is <= 0 keeps every vertex
    (level 0 is the identity). tests/sdprior/test_corrupt.py compares it with shapely's vertex for
    vertex; it is the same algorithm without a GEOS geometry to build per polyline.
    """
    xy = polys.xy_m
    keep = np.ones(len(xy), bool)
    lines = np.flatnonzero((np.asarray(tolerance_m) > 0) & (polys.lengths > 2))
    s, e = polys.offsets[lines], polys.offsets[lines + 1] - 1  # sections [s, e] with inner vertices
    tol = np.asarray(tolerance_m, np.float64)[lines]
    x, y = xy[:, 0], xy[:, 1]
    while len(s):
        inner = e - s - 1
        first = np.cumsum(inner) - inner  # section k's inner vertices: this round's entries from first[k]
        sec = np.repeat(np.arange(len(s)), inner)
        p = ranges(s + 1, e)
        ax, ay, bx, by = x[s], y[s], x[e], y[e]
        dx, dy = bx - ax, by - ay
        len2 = dx * dx + dy * dy
        safe = np.where(len2 > 0, len2, 1.0)  # A == B: r is 0, the distance to A (GEOS's case)
        px, py = x[p], y[p]
        sdx, sdy, ssafe = dx[sec], dy[sec], safe[sec]
        qx, qy = px - ax[sec], py - ay[sec]
        r = (qx * sdx + qy * sdy) / ssafe
        near_a = r <= 0.0
        ex, ey = np.where(near_a, qx, px - bx[sec]), np.where(near_a, qy, py - by[sec])
        across = np.abs((qx * sdy - qy * sdx) / ssafe) * np.sqrt(len2)[sec]  # GEOS's s, |s| sqrt(len2)
        d = np.where(near_a | (r >= 1.0), np.sqrt(ex * ex + ey * ey), across)
        top = np.maximum.reduceat(d, first)
        at = np.minimum.reduceat(np.where(d == top[sec], np.arange(len(d)), len(d)), first)
        far = p[at]
        done = top <= tol
        keep[p[done[sec]]] = False
        split = ~done
        s, e, tol = (
            np.concatenate([s[split], far[split]]),
            np.concatenate([far[split], e[split]]),
            np.concatenate([tol[split], tol[split]]),
        )
        more = e - s > 1
        s, e, tol = s[more], e[more], tol[more]
    return keep


__all__ = ["SdBatch", "SdPolylines", "cut_on_grid", "cut_on_grids", "douglas_peucker"]
