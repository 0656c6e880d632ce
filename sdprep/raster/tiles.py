"""Pure rasterizing: map-frame layers -> ego-centred uint8 tiles (C, H, W) of 0/1. No files here.

Two renderers, one interface (``render(pose) -> (C, H, W)``, ``render_many(poses) -> (n, C, H, W)``);
:class:`TileRasterizer` picks one.

- :class:`VectorRasterizer` (the default): for a shard of poses at a time
  (:meth:`VectorRasterizer.render_many`), the tiles' footprints query each layer's STRtree in one
  vectorised call, the candidates' vertices go through their tile's affine in one elementwise pass
  per layer (:func:`to_pixels`) to OpenCV pixel coordinates (centres on integers, so the
  u - 0.5, v - 0.5 of docs/contract.md section 3; 4 fractional bits), vertex runs far outside
  their tile are left out where that changes no pixel (:func:`cull_outside`: OpenCV's own cost
  is per vertex, and about half of a candidate's vertices lie beyond the tile), and OpenCV burns
  them per tile: polygons by ``fillPoly`` (exterior and holes even-odd within a polygon, union across
  polygons: one call per group of polygons whose interiors are disjoint, :func:`overlap_groups`,
  instead of one per polygon), lines by one ``polylines`` per layer at the layer's width. Its
  pixels are those of one ``fillPoly`` per polygon, pose by pose (tests/raster/test_renderers.py),
  IoU ~0.997 against the devkit's ``get_map_mask``; batching a shard made it ~2x faster.
- :class:`CityRasterizer` (``method="city"`` / ``"auto"``): every layer is drawn once into a
  bit-packed raster of the whole city at :data:`CITY_OVERSAMPLE` pixels per tile pixel along each
  axis (bit c = channel c); a tile is one ``cv2.warpAffine`` (nearest) of it plus a bit unpacking,
  so its cost does not depend on how many polygons the tile holds (~3.5x faster per tile than the
  batched vector renderer on a generated Boston map; bench/bench_rasterize.py measures both). The
  oversampling is odd so that every tile pixel centre falls on a city-raster pixel centre (an even
  factor samples on pixel edges: a half-pixel shift). Polygons get an outline of
  :data:`POLYGON_OUTLINE_PX` and lines :data:`LINE_EXTRA_PX` city pixels more width, which
  approximates the outward bias of ``fillPoly`` at tile resolution; but that bias depends on each
  edge's angle to the *tile* grid, which a city raster cannot know: IoU ~0.985 against the devkit
  over a split, down to ~0.93 on single tiles whose roads run along the tile axes (the reference
  test asks 0.95 per tile). It costs (extent / res * oversample)^2 bytes per rasterizer (~110 MB
  for singapore-queenstown at 1 m/px) and is not used beyond :data:`MAX_CITY_RASTER_PX` or
  OpenCV's 32767-pixel remap limit.
"""

from __future__ import annotations

import functools
import math
from typing import Final, Literal

import cv2
import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from sdprep.core.layers import Layer
from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec

SHIFT = 4
_ONE = 1 << SHIFT
I64 = NDArray[np.int64]
F64 = NDArray[np.float64]
Method = Literal["auto", "city", "vector"]

#: City-raster pixels per tile pixel along each axis; odd (see the module docstring).
CITY_OVERSAMPLE: Final[int] = 3
#: Outline (city pixels) drawn around every polygon of the city raster; measured against the
#: devkit on generated maps (1: IoU 0.94, 2: 0.986, 3: 0.95).
POLYGON_OUTLINE_PX: Final[int] = 2
#: City pixels added to a line's width (its width_m at the city resolution), measured the same way.
LINE_EXTRA_PX: Final[int] = 1
#: Largest city raster (pixels = bytes) a CityRasterizer allocates; beyond it the vector renderer.
MAX_CITY_RASTER_PX: Final[int] = 200_000_000
#: Pixels beyond the tile (plus half a line's width) past which vertex runs are culled: OpenCV
#: rounds coordinates to whole pixels, so 2 would do; 4 leaves room.
CULL_MARGIN_PX: Final[int] = 4
_NEAREST_INVERSE: Final[int] = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
#: cv2.warpAffine computes source coordinates as 16-bit integers.
_MAX_SIDE_PX: Final[int] = 32_000
#: Names the renderer and its constants, so that a store can record what drew it.
RENDERER_ID: Final[str] = (
    f"city-raster x{CITY_OVERSAMPLE} outline {POLYGON_OUTLINE_PX} line+{LINE_EXTRA_PX} / vector"
)


