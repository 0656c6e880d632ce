"""HD-map layers of a synthetic network, and their nuScenes map-expansion v1.3 / av2 archive encodings.

Geometry first (shapely, map frame metres), encodings second: the same geometry feeds the
nuScenes JSON, the av2 log map archive and the camera renderer.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
import shapely.ops
from numpy.typing import NDArray
from shapely.geometry import LineString, Polygon, box

from sdprep.synthetic.network import (
    LANE_WIDTH_M,
    Road,
    RoadNetwork,
    intersection_regions,
    offset_polyline,
    strip_polygon,
)

F64 = NDArray[np.float64]
MIN_AREA_M2 = 2.0
MIN_LENGTH_M = 1.0
NODE_GRID_M = 1e-4  # map-expansion node coordinates are written to 0.1 mm


@dataclass(frozen=True)
class LanePath:
    """A lane's centreline in its direction of travel (uncut by junctions), for ego trajectories."""

    road: str
    points: F64


@dataclass
class HdGeometry:
    """The HD map of a world: every layer as shapely geometry in the map frame."""

    lanes: list[Polygon] = field(default_factory=list)
    lane_boundaries: list[tuple[LineString, LineString, str, str]] = field(default_factory=list)
    road_segments: list[tuple[Polygon, bool]] = field(default_factory=list)
    lane_dividers: list[LineString] = field(default_factory=list)
    road_dividers: list[LineString] = field(default_factory=list)
    drivable: list[Polygon] = field(default_factory=list)
    lane_paths: list[LanePath] = field(default_factory=list)
    #: each lane's centreline in its direction of travel (parallel to ``lanes``; None: too short)
    lane_centres: list[LineString | None] = field(default_factory=list)
    #: the road each lane belongs to (parallel to ``lanes``)
    lane_roads: list[str] = field(default_factory=list)
    #: lane connectors across the junctions: (centreline, polygon, incoming lane, outgoing lane)
    connectors: list[tuple[LineString, Polygon, int, int]] = field(default_factory=list)
    ped_crossings: list[Polygon] = field(default_factory=list)


def _polygons(geom: Any) -> list[Polygon]:
    return [g for g in getattr(geom, "geoms", [geom]) if g.geom_type == "Polygon" and g.area >= MIN_AREA_M2]


def _lines(geom: Any) -> list[LineString]:
    return [
        g for g in getattr(geom, "geoms", [geom]) if g.geom_type == "LineString" and g.length >= MIN_LENGTH_M
    ]


def build_hd_geometry(network: RoadNetwork) -> HdGeometry:
    """Lanes, road segments (junctions marked), dividers and drivable area, clipped to the HD extent."""
    roads = network.hd_roads()
    extent = box(*network.hd_extent)
    junctions = intersection_regions(roads, network)
    junction_union = shapely.union_all(junctions) if junctions else Polygon()
    geom = HdGeometry()
    for road in roads:
        _add_road(geom, road, extent, junction_union)
    for region in junctions:
        for poly in _polygons(region.intersection(extent)):
            geom.road_segments.append((poly, True))
    surface = shapely.union_all([p for p, _ in geom.road_segments])
    geom.drivable = _polygons(surface)
    _add_junction_layers(geom, roads, junctions, extent)
    return geom


#: Lane ends within this of a junction region join it (the lanes stop at its edge).
JUNCTION_SNAP_M = 1.0
#: Pedestrian crossings: bands this far (inner, outer) from each junction's edge, across the roads.
CROSSING_BAND_M = (1.0, 4.0)
CONNECTOR_POINTS = 16


