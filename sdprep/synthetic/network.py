"""A small, realistic road network in a map frame: arterials, curves, a one-way street, intersections.

Each road is a smooth centreline (the centre of its carriageway) with lanes per direction. The
network is the single truth that the HD map, the OSM extract and the ego trajectories are all
derived from. Coordinates: (N, 2) float64, metres, map frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon

F64 = NDArray[np.float64]

LANE_WIDTH_M = 3.5  # a common urban lane width (US MUTCD 11-12 ft; Singapore LTA 3.4-3.7 m)


@dataclass(frozen=True)
class Road:
    """One road: centreline (N, 2) metres in the map frame, lanes forward / backward along it."""

    name: str
    highway: str
    centreline: F64
    lanes_forward: int
    lanes_backward: int
    in_hd_map: bool = True
    in_osm: bool = True

    @property
    def oneway(self) -> bool:
        """True when all lanes run along the centreline's direction."""
        return self.lanes_backward == 0

    @property
    def lanes(self) -> int:
        """Total number of lanes."""
        return self.lanes_forward + self.lanes_backward

    @property
    def width_m(self) -> float:
        """Carriageway width."""
        return self.lanes * LANE_WIDTH_M

    @property
    def line(self) -> LineString:
        """The centreline as a shapely LineString."""
        return LineString(self.centreline)

    def lane_offsets_m(self) -> F64:
        """Offsets (left positive) of the lane boundaries, right to left: lanes + 1 values.

        Two-way roads keep the forward lanes on the right of the centreline (right-hand traffic)
        and the road divider at offset 0; one-way roads are centred on the centreline.
        """
        if self.oneway:
            steps = np.arange(self.lanes + 1, dtype=np.float64) - self.lanes / 2.0
        else:
            steps = np.arange(self.lanes + 1, dtype=np.float64) - self.lanes_forward
        return steps * LANE_WIDTH_M

    def carriageway(self) -> Polygon:
        """The road surface: the strip between the outermost lane boundaries."""
        offs = self.lane_offsets_m()
        return strip_polygon(self.centreline, float(offs[0]), float(offs[-1]))


def normals(points: F64) -> F64:
    """Unit left normals (N, 2) at the vertices of a polyline (averaged tangents)."""
    d = np.diff(points, axis=0)
    seg = d / np.linalg.norm(d, axis=1, keepdims=True)
    tan = np.vstack([seg[:1], seg[:-1] + seg[1:], seg[-1:]])
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    return np.column_stack([-tan[:, 1], tan[:, 0]])


def headings_rad(points: F64) -> F64:
    """Heading (N,) of the polyline at each vertex, radians from +x."""
    n = normals(points)
    return np.arctan2(-n[:, 0], n[:, 1])


def offset_polyline(points: F64, offset_m: float) -> F64:
    """The polyline moved ``offset_m`` to its left (negative: right); exact on densely sampled curves."""
    return points + offset_m * normals(points)


def strip_polygon(points: F64, right_m: float, left_m: float) -> Polygon:
    """The polygon between two offsets of a polyline (right_m < left_m)."""
    right = offset_polyline(points, right_m)
    left = offset_polyline(points, left_m)
    return Polygon(np.vstack([right, left[::-1]]))


def _sample(fn_x: F64, fn_y: F64) -> F64:
    return np.column_stack([fn_x, fn_y]).astype(np.float64)


def _line(x0: float, y0: float, x1: float, y1: float, step_m: float = 5.0) -> F64:
    n = max(2, int(np.hypot(x1 - x0, y1 - y0) / step_m) + 1)
    t = np.linspace(0.0, 1.0, n)
    return _sample(x0 + t * (x1 - x0), y0 + t * (y1 - y0))


@dataclass(frozen=True)
class RoadNetwork:
    """The roads of a world and the extent (x_min, y_min, x_max, y_max) the HD map covers."""

    roads: tuple[Road, ...]
    hd_extent: tuple[float, float, float, float]

    def hd_roads(self) -> tuple[Road, ...]:
        """Roads the HD map has."""
        return tuple(r for r in self.roads if r.in_hd_map)

    def osm_roads(self) -> tuple[Road, ...]:
        """Roads OSM has."""
        return tuple(r for r in self.roads if r.in_osm)

    def crossings(self, roads: tuple[Road, ...]) -> list[tuple[int, int, F64]]:
        """Pairs (i, j, point) where centrelines of ``roads`` cross or touch."""
        out: list[tuple[int, int, F64]] = []
        lines = [r.line for r in roads]
        for i in range(len(lines)):
            for j in range(i + 1, len(lines)):
                inter = lines[i].intersection(lines[j])
                for g in getattr(inter, "geoms", [inter]):
                    if not g.is_empty and g.geom_type == "Point":
                        out.append((i, j, np.array([g.x, g.y])))
        return out