def ranges(starts: I64, stops: I64) -> I64:
    """The concatenation of ``arange(a, b)`` for each (a, b) of ``starts``, ``stops``, vectorised."""
    lengths = stops - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    ends = np.cumsum(lengths)
    out: I64 = np.arange(total, dtype=np.int64) + np.repeat(starts - (ends - lengths), lengths)
    return out


class VectorRasterizer:
    """Renders a fixed list of layers on a fixed tile grid for any ego pose, geometry per tile.

    A layer's vertices are one flat (M, 2) array with ring and part offsets, so that a shard of
    tiles transforms all its candidates' vertices in one pass instead of one per ring.
    """

    def __init__(self, tile: TileSpec, layers: list[Layer]) -> None:
        self.tile = tile
        self.layers = layers
        self._thickness = [
            line_thickness_px(layer.width_m, tile.res_m_per_px) if layer.kind == "line" else 0
            for layer in layers
        ]
        pad = max((layer.width_m for layer in layers), default=0.0) + tile.res_m_per_px
        self._corners_ego = np.array(
            [
                [tile.x_min_m - pad, tile.y_min_m - pad],
                [tile.x_max_m + pad, tile.y_min_m - pad],
                [tile.x_max_m + pad, tile.y_max_m + pad],
                [tile.x_min_m - pad, tile.y_max_m + pad],
            ]
        )
        # ring r of a layer is xy[ring[r]:ring[r + 1]]; part p owns rings part[p] .. part[p + 1]
        self._xy, self._ring, self._part = [], [], []
        for layer in layers:
            rings = [r for part in layer.parts for r in part]
            self._xy.append(np.ascontiguousarray(np.concatenate(rings)) if rings else np.zeros((0, 2)))
            self._ring.append(np.concatenate([[0], np.cumsum([len(r) for r in rings])]).astype(np.int64))
            parts = np.cumsum([len(p) for p in layer.parts])
            self._part.append(np.concatenate([[0], parts]).astype(np.int64))
        self._simple = [bool(np.all(np.diff(p) == 1)) for p in self._part]
        # beyond this many pixels outside the tile a vertex run changes nothing (cull_outside)
        self._margin_px = [CULL_MARGIN_PX + (t + 1) // 2 for t in self._thickness]
        self._group = [overlap_groups(layer) if layer.kind == "polygon" else None for layer in layers]

    def footprint(self, pose: tuple[float, float, float]) -> shapely.Polygon:
        """The tile (grown by the widest line) as a polygon in the map frame."""
        return self.footprints(np.asarray([pose], dtype=np.float64))[0]

    def footprints(self, poses: F64) -> NDArray[np.object_]:
        """(n,) the tiles of the ego poses (n, 3) (grown by the widest line) as map-frame polygons."""
        rot = rotation_2d(poses[:, 2])  # (n, 2, 2)
        corners = self._corners_ego @ rot.transpose(0, 2, 1) + poses[:, None, :2]
        out: NDArray[np.object_] = shapely.polygons(corners)
        return out

    def render(self, pose: tuple[float, float, float]) -> NDArray[np.uint8]:
        """(C, H, W) uint8 0/1 for the ego pose (x_m, y_m, yaw_rad) in the map frame."""
        out: NDArray[np.uint8] = self.render_many(np.asarray([pose], dtype=np.float64))[0]
        return out

    def render_many(self, poses: ArrayLike, out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """(n, C, H, W) uint8 0/1 for the ego poses (n, 3) (x_m, y_m, yaw_rad) in the map frame.

        Per layer, for all the poses at once: one STRtree query of the footprints' bounding boxes
        (shapely's vectorised query), one gather of the candidates' vertices and one affine per
        vertex (its tile's, :func:`to_pixels`); then per tile one OpenCV call (per group of
        polygons). ``out``: an all-zero array of that shape to draw into (rows of a larger one),
        returned; else a new one.
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        out = _canvas(out, (n, len(self.layers), *self.tile.shape))
        if n == 0:
            return out
        boxes = self.footprints(p)
        affines = self.tile.map_to_pixel_affines(p)
        for c, layer in enumerate(self.layers):
            # bounding boxes only: GEOS's exact test of each candidate against the footprint cost
            # more than drawing the few extra candidates, which light no pixel (the footprint is
            # grown by the widest line and a pixel) and lose their far vertices to the culling
            which, hits = layer.tree.query(boxes)
            if hits.size:
                self._burn_layer(c, out[:, c], which, hits, affines)
        return out

    def _burn_layer(self, c: int, canvas: NDArray[np.uint8], which: I64, hits: I64, affines: F64) -> None:
        """Draw layer ``c``'s parts ``hits`` into the tiles ``which`` of ``canvas`` (n, H, W)."""
        layer = self.layers[c]
        group = self._group[c]
        if group is not None:  # per tile, polygons in group order: one fillPoly per group (overlap_groups)
            order = np.lexsort((group[hits], which))
            which, hits = which[order], hits[order]
        elif which.size > 1 and bool(np.any(which[1:] < which[:-1])):  # tiles in order (as shapely gives)
            order = np.argsort(which, kind="stable")
            which, hits = which[order], hits[order]
        ring = self._ring[c]
        if self._simple[c]:  # every part one ring: ring p is part p
            rings, ring_tile = hits, which
        else:
            r0, r1 = self._part[c][hits], self._part[c][hits + 1]
            rings = ranges(r0, r1)  # the candidates' rings, part by part
            ring_tile = np.repeat(which, r1 - r0)
        v0, v1 = ring[rings], ring[rings + 1]
        n = canvas.shape[0]
        counts = np.bincount(ring_tile, weights=v1 - v0, minlength=n).astype(np.int64)  # vertices per tile
        q = to_pixels(np.take(self._xy[c], ranges(v0, v1), axis=0), affines, counts)
        q, lengths = cull_outside(q, v1 - v0, canvas.shape[1:], self._margin_px[c])
        cuts = np.cumsum(lengths).tolist()
        pieces = [q[a:b] for a, b in zip([0, *cuts[:-1]], cuts, strict=True)]
        # tile t's rings are pieces[first[t]:first[t + 1]]
        first = np.searchsorted(ring_tile, np.arange(n + 1)).tolist()
        if layer.kind == "line":
            for t in range(n):
                if first[t] < first[t + 1]:
                    lines = pieces[first[t] : first[t + 1]]
                    cv2.polylines(canvas[t], lines, False, 1, self._thickness[c], cv2.LINE_8, SHIFT)
            return
        # rings of one tile and one group are burnt by one fillPoly call
        key = which if group is None else which * (int(group.max()) + 1) + group[hits]
        part_key = key if self._simple[c] else np.repeat(key, r1 - r0)
        runs = np.flatnonzero(np.concatenate([[True], part_key[1:] != part_key[:-1], [True]])).tolist()
        for a, b in zip(runs[:-1], runs[1:], strict=True):
            cv2.fillPoly(canvas[int(ring_tile[a])], pieces[a:b], 1, lineType=cv2.LINE_8, shift=SHIFT)


def line_thickness_px(width_m: float, res_m_per_px: float) -> int:
    """The OpenCV thickness (pixels) of a line layer ``width_m`` wide on a grid of ``res_m_per_px``."""
    return max(1, round(width_m / res_m_per_px))


@functools.lru_cache(maxsize=16)
def _identity_affine(tile: TileSpec) -> tuple[F64, F64]:
    """(scale (2,), shift (2,)) of ``tile``'s affine at the identity pose, ``- 0.5`` in the shift."""
    a = tile.map_to_pixel_affine((0.0, 0.0, 0.0))
    return np.array([a[0, 0], a[1, 1]]), np.array([a[0, 2] - 0.5, a[1, 2] - 0.5])


def draw_ego_lines(
    canvas: NDArray[np.uint8], tile: TileSpec, xy_m: F64, lengths: I64, width_m: float
) -> NDArray[np.uint8]:
    """Burn polylines given in the tile's ego frame into ``canvas`` (H, W), as a line layer is burnt.

    ``xy_m`` (V, 2) holds the polylines' vertices one after the other, ``lengths`` (L,) how many each
    has. The steps of :class:`VectorRasterizer` for a tile at the identity pose: the tile's affine in
    the arithmetic of :func:`to_pixels` (at yaw 0 its cross terms are zeros, so ``x * a0 + a2 - 0.5``
    is the same number), one ``cv2.polylines`` at the width's thickness. Vertices far outside the
    tile are not culled (:func:`cull_outside` changes no pixel; polylines clipped to the tile have
    none). Returns ``canvas``. :func:`draw_ego_lines_many` with one canvas.
    """
    draw_ego_lines_many(canvas[None], tile, xy_m, lengths, np.array([0, len(lengths)]), width_m)
    return canvas


def draw_ego_lines_many(
    canvases: NDArray[np.uint8],
    tile: TileSpec,
    xy_m: F64,
    lengths: I64,
    line_offsets: I64,
    width_m: float,
    inner_px: NDArray[np.int64] | None = None,
    samples: I64 | None = None,
) -> NDArray[np.uint8]:
    """:func:`draw_ego_lines` for several tiles at once.

    Polylines ``line_offsets[k] .. [k + 1]`` go into ``canvases[k]`` (``canvases`` (B, H, W), each
    ``canvases[k]`` C-contiguous); with ``samples`` (K,), ``canvases`` (K, H, W) and canvas k gets
    the polylines of ``samples[k]`` (the others are not drawn, and their vertices not gathered out).
    The pixel coordinates of every vertex are computed in one pass; OpenCV then burns each tile's
    polylines with one ``cv2.polylines`` call. ``inner_px`` (one per canvas): only canvas k less
    ``inner_px[k]`` pixels on each side is wanted (0: all of it), and the segments that cannot light
    it are not drawn (:func:`_seen_runs`): the window's pixels are those of the whole drawing, the
    rest is not. Returns ``canvases``.
    """
    if len(lengths) == 0:
        return canvases
    thickness = line_thickness_px(width_m, tile.res_m_per_px)
    scale, shift = _identity_affine(tile)
    q = np.round((np.asarray(xy_m, np.float64) * scale + shift) * _ONE).astype(np.int32)
    ends = np.cumsum(lengths)
    starts = ends - lengths
    o = np.asarray(line_offsets, np.int64)
    picked = np.arange(len(o) - 1) if samples is None else np.asarray(samples, np.int64)
    inner = np.zeros(len(picked), np.int64) if inner_px is None else np.asarray(inner_px, np.int64)
    if (samples is not None or bool((inner > 0).any())) and bool((lengths > 0).all()):
        per_sample = np.full(len(o) - 1, _NOT_DRAWN, np.int64)  # a sample no canvas shows: no run
        per_sample[picked] = inner
        starts, ends, o = _seen_runs(q, starts, ends, o, per_sample, canvases.shape[1:], thickness)
    a_list, b_list = starts.tolist(), ends.tolist()
    lines = [q[a:b] for a, b in zip(a_list, b_list, strict=True)]  # np.split costs 5x more
    first, last = o[picked].tolist(), o[picked + 1].tolist()
    for k, (a, b) in enumerate(zip(first, last, strict=True)):
        if b > a:
            cv2.polylines(canvases[k], lines[a:b], False, 1, thickness, cv2.LINE_8, SHIFT)
    return canvases


#: ``inner_px`` of a sample no canvas shows: a window grown past any canvas, so that no run is kept.
_NOT_DRAWN: Final[int] = 1 << 24


def _seen_runs(
    q: NDArray[np.int32],
    starts: I64,
    ends: I64,
    line_offsets: I64,
    inner_px: I64,
    shape: tuple[int, int],
    thickness: int,
) -> tuple[I64, I64, I64]:
    """(starts, ends, line offsets) of the polylines' runs that can light canvas k less ``inner_px[k]``.

    A segment both of whose ends lie on one side of that window, farther out than the line's
    thickness and a pixel, lights none of it; each polyline is cut down to its first to last segment
    that may (none: it goes). The dropped segments' pixels and their joints' round caps lie outside
    the window, and a kept run's end caps are the joints the whole line had there, so the window's
    pixels are the whole drawing's (``draw_ego_lines_many``).
    """
    h, w = shape
    o = line_offsets
    line_tile = np.repeat(np.arange(len(o) - 1), o[1:] - o[:-1])
    vertex_tile = np.repeat(line_tile, ends - starts)
    lo = (inner_px[vertex_tile] - thickness - 1) * _ONE  # the window, grown, per vertex
    x, y = q[:, 0], q[:, 1]
    side = np.zeros(len(q), np.int8)  # 1 left, 2 right, 4 below, 8 above the grown window, else 0
    side |= (x < lo).view(np.int8)
    side |= (x > (w - 1) * _ONE - lo).view(np.int8) << 1
    side |= (y < lo).view(np.int8) << 2
    side |= (y > (h - 1) * _ONE - lo).view(np.int8) << 3
    # segment k joins vertices k and k + 1; it may be seen unless both ends share a side
    seen = np.zeros(len(q), bool)
    seen[:-1] = (side[:-1] & side[1:]) == 0
    seen[ends - 1] = False  # a line's last vertex starts no segment of it
    idx = np.arange(len(q))
    first = np.minimum.reduceat(np.where(seen, idx, len(q)), starts)
    last = np.maximum.reduceat(np.where(seen, idx, -1), starts)
    keep = last >= 0
    line_keep = np.flatnonzero(keep)
    out_o = np.concatenate([[0], np.cumsum(np.bincount(line_tile[line_keep], minlength=len(o) - 1))])
    return first[line_keep], last[line_keep] + 2, out_o


def _canvas(out: NDArray[np.uint8] | None, shape: tuple[int, ...]) -> NDArray[np.uint8]:
    """``out`` when it is a uint8 array of ``shape`` whose rows OpenCV can draw into, else a new zero one."""
    if out is None:
        return np.zeros(shape, np.uint8)
    if out.shape != shape or out.dtype != np.uint8 or not out[0:1].flags.c_contiguous:
        raise ValueError(f"out must be C-contiguous uint8 of shape {shape}, got {out.dtype} {out.shape}")
    return out


def cull_outside(
    q: NDArray[np.int32], lengths: I64, shape: tuple[int, int], margin_px: int
) -> tuple[NDArray[np.int32], I64]:
    """Drop ring vertices that cannot change a pixel of the tile; returns the vertices and ring lengths.

    ``q`` holds consecutive rings (or polylines) of ``lengths`` vertices in OpenCV fixed-point pixel
    coordinates (:func:`to_pixels`) of a tile of ``shape`` (H, W). Each vertex gets one code: left
    of the tile by more than ``margin_px``, else right of it, else above, else below, else inside.
    An interior vertex whose two neighbours share its (outside) code is dropped. Every maximal run
    of dropped vertices then lies, with the two kept vertices around it, in one half-plane beyond
    the margin, and the single edge that replaces the run lies there too: an edge wholly above or
    below the tile crosses no pixel row, one wholly left or right of it crosses each row where the
    chain it replaces did, an odd or even number of times alike (so ``fillPoly``'s even-odd fill of
    every pixel is unchanged), and a line segment beyond the margin (half the line's width and
    more) draws nothing, as the segments it replaces did not. The first and last vertex of every
    ring stay. The pixels are those of the full rings (tests/raster/test_renderers.py).
    """
    if len(q) == 0:
        return q, lengths
    h, w = shape
    m = margin_px * _ONE
    x, y = q[:, 0], q[:, 1]
    cx = (x < -m).view(np.int8) | ((x > (w - 1) * _ONE + m).view(np.int8) << 1)  # 0, 1 or 2
    cy = (y < -m).view(np.int8) | ((y > (h - 1) * _ONE + m).view(np.int8) << 1)
    code = np.where(cx != 0, cx, cy << 2)  # left 1, right 2, else above 4, below 8, else 0
    same = code[1:] == code[:-1]  # same[i]: vertices i and i + 1 share a code
    drop = np.zeros(len(q), bool)
    drop[1:-1] = (code[1:-1] != 0) & same[:-1] & same[1:]
    ends = np.cumsum(lengths)
    drop[ends - 1] = False  # the last vertex of each ring
    drop[ends - lengths] = False  # and the first
    if not drop.any():
        return q, lengths
    kept = np.add.reduceat(~drop, ends - lengths).astype(np.int64)
    return np.compress(~drop, q, axis=0), kept


def to_pixels(xy: F64, affines: F64, counts: I64 | None = None) -> NDArray[np.int32]:
    """(M, 2) OpenCV fixed-point pixel coordinates of the map-frame points ``xy`` (M, 2).

    The first ``counts[0]`` points go through ``affines[0]`` (n, 2, 3), the next ``counts[1]``
    through ``affines[1]``, and so on (all through ``affines[0]`` when ``counts`` is None), to pixel
    coordinates with centres on integers and :data:`SHIFT` fractional bits. Elementwise products
    and sums, not a matrix product, whose fused multiply-adds would round differently from one call
    to another.
    """
    x, y = xy[:, 0], xy[:, 1]
    a = np.ascontiguousarray(affines.reshape(-1, 6).T)  # (6, n): a coefficient's values per tile
    col = [a[k, 0] if counts is None else np.repeat(a[k], counts) for k in range(6)]
    u = x * col[0] + y * col[1] + (col[2] - 0.5)
    v = x * col[3] + y * col[4] + (col[5] - 0.5)
    out: NDArray[np.int32] = np.round(np.stack([u, v], axis=1) * _ONE).astype(np.int32)
    return out


def overlap_groups(layer: Layer) -> NDArray[np.int64]:
    """(P,) a group number per polygon part such that no two parts of a group share interior points.

    ``cv2.fillPoly`` fills even-odd across the rings of one call, so overlapping polygons must be
    burnt by separate calls (union), while polygons with disjoint interiors (touching or not) can
    share one: one call per group instead of one per polygon. Greedy colouring in part order.
    """
    n = len(layer.parts)
    group = np.zeros(n, np.int64)
    if n < 2:
        return group
    geoms = layer.tree.geometries
    a, b = layer.tree.query(geoms, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    inner = shapely.relate_pattern(geoms[a], geoms[b], "T********")
    a, b = a[inner], b[inner]
    order = np.argsort(b, kind="stable")
    a, b = a[order], b[order]
    starts = np.searchsorted(b, np.arange(n + 1))
    for p in range(n):
        s0, s1 = starts[p], starts[p + 1]
        if s0 == s1:
            continue
        used = set(group[a[s0:s1]].tolist())
        g = 0
        while g in used:
            g += 1
        group[p] = g
    return group


def city_bounds(tile: TileSpec, layers: list[Layer]) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) map-frame metres of every layer's geometry, grown by the widest line + a pixel."""
    geoms = [layer.tree.geometries for layer in layers if len(layer.tree.geometries)]
    if not geoms:
        return 0.0, 0.0, tile.res_m_per_px, tile.res_m_per_px
    x0, y0, x1, y1 = (float(v) for v in shapely.total_bounds(np.concatenate(geoms)))
    pad = max((layer.width_m for layer in layers), default=0.0) + tile.res_m_per_px
    return x0 - pad, y0 - pad, x1 + pad, y1 + pad


def city_raster_shape(
    tile: TileSpec, layers: list[Layer], oversample: int = CITY_OVERSAMPLE
) -> tuple[int, int]:
    """(rows, cols) of the city raster of ``layers`` for ``tile``'s resolution."""
    x0, y0, x1, y1 = city_bounds(tile, layers)
    res = tile.res_m_per_px / oversample
    return max(1, math.ceil((y1 - y0) / res)), max(1, math.ceil((x1 - x0) / res))


class CityRasterizer:
    """Renders the layers once into a bit-packed city raster, then cuts each tile from it.

    ``raster`` (rows, cols) uint8: bit c is channel c; row r / column q cover map y / x in
    ``origin_m + [r, r + 1) * res_m_per_px`` (north up the rows: no flip, only a frame).
    """

    def __init__(
        self,
        tile: TileSpec,
        layers: list[Layer],
        oversample: int = CITY_OVERSAMPLE,
        outline_px: int = POLYGON_OUTLINE_PX,
        line_extra_px: int = LINE_EXTRA_PX,
    ) -> None:
        if len(layers) > 8:
            raise ValueError(f"CityRasterizer packs at most 8 channels in a byte, got {len(layers)}")
        self.tile = tile
        self.layers = layers
        self.oversample = oversample
        self.res_m_per_px = res = tile.res_m_per_px / oversample
        x0, y0, _, _ = city_bounds(tile, layers)
        self.origin_m = (x0, y0)
        shape = city_raster_shape(tile, layers, oversample)
        self.raster = np.zeros(shape, np.uint8)
        scratch = np.zeros(shape, np.uint8)
        lin = np.eye(2) / res * _ONE
        off = (-np.array([x0, y0]) / res - 0.5) * _ONE
        for c, layer in enumerate(layers):
            scratch[:] = 0
            parts = [[np.round(r @ lin + off).astype(np.int32) for r in part] for part in layer.parts]
            if layer.kind == "line":
                thickness = max(1, round(layer.width_m / res)) + line_extra_px
                cv2.polylines(scratch, [p[0] for p in parts], False, 1, thickness, cv2.LINE_8, SHIFT)
            else:
                for part in parts:
                    cv2.fillPoly(scratch, part, 1, lineType=cv2.LINE_8, shift=SHIFT)
                if outline_px:
                    rings = [r for part in parts for r in part]
                    cv2.polylines(scratch, rings, True, 1, outline_px, cv2.LINE_8, SHIFT)
            self.raster |= scratch << np.uint8(c)
        del scratch
        self._shifts = np.arange(len(layers), dtype=np.uint8)[:, None, None]

    def render(self, pose: tuple[float, float, float]) -> NDArray[np.uint8]:
        """(C, H, W) uint8 0/1 for the ego pose (x_m, y_m, yaw_rad) in the map frame."""
        t = self.tile
        x, y, yaw = (float(v) for v in pose)
        (c, ms), (s, _) = rotation_2d(yaw).tolist()  # map_R_ego = [[c, -s], [s, c]]
        k = float(self.oversample)
        # tile pixel (j, i), centre (x_min + (j + 0.5) res, y_min + (i + 0.5) res) in the ego frame,
        # -> map frame -> city-raster pixel coordinates (OpenCV: centres on integers)
        ex, ey = t.x_min_m + 0.5 * t.res_m_per_px, t.y_min_m + 0.5 * t.res_m_per_px
        mx, my = x + c * ex + ms * ey, y + s * ex + c * ey
        m = np.array(
            [
                [c * k, ms * k, (mx - self.origin_m[0]) / self.res_m_per_px - 0.5],
                [s * k, c * k, (my - self.origin_m[1]) / self.res_m_per_px - 0.5],
            ]
        )
        h, w = t.shape
        cut: NDArray[np.uint8] = np.asarray(
            cv2.warpAffine(self.raster, m, (w, h), flags=_NEAREST_INVERSE, borderValue=0),
            np.uint8,
        )
        out: NDArray[np.uint8] = (cut[None] >> self._shifts) & np.uint8(1)
        return out

    def render_many(self, poses: ArrayLike, out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """(n, C, H, W) uint8 0/1 for the ego poses (n, 3) (x_m, y_m, yaw_rad) in the map frame.

        ``out``: an array of that shape to write into, returned; else a new one.
        """
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        out = _canvas(out, (len(p), len(self.layers), *self.tile.shape))
        for i, pose in enumerate(p):
            out[i] = self.render((pose[0], pose[1], pose[2]))
        return out


class TileRasterizer:
    """The tile renderer of a city: :class:`VectorRasterizer` (default) or :class:`CityRasterizer`.

    ``method``: ``vector`` (the default: the store's bytes as before, IoU ~0.997 against the
    devkit), ``city`` or ``auto`` (city raster unless it would exceed :data:`MAX_CITY_RASTER_PX`,
    OpenCV's side limit or 8 channels). ``self.method`` says which one renders.
    """

    def __init__(self, tile: TileSpec, layers: list[Layer], method: Method = "vector") -> None:
        self.tile = tile
        self.layers = layers
        if method == "auto":
            rows, cols = city_raster_shape(tile, layers)
            fits = rows * cols <= MAX_CITY_RASTER_PX and max(rows, cols) <= _MAX_SIDE_PX
            method = "city" if fits and len(layers) <= 8 else "vector"
        self.method: Method = method
        self._impl = CityRasterizer(tile, layers) if method == "city" else VectorRasterizer(tile, layers)

    def render(self, pose: tuple[float, float, float]) -> NDArray[np.uint8]:
        """(C, H, W) uint8 0/1 for the ego pose (x_m, y_m, yaw_rad) in the map frame."""
        return self._impl.render(pose)

    def render_many(self, poses: ArrayLike, out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
        """(n, C, H, W) uint8 0/1 for the ego poses (n, 3) (x_m, y_m, yaw_rad) in the map frame.

        ``out``: an all-zero uint8 array of that shape (for instance rows of a shard's array) to draw
        into and return; without it a new one.
        """
        return self._impl.render_many(poses, out)
