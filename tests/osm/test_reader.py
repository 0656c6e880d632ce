"""The OSM importer against an independent second pass with a plain pyosmium handler."""

from __future__ import annotations

import numpy as np
import osmium
import pytest
import shapely

from sdprep.errors import InputFileError
from sdprep.osm import ROAD_CLASSES, read_road_ways

REAL = (
    "boston-seaport_core.osm.gz",
    "singapore-onenorth_core.osm.gz",
    "boston-thomaspark.osm.gz",
    "finland-test.osm.pbf",
)


class Counter(osmium.SimpleHandler):
    """Counts ways, and road-class ways with at least two distinct located nodes, without sdprep code."""

    def __init__(self) -> None:
        super().__init__()
        self.ways = 0
        self.roads = 0
        self.partial = 0

    def way(self, w) -> None:
        self.ways += 1
        if w.tags.get("highway") not in ROAD_CLASSES or w.tags.get("area") == "yes":
            return
        located = [(n.lon, n.lat) for n in w.nodes if n.location.valid()]
        if len(set(located)) >= 2:
            self.roads += 1
            self.partial += len(located) < len(w.nodes)


def independent_count(path):
    handler = Counter()
    handler.apply_file(str(path), locations=True)
    return handler


def independent_vertices(path):
    """way id -> (n, 2) lon/lat of its nodes, for ways whose every node is located, read by pyosmium."""
    out = {}
    for obj in osmium.FileProcessor(str(path)).with_locations():
        if obj.is_way() and all(n.location.valid() for n in obj.nodes):
            pts = np.array([(n.lon, n.lat) for n in obj.nodes])
            # a linestring drops a node repeating the previous location
            keep = np.r_[True, np.any(pts[1:] != pts[:-1], axis=1)]
            out[obj.id] = pts[keep]
    return out


@pytest.mark.parametrize("name", REAL)
def test_real_extracts_import_and_counts_match_a_second_pass(shared_data, name):
    path = shared_data / "osm" / name
    ways, stats = read_road_ways(path)
    ref = independent_count(path)
    assert stats.ways_read == ref.ways
    assert stats.kept == len(ways) == ref.roads
    assert stats.kept_with_missing_nodes == ref.partial
    assert stats.kept + sum(stats.dropped.values()) == stats.ways_read
    assert all(g.is_valid and not g.is_empty for g in ways.geometry)
    assert set(ways.highway) <= set(ROAD_CLASSES)


def _assert_vertices_match_the_nodes(path):
    ways, _ = read_road_ways(path)
    nodes = independent_vertices(path)
    complete = [(i, g) for i, g in zip(ways.osm_id.tolist(), ways.geometry, strict=True) if i in nodes]
    assert len(complete) > 0.5 * len(ways)
    for osm_id, geom in complete:
        assert geom.geom_type == "LineString", osm_id
        assert np.array_equal(shapely.get_coordinates(geom), nodes[osm_id]), osm_id


@pytest.mark.parametrize("name", REAL)
def test_real_extracts_keep_each_ways_nodes_in_order(shared_data, name):
    """Geometry, not only counts: every complete way's vertices are its nodes' locations, in order."""
    _assert_vertices_match_the_nodes(shared_data / "osm" / name)


def test_generated_extract_keeps_each_ways_nodes_in_order(boston_world):
    for path in boston_world.osm_paths:
        _assert_vertices_match_the_nodes(path)


def located_runs(path):
    """way id -> its stretches of located nodes (split at each missing node, >= 2 points), by pyosmium."""
    out = {}
    for obj in osmium.FileProcessor(str(path)).with_locations():
        if not obj.is_way() or all(n.location.valid() for n in obj.nodes):
            continue
        runs, run = [], []
        for n in obj.nodes:
            if n.location.valid():
                if not run or run[-1] != (n.lon, n.lat):
                    run.append((n.lon, n.lat))
            else:
                runs.append(run)
                run = []
        runs.append(run)
        out[obj.id] = [r for r in runs if len(r) >= 2]
    return out


def test_missing_nodes_are_kept_in_parts(shared_data):
    """A way cut by the extract's edge keeps each located stretch as its own part, never bridged."""
    path = shared_data / "osm" / "singapore-onenorth_core.osm.gz"
    ways, stats = read_road_ways(path)
    assert stats.kept_with_missing_nodes > 0
    assert stats.dropped["nodes missing from the extract (fewer than 2 left)"] > 0
    runs = located_runs(path)
    cut = [(i, g) for i, g in zip(ways.osm_id.tolist(), ways.geometry, strict=True) if i in runs]
    assert len(cut) == stats.kept_with_missing_nodes
    for osm_id, geom in cut:
        parts = shapely.get_parts(geom)
        assert [shapely.get_coordinates(p).tolist() for p in parts] == [
            [list(pt) for pt in r] for r in runs[osm_id]
        ], osm_id


def test_generated_extract_keeps_roads_and_drops_the_rest(boston_world):
    truth = boston_world.truth["osm_counts"]
    for path in boston_world.osm_paths:
        ways, stats = read_road_ways(path)
        assert stats.ways_read == truth["ways"]
        assert stats.kept == truth["road_ways"]
        for kind in (
            "highway=footway",
            "highway=cycleway",
            "highway=steps",
            "highway=path",
            "highway=track",
            "highway=construction",
            "highway=proposed",
            "highway=pedestrian",
        ):
            assert stats.dropped[kind] == 1, kind
        assert stats.dropped["not a highway (building, railway, landuse ...)"] == 14
        assert sorted(set(ways.name)) == sorted(r["name"] for r in boston_world.truth["roads"] if r["in_osm"])
        one = [o for o, n in zip(ways.oneway, ways.name, strict=True) if n == "Market Street"]
        assert one == [1]


def test_bbox_keeps_only_what_overlaps(boston_world):
    ways, stats = read_road_ways(boston_world.osm_paths[1])
    lon0, lat0, lon1, lat1 = stats.roads_lonlat_bbox
    west = (lon0 - 0.01, lat0 - 0.01, lon0 + 0.001, lat1 + 0.01)
    cut, cut_stats = read_road_ways(boston_world.osm_paths[1], west)
    assert 0 < len(cut) < len(ways)
    assert cut_stats.dropped["outside the city"] == len(ways) - len(cut)


def test_area_yes_is_dropped(tmp_path):
    path = tmp_path / "square.osm"
    path.write_text(
        "<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>\n"
        "<node id='1' lat='1.30' lon='103.78'/><node id='2' lat='1.30' lon='103.781'/>"
        "<node id='3' lat='1.301' lon='103.781'/>\n"
        "<way id='10'><nd ref='1'/><nd ref='2'/><nd ref='3'/><nd ref='1'/>"
        "<tag k='highway' v='service'/><tag k='area' v='yes'/></way>\n"
        "<way id='11'><nd ref='1'/><nd ref='2'/><tag k='highway' v='residential'/>"
        "<tag k='lanes' v='2;3'/></way>\n"
        "</osm>\n"
    )
    ways, stats = read_road_ways(path)
    assert list(ways.osm_id) == [11] and stats.dropped["area=yes"] == 1 and list(ways.lanes) == [0]


def test_bad_files(tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        read_road_ways(tmp_path / "x.osm")
    odd = tmp_path / "x.shp"
    odd.write_text("x")
    with pytest.raises(InputFileError, match="unknown suffix"):
        read_road_ways(odd)
    bad = tmp_path / "x.osm"
    bad.write_text("<osm><way id='1'")
    with pytest.raises(InputFileError, match="could not be read"):
        read_road_ways(bad)