def make_network(
    origin_xy: tuple[float, float], rng: np.random.Generator, size_m: float = 900.0
) -> RoadNetwork:
    """A city block network of about ``size_m`` x 0.8 ``size_m`` with its south-west corner at ``origin_xy``.

    Two 4-lane arterials (one gently curving), two 2-lane streets (one with an S-curve), a one-way
    2-lane street, a curved connector, a road OSM maps but the HD map lacks (outside the HD extent)
    and a short link the HD map has but OSM lacks. ``rng`` jitters positions so worlds differ.
    """
    x0, y0 = origin_xy
    w, h = size_m, 0.8 * size_m
    j = rng.uniform(-15.0, 15.0, size=8)
    ext = 100.0  # OSM roads run on beyond the HD map's extent, as real roads do
    xs = np.linspace(x0 - ext, x0 + w + ext, int((w + 2 * ext) / 4.0) + 1)

    def arterial_1_y(x: F64) -> F64:
        y: F64 = y0 + 0.25 * h + j[0] + 18.0 * np.sin((x - x0) / w * 2.0 * np.pi)
        return y

    roads: list[Road] = []
    # Arterial 1 (east-west), gently curving: amplitude 18 m over the width.
    roads.append(Road("Harbor Boulevard", "primary", _sample(xs, arterial_1_y(xs)), 2, 2))
    # Arterial 2 (east-west), straight.
    yb = y0 + 0.75 * h + j[1]
    roads.append(Road("Summit Avenue", "secondary", _line(x0 - ext, yb, x0 + w + ext, yb), 2, 2))
    # Street (north-south), straight.
    xc = x0 + 0.15 * w + j[2]
    roads.append(Road("Dock Street", "tertiary", _line(xc, y0 - ext, xc, y0 + h + ext), 1, 1))
    # Street (north-south) with an S-curve: 30 m of lateral shift over the middle third.
    xd = x0 + 0.7 * w + j[3]
    ys = np.linspace(y0 - ext, y0 + h + ext, int((h + 2 * ext) / 4.0) + 1)
    s = np.clip((ys - (y0 + h / 3.0)) / (h / 3.0), 0.0, 1.0)
    roads.append(Road("Pier Road", "tertiary", _sample(xd + 30.0 * (3 * s**2 - 2 * s**3), ys), 1, 1))
    # One-way street northbound, two lanes.
    xe = x0 + 0.42 * w + j[4]
    roads.append(Road("Market Street", "secondary", _line(xe, y0 - ext, xe, y0 + h + ext), 2, 0))
    # Curved connector from arterial 2 to arterial 1, bulging east (radius ~130 m at its apex);
    # it starts and ends 5 m past the arterials' centrelines, inside their carriageways.
    xf = xe + 60.0 + j[5]
    y_start, y_end = yb + 5.0, float(arterial_1_y(np.array([xf]))[0]) - 5.0
    t = np.linspace(0.0, 1.0, 120)
    roads.append(
        Road(
            "Crescent Way",
            "residential",
            _sample(xf + 110.0 * np.sin(np.pi * t), y_start + (y_end - y_start) * t),
            1,
            1,
        )
    )
    # OSM-only: a service road the HD map lacks, from beyond the west edge to Dock Street.
    yd = y0 + 0.62 * h + j[6]
    roads.append(Road("Depot Lane", "service", _line(x0 - 2 * ext, yd, xc, yd), 1, 1, in_hd_map=False))
    # HD-only: a short link between Dock Street and Market Street that OSM contributors never mapped.
    yl = y0 + 0.45 * h + j[7]
    roads.append(Road("Unmapped Link", "unclassified", _line(xc, yl, xe, yl), 1, 1, in_osm=False))

    hd_extent = (x0 - 5.0, y0 - 5.0, x0 + w + 5.0, y0 + h + 5.0)
    return RoadNetwork(tuple(roads), hd_extent)


def intersection_regions(roads: tuple[Road, ...], network: RoadNetwork) -> list[Polygon]:
    """The junction polygons where roads' carriageways meet (one per crossing)."""
    carriageways = [r.carriageway() for r in roads]
    regions: list[Polygon] = []
    for i, k, point in network.crossings(roads):
        radius = 0.5 * max(roads[i].width_m, roads[k].width_m) + 4.0
        disc = shapely.Point(point).buffer(radius, quad_segs=16)
        region = shapely.union(carriageways[i], carriageways[k]).intersection(disc)
        for g in getattr(region, "geoms", [region]):
            if g.geom_type == "Polygon" and g.area > 1.0:
                regions.append(g)
    return regions


def make_city_network(
    origin_xy: tuple[float, float],
    rng: np.random.Generator,
    blocks: tuple[int, int] = (1, 1),
    size_m: float = 900.0,
) -> RoadNetwork:
    """``blocks`` = (columns, rows) of :func:`make_network` districts side by side: a city-sized map.

    Each district's roads run on 100 m into its neighbours, as streets do; the HD extent is the union.
    """
    roads: list[Road] = []
    x0, y0 = origin_xy
    for bx in range(blocks[0]):
        for by in range(blocks[1]):
            net = make_network((x0 + bx * size_m, y0 + by * 0.8 * size_m), rng, size_m)
            suffix = "" if blocks == (1, 1) else f" {bx + 1}-{by + 1}"
            roads.extend(
                Road(
                    r.name + suffix,
                    r.highway,
                    r.centreline,
                    r.lanes_forward,
                    r.lanes_backward,
                    r.in_hd_map,
                    r.in_osm,
                )
                for r in net.roads
            )
    extent = (x0 - 5.0, y0 - 5.0, x0 + blocks[0] * size_m + 5.0, y0 + blocks[1] * 0.8 * size_m + 5.0)
    return RoadNetwork(tuple(roads), extent)
