"""Real third-party data from ../shared/data: our generator writes what the real files hold."""

from __future__ import annotations

import json

import osmium


def test_real_osm_extracts_are_read_by_pyosmium(shared_data):
    for name in (
        "boston-seaport_core.osm.gz",
        "singapore-onenorth_core.osm.gz",
        "boston-thomaspark.osm.gz",
        "finland-test.osm.pbf",
    ):
        n_ways = sum(1 for o in osmium.FileProcessor(str(shared_data / "osm" / name)) if o.is_way())
        assert n_ways > 100, name


def test_generated_av2_archive_has_the_real_archives_keys(shared_data, av2_world):
    real = json.loads(next((shared_data / "av2").glob("*/map/log_map_archive_*.json")).read_text())
    ours = json.loads(next(av2_world.dataroot.glob("*/*/map/log_map_archive_*.json")).read_text())
    assert set(ours) == set(real)
    real_lane = next(iter(real["lane_segments"].values()))
    our_lane = next(iter(ours["lane_segments"].values()))
    assert set(our_lane) == set(real_lane)
    assert set(next(iter(ours["drivable_areas"].values()))) == set(
        next(iter(real["drivable_areas"].values()))
    )


def test_generated_nuscenes_map_has_the_real_schemas_layers(shared_data, boston_world):
    real = json.loads((shared_data / "nuscenes-map-format" / "boston-thomaspark.json").read_text())
    ours = json.loads((boston_world.dataroot / "maps/expansion/boston-seaport.json").read_text())
    assert set(real) <= set(ours)
    for layer in ("polygon", "line", "node", "road_segment", "lane", "road_divider", "lane_divider"):
        assert set(ours[layer][0]) == set(real[layer][0]), layer
