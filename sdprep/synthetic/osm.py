"""An OSM extract of a synthetic network, as OSM contributors would map it, written with pyosmium.

Roads become centreline ways (highway class, name, oneway, lanes) whose crossings share nodes;
beside them go ways an SD-map importer must ignore (footways, a cycleway, a railway, buildings, a
park, a pedestrian area, a road under construction). Node positions are map-frame points moved by
the inverse of the injected misalignment and projected to WGS84 by the exact inverse of the city's
projection, so the truth of the extract is known to the millimetre.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import osmium
import shapely
from numpy.typing import NDArray
from shapely.geometry import LineString

from sdprep.synthetic.network import LANE_WIDTH_M, RoadNetwork, offset_polyline

F64 = NDArray[np.float64]
OSM_TIMESTAMP = dt.datetime(2024, 5, 1, 12, 0, tzinfo=dt.timezone.utc)


@dataclass
class OsmDraft:
    """Nodes (id -> map-frame xy before misalignment) and ways (id, node ids, tags) of an extract."""

    nodes: dict[int, F64] = field(default_factory=dict)
    ways: list[tuple[int, list[int], dict[str, str]]] = field(default_factory=list)
    _next_node: int = 1000
    _next_way: int = 500

    def add_node(self, xy: F64) -> int:
        """A new node at ``xy``; returns its id."""
        self._next_node += 1
        self.nodes[self._next_node] = np.asarray(xy, dtype=np.float64)
        return self._next_node

    def add_way(self, node_ids: list[int], tags: dict[str, str]) -> int:
        """A new way over ``node_ids``; returns its id."""
        self._next_way += 1
        self.ways.append((self._next_way, node_ids, tags))
        return self._next_way


def draft_osm(network: RoadNetwork, rng: np.random.Generator, jitter_m: float = 0.0) -> OsmDraft:
    """Ways and nodes of the network's OSM roads plus ways to ignore; positions in the map frame.

    Centrelines are simplified to 5 cm (OSM maps curves with few nodes) and carry shared nodes
    where roads cross. ``jitter_m`` adds independent Gaussian noise to each node (tracing error).
    """
    draft = OsmDraft()
    roads = network.osm_roads()
    lines = [shapely.simplify(r.line, 0.05) for r in roads]
    # Insert crossing points into both ways so that they share a node.
    cut_points: list[list[tuple[float, int]]] = [[] for _ in roads]
    for i, k, point in network.crossings(roads):
        nid = draft.add_node(point)
        cut_points[i].append((lines[i].project(shapely.Point(point)), nid))
        cut_points[k].append((lines[k].project(shapely.Point(point)), nid))
    for road, line, cuts in zip(roads, lines, cut_points, strict=True):
        coords = np.asarray(line.coords)
        dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(coords, axis=0), axis=1))])
        items = [(float(d), draft.add_node(c)) for d, c in zip(dist, coords, strict=True)]
        items += [(d, nid) for d, nid in cuts if all(abs(d - e) > 0.5 for e, _ in items)]
        node_ids = [nid for _, nid in sorted(items)]
        tags = {"highway": road.highway, "name": road.name, "lanes": str(road.lanes), "surface": "asphalt"}
        if road.oneway:
            tags["oneway"] = "yes"
        if road.highway in ("primary", "secondary"):
            tags["maxspeed"] = "30 mph" if rng.random() < 0.5 else "50"
        draft.add_way(node_ids, tags)
    if jitter_m > 0:
        for nid in draft.nodes:
            draft.nodes[nid] = draft.nodes[nid] + rng.normal(0.0, jitter_m, size=2)
    _add_ignored_ways(draft, network, rng)
    return draft


def densify_draft(draft: OsmDraft, max_segment_m: float) -> None:
    """Insert nodes so that no way segment is longer than ``max_segment_m`` (in place).

    A deformed world moves each node by the inverse deformation; dense nodes make the ways follow the
    deformed streets between their original vertices too, as if the HD map itself were deformed.
    """
    for k, (wid, node_ids, tags) in enumerate(draft.ways):
        dense = [node_ids[0]]
        for a, b in zip(node_ids[:-1], node_ids[1:], strict=True):
            pa, pb = draft.nodes[a], draft.nodes[b]
            n = int(np.ceil(np.linalg.norm(pb - pa) / max_segment_m))
            dense += [draft.add_node(pa + (pb - pa) * (i / n)) for i in range(1, n)]
            dense.append(b)
        draft.ways[k] = (wid, dense, tags)


def _polyline_way(draft: OsmDraft, points: F64, tags: dict[str, str], closed: bool = False) -> None:
    ids = [draft.add_node(p) for p in points]
    draft.add_way(ids + [ids[0]] if closed else ids, tags)


def _add_ignored_ways(draft: OsmDraft, network: RoadNetwork, rng: np.random.Generator) -> None:
    """Ways that are not road skeleton: the importer must drop every one of them."""
    x0, y0, x1, y1 = network.hd_extent
    roads = network.osm_roads()
    first = roads[0]
    side = 0.5 * first.width_m + 2.5
    sidewalk = shapely.simplify(LineString(offset_polyline(first.centreline, -side)), 0.1)
    _polyline_way(draft, np.asarray(sidewalk.coords), {"highway": "footway", "footway": "sidewalk"})
    cyc = shapely.simplify(LineString(offset_polyline(first.centreline, side + LANE_WIDTH_M)), 0.1)
    _polyline_way(draft, np.asarray(cyc.coords), {"highway": "cycleway"})
    _polyline_way(
        draft, np.array([[x0 + 20, y0 + 10], [x1 - 20, y0 + 40]]), {"railway": "rail", "gauge": "1435"}
    )
    _polyline_way(draft, np.array([[x0 + 60, y1 - 60], [x0 + 90, y1 - 90]]), {"highway": "steps"})
    _polyline_way(draft, np.array([[x0 + 30, y0 + 60], [x0 + 80, y0 + 65]]), {"highway": "path"})
    _polyline_way(
        draft,
        np.array([[x1 - 80, y1 - 30], [x1 - 20, y1 - 25]]),
        {"highway": "construction", "construction": "residential"},
    )
    _polyline_way(draft, np.array([[x1 - 80, y0 + 30], [x1 - 10, y0 + 30]]), {"highway": "proposed"})
    _polyline_way(
        draft,
        np.array([[x0 + 100, y0 + 100], [x0 + 130, y0 + 100], [x0 + 130, y0 + 120], [x0 + 100, y0 + 120]]),
        {"highway": "pedestrian", "area": "yes"},
        closed=True,
    )
    _polyline_way(draft, np.array([[x0 + 10, y0 + 120], [x0 + 60, y0 + 130]]), {"highway": "track"})
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    for _ in range(12):
        bx, by = cx + rng.uniform(-0.4, 0.4) * (x1 - x0), cy + rng.uniform(-0.4, 0.4) * (y1 - y0)
        w, h = rng.uniform(12, 30, size=2)
        ring = np.array([[bx, by], [bx + w, by], [bx + w, by + h], [bx, by + h]])
        _polyline_way(draft, ring, {"building": "yes"}, closed=True)
    park = np.array([[x0 + 200, y0 + 400], [x0 + 260, y0 + 400], [x0 + 260, y0 + 450], [x0 + 200, y0 + 450]])
    _polyline_way(draft, park, {"leisure": "park", "name": "Wharf Green"}, closed=True)


def write_osm(draft: OsmDraft, to_wgs84: Callable[[F64], tuple[F64, F64]], paths: list[Path]) -> None:
    """Write ``draft`` to each path (format from the suffix: .osm, .osm.pbf, .osm.gz, .osm.bz2).

    ``to_wgs84`` maps (N, 2) map-frame metres of the extract (misalignment already applied) to
    (lat, lon) degrees.
    """
    ids = np.fromiter(draft.nodes.keys(), dtype=np.int64)
    xy = np.stack([draft.nodes[i] for i in ids.tolist()])
    lat, lon = to_wgs84(xy)
    meta: dict[str, Any] = {
        "version": 3,
        "changeset": 1,
        "uid": 1,
        "user": "sdprep-synthetic",
        "timestamp": OSM_TIMESTAMP,
    }
    for path in paths:
        path.unlink(missing_ok=True)
        with osmium.SimpleWriter(str(path)) as writer:
            for nid, la, lo in zip(ids.tolist(), lat.tolist(), lon.tolist(), strict=True):
                writer.add_node(osmium.osm.mutable.Node(id=nid, location=(lo, la), tags={}, **meta))
            for wid, nodes, tags in draft.ways:
                writer.add_way(osmium.osm.mutable.Way(id=wid, nodes=nodes, tags=tags, **meta))