def _add_junction_layers(
    geom: HdGeometry, roads: tuple[Road, ...], junctions: list[Polygon], extent: Polygon
) -> None:
    """Lane connectors and pedestrian crossings of each junction.

    A connector joins every lane that ends at the junction to every lane that starts there (but no
    U-turn back onto the same road); crossings are the bands around the junction across the roads.
    Both stay inside the HD extent, as the other layers do.
    """
    carriageways = np.array([r.carriageway() for r in roads], dtype=object)
    road_tree = shapely.STRtree(carriageways)
    centres = {i: c for i, c in enumerate(geom.lane_centres) if c is not None}
    ids = list(centres)
    end_tree = shapely.STRtree([shapely.Point(centres[i].coords[-1]) for i in ids])
    start_tree = shapely.STRtree([shapely.Point(centres[i].coords[0]) for i in ids])
    for region in junctions:
        near_end = end_tree.query(region, predicate="dwithin", distance=JUNCTION_SNAP_M)
        near_start = start_tree.query(region, predicate="dwithin", distance=JUNCTION_SNAP_M)
        ends = sorted(ids[k] for k in near_end.tolist())
        starts = sorted(ids[k] for k in near_start.tolist())
        for i in ends:
            for o in starts:
                a, b = centres[i], centres[o]
                ta, tb = _tangent(np.asarray(a.coords), -1), _tangent(np.asarray(b.coords), 0)
                if geom.lane_roads[i] == geom.lane_roads[o] and float(ta @ tb) < 0.0:  # a U-turn
                    continue
                line = _bezier(np.asarray(a.coords[-1]), ta, np.asarray(b.coords[0]), tb)
                poly = line.buffer(0.5 * LANE_WIDTH_M, cap_style="flat")
                if poly.geom_type == "Polygon" and poly.is_valid and line.is_simple and extent.contains(poly):
                    geom.connectors.append((line, poly, i, o))
        inner, outer = CROSSING_BAND_M
        band = region.buffer(outer).difference(region.buffer(inner))
        near = carriageways[np.sort(road_tree.query(band, predicate="intersects"))]
        geom.ped_crossings.extend(_polygons(band.intersection(shapely.union_all(near)).intersection(extent)))


def _tangent(pts: F64, at: int) -> F64:
    d = pts[-1] - pts[-2] if at == -1 else pts[1] - pts[0]
    out: F64 = d / max(float(np.hypot(*d)), 1e-9)
    return out


