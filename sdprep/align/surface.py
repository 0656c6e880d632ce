"""The centre field of the HD road surface (:class:`sdprep.core.surface.RoadSurface`, from the adapters).

``CentreField`` answers the one question alignment asks of the HD map: where is the centre of the
road surface across a given point? It rasterizes the surface once (anti-aliased, 0.25 m/px) and,
for each query point and direction, walks the cross-section along the normal and returns its
midpoint, with sub-pixel edges. A perfectly aligned OSM centreline of a multi-lane road therefore
scores about 0, unlike the distance to the nearest *lane* centreline (half a lane at best).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.core.surface import RoadSurface, polygon_parts

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class CrossSections:
    """Per query point: signed offset (m) of the surface centre along the normal, and validity.

    ``reached``: some HD surface lies along the normal within the search reach; a point without is
    outside the HD map (an OSM road the HD map does not cover), never measured.
    """

    offset_m: F64
    width_m: F64
    valid: NDArray[np.bool_]
    reached: NDArray[np.bool_]


class _Walk(NamedTuple):
    """One walk of :meth:`CentreField._walk` (per point)."""

    found: NDArray[np.bool_]  # some surface along the walk
    t_start: F64  # the raster's guess of the nearest section's edges (m along the normal)
    t_end: F64
    edges: NDArray[np.bool_]  # both edges inside the walk
    settled: NDArray[np.bool_]  # the walk's answer is the whole walk's


class CentreField:
    """The road surface rasterized over ``bounds`` for cross-section and depth queries."""

    def __init__(
        self,
        surface: RoadSurface,
        bounds: tuple[float, float, float, float],
        res_m: float = 0.25,
        junction_margin_m: float = 4.0,
    ) -> None:
        x0, y0, x1, y1 = bounds
        self.res_m = res_m
        self.origin = np.array([x0, y0], dtype=np.float64)
        self.shape = (int(np.ceil((y1 - y0) / res_m)) + 1, int(np.ceil((x1 - x0) / res_m)) + 1)
        window = shapely.box(x0, y0, x1, y1)
        surface_union = shapely.union_all(np.array(surface.polygons, dtype=object)).intersection(window)
        self.coverage = self._fill(surface_union)
        # The raster finds each section to a pixel; edges are then bisected on the exact geometry
        # (cv2's fill rule takes boundary pixels in, which would bias the midpoints by half a pixel).
        self.surface = surface_union
        shapely.prepare(self.surface)
        self.junction = np.zeros(self.shape, np.uint8)
        if surface.junctions:
            jun = shapely.union_all(np.array(surface.junctions, dtype=object)).buffer(junction_margin_m)
            self.junction = self._fill(jun.intersection(window))
        # Depth inside the surface at 1 m/px (metres to the nearest edge), for the coarse search.
        step = max(1, round(1.0 / res_m))
        coarse = cv2.resize(
            self.coverage, (self.shape[1] // step, self.shape[0] // step), interpolation=cv2.INTER_AREA
        )
        self.depth_res_m = res_m * step
        self.depth = (
            cv2.distanceTransform((coarse >= 128).astype(np.uint8), cv2.DIST_L2, 5) * self.depth_res_m
        )
        # Metres to the nearest surface pixel (exact distance transform of step x step blocks holding any
        # surface), so that cross-sections skip points with no surface within reach: a real OSM extract
        # is mostly outside the HD map. Beyond the blocks it samples 0 ("near"): those points are
        # walked as before.
        hb, wb = self.shape[0] // step, self.shape[1] // step
        blocks = self.coverage[: hb * step, : wb * step].reshape(hb, step, wb, step).max(axis=(1, 3))
        # Any surface pixel in or next to each block (the blocks padded to cover every pixel, grown by
        # 2 blocks): a line whose samples at half a block never meet one has no coverage along it.
        hp, wp = -(-self.shape[0] // step), -(-self.shape[1] // step)
        padded = np.zeros((hp * step, wp * step), np.uint8)
        padded[: self.shape[0], : self.shape[1]] = self.coverage
        any_surface = (padded.reshape(hp, step, wp, step).max(axis=(1, 3)) > 0).astype(np.uint8)
        self.surface_blocks = cv2.dilate(any_surface, np.ones((5, 5), np.uint8))
        self.outside_m = (
            cv2.distanceTransform((blocks == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            * self.depth_res_m
        )

    def _fill(self, geom: shapely.Geometry) -> NDArray[np.uint8]:
        mask = np.zeros(self.shape, np.uint8)
        shift = 4

        def px(ring: shapely.LinearRing) -> NDArray[np.int32]:
            xy = (np.asarray(ring.coords)[:, :2] - self.origin) / self.res_m - 0.5
            return np.round(xy * (1 << shift)).astype(np.int32)

        for poly in polygon_parts(geom):
            cv2.fillPoly(mask, [px(poly.exterior)], 255, lineType=cv2.LINE_8, shift=shift)
            for ring in poly.interiors:
                cv2.fillPoly(mask, [px(ring)], 0, lineType=cv2.LINE_8, shift=shift)
        return mask

    def _sample(self, image: NDArray[Any], points: F64, res_m: float) -> NDArray[np.float32]:
        return self._sample_raw(image, points, res_m).astype(np.float32)

    def _sample_raw(
        self, image: NDArray[Any], points: F64, res_m: float, interpolation: int = cv2.INTER_LINEAR
    ) -> NDArray[Any]:
        """Bilinear (or ``interpolation``) samples of ``image`` at ``points`` (..., 2), in its dtype."""
        uv = ((points - self.origin) / res_m - 0.5).astype(np.float32).reshape(-1, 2)
        n = uv.shape[0]
        width = 4096  # cv2.remap wants maps under 32767 rows and columns
        rows_per_call = 16384
        padded = np.zeros((-(-n // width) * width, 2), np.float32)
        padded[:n] = uv
        maps = padded.reshape(-1, width, 2)
        out = np.concatenate(
            [
                cv2.remap(
                    image,
                    maps[i : i + rows_per_call, :, 0],
                    maps[i : i + rows_per_call, :, 1],
                    interpolation,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=0,
                ).reshape(-1)
                for i in range(0, maps.shape[0], rows_per_call)
            ]
        )
        return out[:n].reshape(points.shape[:-1])

    def depth_at(self, points: F64) -> NDArray[np.float32]:
        """Metres from ``points`` (N, 2) to the surface edge (0 outside), 1 m/px."""
        return self._sample(self.depth.astype(np.float32), points, self.depth_res_m)

    def in_junction(self, points: F64) -> NDArray[np.bool_]:
        """Whether ``points`` (N, 2) lie in a junction (grown by the junction margin)."""
        return self._sample(self.junction, points, self.res_m) >= 128

    def cross_sections(
        self, points: F64, normals: F64, search_m: float = 30.0, max_width_m: float = 40.0
    ) -> CrossSections:
        """Centre of the surface cross-section through each point along its unit normal.

        The section containing the point is used, else the nearest within ``search_m``. Invalid:
        no surface within reach, a section that runs off the search window or is wider than
        ``max_width_m`` (along a crossing road), or a point in a junction. Points farther than the
        reach from any surface are answered without walking (offset 0, not reached).
        """
        # conservative: the blocks' 1 m pixels and the bilinear sampling move a distance by < 2 m
        near = self._sample(self.outside_m, points, self.depth_res_m) <= search_m + 3.0
        if near.all():
            return self._sections(points, normals, search_m, max_width_m)
        n = len(points)
        offset, width = np.zeros(n), np.zeros(n)
        valid, reached = np.zeros(n, bool), np.zeros(n, bool)
        if near.any():
            sub = self._sections(points[near], normals[near], search_m, max_width_m)
            offset[near], width[near], valid[near], reached[near] = (
                sub.offset_m,
                sub.width_m,
                sub.valid,
                sub.reached,
            )
        return CrossSections(offset, width, valid, reached)

    def _sections(self, points: F64, normals: F64, search_m: float, max_width_m: float) -> CrossSections:
        """The sections of :meth:`cross_sections`, walked first over the window near each point.

        The walk samples the coverage every half pixel from -search_m to +search_m. Most sections lie
        within a few metres of their point, so each point is first walked over the middle
        ``WINDOW_M`` of that grid (the same sample positions); a point whose section is found there
        with an outside sample on both sides has exactly the answer of the whole walk (the nearest
        surface in a symmetric window is the nearest of all), and only the others are walked in full.
        """
        dt = 0.5 * self.res_m
        t = np.arange(-search_m, search_m + dt / 2, dt)
        k0 = t.shape[0] // 2
        half = min(k0, int(round(self.WINDOW_M / dt)))
        walk = self._walk_chunked(points, normals, t[k0 - half : k0 + half + 1], k0 - half, t)
        rest = np.flatnonzero(~walk.settled)
        if rest.size:
            # a line that meets no surface block samples coverage 0 all along: the whole walk's
            # answer for it is that of an all-zero row, computed once
            meets = self._line_meets_surface(points[rest], normals[rest], search_m)
            empty = self._walk_coverage(np.zeros((1, t.shape[0]), np.uint8), t, 0, t)
            for mine, nothing in zip(walk, empty, strict=True):
                mine[rest[~meets]] = nothing[0]
            rest = rest[meets]
        if rest.size:
            full = self._walk_chunked(points[rest], normals[rest], t, 0, t)
            for mine, whole in zip(walk, full, strict=True):
                mine[rest] = whole
        return self._finish(points, normals, walk, max_width_m)

    def _line_meets_surface(self, points: F64, normals: F64, search_m: float) -> NDArray[np.bool_]:
        """Whether the normal of each point, -search_m .. +search_m, passes a (grown) surface block.

        Sampled every half block (nearest block): a walk sample with any coverage has a surface
        pixel among its bilinear neighbours, within half a pixel plus a quarter block of the nearest
        of these samples, so inside the 2 blocks the map is grown by. False: no coverage anywhere on
        the line.
        """
        half_block = 0.5 * self.depth_res_m
        ts = np.arange(-search_m - half_block, search_m + 1.5 * half_block, half_block)
        hit = np.zeros(len(points), bool)
        step = max(1, self.WALK_SAMPLES // ts.shape[0])
        for i in range(0, len(points), step):
            q = points[i : i + step, None, :] + ts[None, :, None] * normals[i : i + step, None, :]
            blocks = self._sample_raw(self.surface_blocks, q, self.depth_res_m, cv2.INTER_NEAREST)
            hit[i : i + step] = blocks.any(axis=1)
        return hit

    #: Half the length (m) of the first walk of :meth:`_sections` around each point.
    WINDOW_M = 10.0

    def _walk_chunked(self, points: F64, normals: F64, tw: F64, offset: int, t: F64) -> _Walk:
        """:meth:`_walk` over blocks of points whose samples stay in the CPU's cache."""
        step = max(1, self.WALK_SAMPLES // max(1, tw.shape[0]))
        parts = [
            self._walk(points[i : i + step], normals[i : i + step], tw, offset, t)
            for i in range(0, len(points), step)
        ]
        if not parts:
            return self._walk(points, normals, tw, offset, t)
        return _Walk(*(np.concatenate(column) for column in zip(*parts, strict=True)))

    #: Samples per block of :meth:`_walk_chunked`.
    WALK_SAMPLES = 1 << 19

    def _walk(self, points: F64, normals: F64, tw: F64, offset: int, t: F64) -> _Walk:
        """One walk over the sample positions ``tw`` = ``t[offset : offset + len(tw)]``.

        Returns (found, t_start, t_end, edges inside the walk, settled): the raster's edge guesses
        of the section nearest each point, and whether the walk settles the point (found, with an
        outside sample before its start and after its end; a walk over all of ``t`` settles every
        point, found or not).
        """
        samples = points[:, None, :] + tw[None, :, None] * normals[:, None, :]
        return self._walk_coverage(self._sample_raw(self.coverage, samples, self.res_m), tw, offset, t)

    def _walk_coverage(self, raw: NDArray[np.uint8], tw: F64, offset: int, t: F64) -> _Walk:
        """:meth:`_walk` from the coverage ``raw`` (n, len(tw)) sampled at its positions."""
        n, k = raw.shape
        kc = t.shape[0] // 2 - offset  # the point's own index in this walk
        dt = 0.5 * self.res_m  # the step of t, as t was made
        # coverage 0..255; as a fraction c / 255 (float32) it is >= 0.5 exactly where c >= 128
        inside = raw >= 128
        idx = np.arange(k, dtype=np.int16)[None, :]  # k < 2**15: int16 rows move a quarter of int64's bytes
        none, past = np.int16(-1), np.int16(k)
        left = np.where(inside & (idx < kc), idx, none).max(axis=1).astype(np.int64)
        right = np.where(inside & (idx > kc), idx, past).min(axis=1).astype(np.int64)
        anchor = np.where(inside[:, kc], kc, np.where((kc - left) <= (right - kc), left, right))
        found = inside[:, kc] | (left >= 0) | (right < k)
        anchor = np.clip(anchor, 0, k - 1).astype(np.int16)
        starts = inside.copy()
        starts[:, 1:] &= ~inside[:, :-1]
        ends = inside.copy()
        ends[:, :-1] &= ~inside[:, 1:]
        start = np.where(starts & (idx <= anchor[:, None]), idx, none).max(axis=1).astype(np.int64)
        end = np.where(ends & (idx >= anchor[:, None]), idx, past).min(axis=1).astype(np.int64)
        edges = found & (start > 0) & (end < k - 1)
        rows = np.arange(n)
        s0, e0 = np.clip(start, 1, k - 1), np.clip(end, 0, k - 2)

        def cov(col: NDArray[np.int64]) -> NDArray[np.float32]:
            return raw[rows, col].astype(np.float32) / 255.0

        c_out, c_in = cov(s0 - 1), cov(s0)
        t_start = tw[s0 - 1] + (0.5 - c_out) / np.maximum(c_in - c_out, 1e-6) * dt
        c_in2, c_out2 = cov(e0), cov(e0 + 1)
        t_end = tw[e0] + (c_in2 - 0.5) / np.maximum(c_in2 - c_out2, 1e-6) * dt
        settled = np.ones(n, bool) if k == t.shape[0] else edges
        return _Walk(found, t_start, t_end, edges, settled)

    def _finish(
        self,
        points: F64,
        normals: F64,
        walk: _Walk,
        max_width_m: float,
    ) -> CrossSections:
        """Edges bisected on the exact surface, then width, midpoint and validity."""
        found, t_start, t_end, ok = walk.found, walk.t_start, walk.t_end, walk.edges.copy()
        t_start = self._bisect(points, normals, t_start, entering=True)
        t_end = self._bisect(points, normals, t_end, entering=False)
        width = t_end - t_start
        offset = 0.5 * (t_start + t_end)
        ok &= width <= max_width_m
        ok &= ~self.in_junction(points)
        return CrossSections(offset.astype(np.float64), width.astype(np.float64), ok, found)

    def _bisect(self, points: F64, normals: F64, t_guess: F64, entering: bool, steps: int = 10) -> F64:
        """Edge positions along the normals refined on the exact surface (to res / 300).

        ``entering``: the surface lies at larger t than the edge. Where the bracket of 1.5 px
        around the raster's guess does not straddle the edge, the guess is kept.
        """
        half = 1.5 * self.res_m
        lo, hi = t_guess - half, t_guess + half

        def inside(t: F64) -> NDArray[np.bool_]:
            q = points + t[:, None] * normals
            return np.asarray(shapely.contains_xy(self.surface, q[:, 0], q[:, 1]), dtype=bool)

        in_lo, in_hi = inside(lo), inside(hi)
        good = (in_hi & ~in_lo) if entering else (in_lo & ~in_hi)
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            in_mid = inside(mid)
            go_hi = in_mid != entering  # entering: outside at mid -> edge above mid
            lo = np.where(go_hi, mid, lo)
            hi = np.where(go_hi, hi, mid)
        out: F64 = np.where(good, 0.5 * (lo + hi), t_guess)
        return out
