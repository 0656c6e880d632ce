"""One sample's SD polylines as the corruption suite reads and writes them: packed, torch-free.

:class:`SdPolylines` holds a sample's ways in its ego frame (x forward, y left, metres): every
polyline's vertices one after the other (``xy_m`` (V, 2) float64) with ``offsets`` (L + 1,) (polyline
l is ``xy_m[offsets[l]:offsets[l + 1]]``) and per-polyline attributes: ``road_class`` (an index into
:data:`sdprep.raster.vectors.VECTOR_CLASSES`), ``osm_id`` (negative: a phantom way the suite added,
the negated id of the way it copies), ``oneway`` (+1 / -1 / 0) and ``lanes`` (0 unknown). It converts
from and to a row of the store's :class:`sdprep.raster.vectors.PolylineShard` and from lists of
arrays (what an exporter holds).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sdprep.frames.tile import TileSpec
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
        out: I64 = np.diff(self.offsets)
        return out

    @property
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
                self.xy_m[np.repeat(sel, self.lengths)],
                np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                self.road_class[sel],
                self.osm_id[sel],
                self.oneway[sel],
                self.lanes[sel],
            )
        idx = sel.astype(np.int64)
        lengths = self.lengths[idx]
        starts = self.offsets[:-1][idx]
        total = int(lengths.sum())
        ends = np.cumsum(lengths)
        verts = np.arange(total, dtype=np.int64) + np.repeat(starts - (ends - lengths), lengths)
        return SdPolylines(
            self.xy_m[verts].reshape(-1, 2),
            np.concatenate([[0], ends]).astype(np.int64),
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

    def from_geometries(self, geoms: NDArray[np.object_], source: I64) -> SdPolylines:
        """The line parts of ``geoms`` (any lines, collections, empties), attributes of polyline ``source``.

        Parts that are not lines of >= 2 vertices are dropped (a clip that leaves a point).
        """
        if len(geoms) == 0:
            return self.take(np.zeros(0, np.int64))
        parts, where = shapely.get_parts(geoms, return_index=True)
        keep = (shapely.get_type_id(parts) == shapely.GeometryType.LINESTRING) & (
            shapely.get_num_coordinates(parts) >= 2
        )
        parts, where = parts[keep], where[keep]
        src = np.asarray(source, np.int64)[where]
        xy, vidx = shapely.get_coordinates(parts, return_index=True)
        counts = np.bincount(vidx, minlength=len(parts)).astype(np.int64)
        return SdPolylines(
            np.asarray(xy, np.float64).reshape(-1, 2),
            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
            self.road_class[src],
            self.osm_id[src],
            self.oneway[src],
            self.lanes[src],
        )

    def clipped(self, tile: TileSpec) -> SdPolylines:
        """The polylines clipped to ``tile``'s range (a piece that leaves and re-enters gives two).

        :func:`cut_on_grid` with one cell (numpy only); the pieces are shapely's ``clip_by_rect``'s
        (tests/sdprior/test_corrupt.py).
        """
        if self.n_lines == 0:
            return self
        xy = self.xy_m
        inside = (
            (xy[:, 0] >= tile.x_min_m)
            & (xy[:, 0] <= tile.x_max_m)
            & (xy[:, 1] >= tile.y_min_m)
            & (xy[:, 1] <= tile.y_max_m)
        )
        if bool(inside.all()):
            return self
        xs, ys = np.array([tile.x_min_m, tile.x_max_m]), np.array([tile.y_min_m, tile.y_max_m])
        return cut_on_grid(self, xs, ys, np.zeros((1, 1), bool), outside_hidden=True)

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
        a, b = int(shard.sample_offsets[j]), int(shard.sample_offsets[j + 1])
        v0, v1 = int(shard.vertex_offsets[a]), int(shard.vertex_offsets[b])
        return cls(
            shard.xy_m[v0:v1].astype(np.float64),
            (shard.vertex_offsets[a : b + 1] - v0).astype(np.int64),
            shard.road_class[a:b].astype(np.int8),
            shard.osm_id[a:b].astype(np.int64),
            shard.oneway[a:b].astype(np.int8),
            shard.lanes[a:b].astype(np.int16),
        )

    def to_shard(self) -> PolylineShard:
        """A one-sample :class:`PolylineShard` of these polylines (float32 vertices, as a store holds)."""
        return PolylineShard(
            np.array([0, self.n_lines], np.int64),
            self.offsets.astype(np.int64),
            self.xy_m.astype(np.float32),
            self.road_class.astype(np.int8),
            self.osm_id.astype(np.int64),
            self.oneway.astype(np.int8),
            self.lanes.astype(np.int16),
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
    join into one output polyline.
    """
    if polys.n_lines == 0:
        return polys
    xy, line = polys.xy_m, polys.line_of_vertex
    joined = line[1:] == line[:-1]
    a, b, seg_line = xy[:-1][joined], xy[1:][joined], line[:-1][joined]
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
    d = b[s] - a[s]
    p0, p1 = a[s] + t0[:, None] * d, a[s] + t1[:, None] * d
    mid = 0.5 * (p0 + p1)
    col = np.searchsorted(xs_m, mid[:, 0], side="right") - 1
    row = np.searchsorted(ys_m, mid[:, 1], side="right") - 1
    inside = (col >= 0) & (col < hidden.shape[1]) & (row >= 0) & (row < hidden.shape[0])
    gone = np.full(len(mid), outside_hidden)
    gone[inside] = hidden[row[inside], col[inside]]
    kept = np.flatnonzero(~gone)
    if kept.size == 0:
        return polys.take(np.zeros(0, np.int64))
    kl = seg_line[s[kept]]
    start = np.ones(len(kept), bool)
    start[1:] = (kept[1:] != kept[:-1] + 1) | (kl[1:] != kl[:-1])
    end = np.append(start[1:], True)
    # a run's vertices: the start of each of its pieces, then the end of its last
    pts = np.concatenate([p0[kept], p1[kept][end]])
    key = np.concatenate([2 * np.arange(len(kept)), 2 * np.flatnonzero(end) + 1])
    run_len = np.bincount(np.cumsum(start) - 1) + 1
    src = kl[start]
    return SdPolylines(
        pts[np.argsort(key, kind="stable")],
        np.concatenate([[0], np.cumsum(run_len)]).astype(np.int64),
        polys.road_class[src],
        polys.osm_id[src],
        polys.oneway[src],
        polys.lanes[src],
    )


__all__ = ["SdPolylines", "cut_on_grid"]