def _bezier(p0: F64, t0: F64, p3: F64, t3: F64) -> LineString:
    """The cubic Bezier from ``p0`` leaving along ``t0`` to ``p3`` arriving along ``t3``."""
    d = float(np.hypot(*(p3 - p0)))
    p1, p2 = p0 + t0 * d / 3.0, p3 - t3 * d / 3.0
    u = np.linspace(0.0, 1.0, CONNECTOR_POINTS)[:, None]
    pts = (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u**2 * p2 + u**3 * p3
    return LineString(pts)


def _add_road(geom: HdGeometry, road: Road, extent: Polygon, junctions: Any) -> None:
    offs = road.lane_offsets_m()
    cl = road.centreline
    pieces = _lines(LineString(cl).intersection(extent))
    if not pieces:
        return
    cl_hd = np.asarray(max(pieces, key=lambda g: g.length).coords, dtype=np.float64)
    for poly in _polygons(road.carriageway().intersection(extent).difference(junctions)):
        geom.road_segments.append((poly, False))
    for k in range(road.lanes):
        forward = road.oneway or k < road.lanes_forward
        right_m, left_m = float(offs[k]), float(offs[k + 1])
        lane = strip_polygon(cl, right_m, left_m).intersection(extent).difference(junctions)
        mid = offset_polyline(cl, 0.5 * (right_m + left_m))
        path = mid if forward else mid[::-1]
        for piece in _polygons(lane):
            geom.lanes.append(piece)
            geom.lane_centres.append(_centre_in(LineString(path), piece))
            geom.lane_roads.append(road.name)
        inside = LineString(path).intersection(extent.buffer(-2.0))
        for piece in _lines(inside):
            geom.lane_paths.append(LanePath(road.name, np.asarray(piece.coords, dtype=np.float64)))
        # Boundaries in the direction of travel (av2 lane segments): left/right seen by the driver,
        # offset from the part of the centreline inside the HD extent.
        right_b = offset_polyline(cl_hd, right_m if forward else left_m)
        left_b = offset_polyline(cl_hd, left_m if forward else right_m)
        if not forward:
            right_b, left_b = right_b[::-1], left_b[::-1]
        left_mark = _mark_type(road, left_m if forward else right_m, offs)
        right_mark = _mark_type(road, right_m if forward else left_m, offs)
        geom.lane_boundaries.append((LineString(left_b), LineString(right_b), left_mark, right_mark))
    for off in offs[1:-1]:
        line = LineString(offset_polyline(cl, float(off))).intersection(extent).difference(junctions)
        is_road_divider = not road.oneway and abs(off) < 1e-9
        (geom.road_dividers if is_road_divider else geom.lane_dividers).extend(_lines(line))


def _centre_in(path: LineString, piece: Polygon) -> LineString | None:
    """The longest part of the directed ``path`` inside ``piece``, in the path's direction."""
    parts = _lines(path.intersection(piece))
    if not parts:
        return None
    best = max(parts, key=lambda g: g.length)
    if path.project(shapely.Point(best.coords[0])) > path.project(shapely.Point(best.coords[-1])):
        best = best.reverse()
    return best


def _mark_type(road: Road, offset_m: float, offs: F64) -> str:
    """av2 lane-mark type of the boundary at ``offset_m`` (centre of a two-way road: double yellow)."""
    if abs(offset_m - offs[0]) < 1e-9 or abs(offset_m - offs[-1]) < 1e-9:
        return "SOLID_WHITE"
    if not road.oneway and abs(offset_m) < 1e-9:
        return "DOUBLE_SOLID_YELLOW"
    return "DASHED_WHITE"


class _Tokens:
    """Deterministic UUID tokens from a seeded generator (nuScenes map tokens are UUID strings)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def __call__(self) -> str:
        return str(uuid.UUID(bytes=self._rng.bytes(16), version=4))


class _NamedTokens:
    """UUID tokens named by a map's own token and a counter (uuid5): deterministic, no generator."""

    def __init__(self, seed: str) -> None:
        self._seed, self._n = seed, 0

    def __call__(self) -> str:
        self._n += 1
        return str(uuid.uuid5(uuid.NAMESPACE_OID, f"{self._seed}/{self._n}"))


def _straight_arclines(pts: F64) -> list[dict[str, Any]]:
    """A polyline as map-expansion arcline paths: one straight piece (shape LSR, L = R = 0) per segment."""
    out = []
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        length = float(np.hypot(*(b - a)))
        if length <= 0.0:
            continue
        yaw = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
        out.append(
            {
                "start_pose": [float(a[0]), float(a[1]), yaw],
                "end_pose": [float(b[0]), float(b[1]), yaw],
                "shape": "LSR",
                "radius": 999.999,
                "segment_length": [0.0, length, 0.0],
            }
        )
    return out


def nuscenes_map_json(
    geom: HdGeometry, canvas_edge: tuple[float, float], rng: np.random.Generator
) -> dict[str, Any]:
    """The map expansion v1.3 JSON object (``maps/expansion/<map>.json``) for ``geom``."""
    token = _Tokens(rng)
    nodes: list[dict[str, Any]] = []
    polygons: list[dict[str, Any]] = []
    lines: list[dict[str, Any]] = []

    def node_tokens(coords: Any, token: Callable[[], str] = token) -> list[str]:
        out = []
        for x, y in np.asarray(coords, dtype=np.float64)[:, :2]:
            t = token()
            nodes.append({"token": t, "x": round(float(x), 4), "y": round(float(y), 4)})  # NODE_GRID_M
            out.append(t)
        return out

    def add_polygon(poly: Polygon, token: Callable[[], str] = token) -> str:
        # Snap to the 0.1 mm grid the JSON is written at, keeping the polygon valid there.
        poly = shapely.set_precision(poly, NODE_GRID_M)
        if poly.geom_type != "Polygon":  # snapping split a sliver off: keep the polygon, drop the sliver
            poly = max(_polygons(poly) or list(getattr(poly, "geoms", [])), key=lambda g: g.area)
        t = token()
        ext = np.asarray(poly.exterior.coords)[:-1]
        holes = [
            {"token": token(), "node_tokens": node_tokens(np.asarray(r.coords)[:-1], token)}
            for r in poly.interiors
        ]
        polygons.append({"token": t, "exterior_node_tokens": node_tokens(ext, token), "holes": holes})
        return t

    def add_line(line: LineString) -> str:
        t = token()
        lines.append({"token": t, "node_tokens": node_tokens(line.coords)})
        return t

    drivable_token = token()
    drivable = {"token": drivable_token, "polygon_tokens": [add_polygon(p) for p in geom.drivable]}
    road_segment = [
        {
            "token": token(),
            "polygon_token": add_polygon(p),
            "is_intersection": bool(junction),
            "drivable_area_token": drivable_token,
        }
        for p, junction in geom.road_segments
    ]
    lane: list[dict[str, Any]] = [
        {
            "token": token(),
            "polygon_token": add_polygon(p),
            "lane_type": "CAR",
            "from_edge_line_token": None,
            "to_edge_line_token": None,
            "left_lane_divider_segments": [],
            "right_lane_divider_segments": [],
        }
        for p in geom.lanes
    ]
    road_divider = [
        {"token": token(), "line_token": add_line(ln), "road_segment_token": None}
        for ln in geom.road_dividers
    ]
    lane_divider = [
        {"token": token(), "line_token": add_line(ln), "lane_divider_segments": []}
        for ln in geom.lane_dividers
    ]
    # The junction layers take name-based tokens (uuid5), not the generator's: the records above and
    # everything a world draws from ``rng`` after the map stay as they were before these layers.
    named = _NamedTokens(drivable_token)
    ped_crossing = [
        {"token": named(), "polygon_token": add_polygon(p, named), "road_segment_token": None}
        for p in geom.ped_crossings
    ]
    lane_connector = [
        {"token": named(), "polygon_token": add_polygon(poly, named)} for _, poly, _, _ in geom.connectors
    ]
    arcline_path_3: dict[str, Any] = {}
    connectivity: dict[str, dict[str, list[str]]] = {}
    for rec, centre in zip(lane, geom.lane_centres, strict=True):
        connectivity[rec["token"]] = {"incoming": [], "outgoing": []}
        if centre is not None:
            arcline_path_3[rec["token"]] = _straight_arclines(np.asarray(centre.coords))
    for rec, (line, _, i, o) in zip(lane_connector, geom.connectors, strict=True):
        arcline_path_3[rec["token"]] = _straight_arclines(np.asarray(line.coords))
        connectivity[rec["token"]] = {"incoming": [lane[i]["token"]], "outgoing": [lane[o]["token"]]}
        connectivity[lane[i]["token"]]["outgoing"].append(rec["token"])
        connectivity[lane[o]["token"]]["incoming"].append(rec["token"])
    return {
        "version": "1.3",
        "canvas_edge": [float(canvas_edge[0]), float(canvas_edge[1])],
        "polygon": polygons,
        "line": lines,
        "node": nodes,
        "drivable_area": [drivable],
        "road_segment": road_segment,
        "road_block": [],
        "lane": lane,
        "ped_crossing": ped_crossing,
        "walkway": [],
        "stop_line": [],
        "carpark_area": [],
        "road_divider": road_divider,
        "lane_divider": lane_divider,
        "traffic_light": [],
        "lane_connector": lane_connector,
        "arcline_path_3": arcline_path_3,
        "connectivity": connectivity,
    }


def av2_map_archive(
    geom: HdGeometry, rng: np.random.Generator, segment_length_m: float = 40.0
) -> dict[str, Any]:
    """The av2 ``log_map_archive_<log_id>.json`` object: lane segments, drivable areas, no crossings.

    Lanes are cut into segments of about ``segment_length_m`` with successor / predecessor links, as
    av2 stores them; each drivable area is one road-segment polygon (av2 areas have no holes).
    """
    next_id = iter(range(int(rng.integers(10_000_000, 20_000_000)), 2**31))

    def pts(coords: Any) -> list[dict[str, float]]:
        return [
            {"x": round(float(x), 3), "y": round(float(y), 3), "z": 0.0} for x, y in np.asarray(coords)[:, :2]
        ]

    lane_segments: dict[str, Any] = {}
    for left, right, left_mark, right_mark in geom.lane_boundaries:
        n_seg = max(1, int(round(left.length / segment_length_m)))
        ids = [next(next_id) for _ in range(n_seg)]
        for k, seg_id in enumerate(ids):
            a, b = k / n_seg, (k + 1) / n_seg
            lane_segments[str(seg_id)] = {
                "id": seg_id,
                "is_intersection": False,
                "lane_type": "VEHICLE",
                "left_lane_boundary": pts(shapely.ops.substring(left, a, b, normalized=True).coords),
                "left_lane_mark_type": left_mark,
                "right_lane_boundary": pts(shapely.ops.substring(right, a, b, normalized=True).coords),
                "right_lane_mark_type": right_mark,
                "successors": [ids[k + 1]] if k + 1 < n_seg else [],
                "predecessors": [ids[k - 1]] if k > 0 else [],
                "right_neighbor_id": None,
                "left_neighbor_id": None,
            }
    drivable_areas: dict[str, Any] = {}
    for poly, _ in geom.road_segments:
        area_id = next(next_id)
        drivable_areas[str(area_id)] = {
            "area_boundary": pts(np.asarray(poly.exterior.coords)[:-1]),
            "id": area_id,
        }
    return {"pedestrian_crossings": {}, "lane_segments": lane_segments, "drivable_areas": drivable_areas}
