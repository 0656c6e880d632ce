"""Real third-party data from ../shared/data: our generator writes what the real files hold."""

from __future__ import annotations

import json

import pytest

from sdprep.osm import read_road_ways

# What ../shared/data/PROVENANCE.md records of each real extract: ways in the file and its export bbox
# (lon_min, lat_min, lon_max, lat_max) to the digits given there.
PROVENANCE_EXTRACTS = {
    "boston-seaport_core.osm.gz": (5766, (-71.05439, 42.34741, -71.03726, 42.35525), 5e-6),
    "singapore-onenorth_core.osm.gz": (4205, (103.7830, 1.2907, 103.7945, 1.3045), 5e-5),
}
# The av2 SD files: every way is highway=residential (their source lines carry no tags).
PROVENANCE_SD_WAYS = {"av2_PIT_sd.osm.gz": 1111, "av2_MIA_sd.osm.gz": 1848}


@pytest.mark.parametrize("name", sorted(PROVENANCE_EXTRACTS))
def test_sdprep_reads_the_real_extracts_as_their_provenance_describes(shared_data, name):
    n_ways, (lon0, lat0, lon1, lat1), tol = PROVENANCE_EXTRACTS[name]
    ways, stats = read_road_ways(shared_data / "osm" / name)
    assert stats.ways_read == n_ways
    assert stats.kept == len(ways) > 100
    # ways reaching outside the export keep only their located parts, so roads stay inside the bbox
    w, s, e, n = stats.roads_lonlat_bbox
    assert lon0 - tol <= w and s >= lat0 - tol and e <= lon1 + tol and n <= lat1 + tol


@pytest.mark.parametrize("name", sorted(PROVENANCE_SD_WAYS))
def test_sdprep_keeps_every_way_of_the_av2_sd_files(shared_data, name):
    ways, stats = read_road_ways(shared_data / "osm" / name)
    assert stats.ways_read == stats.kept == len(ways) == PROVENANCE_SD_WAYS[name]
    assert set(ways.highway) == {"residential"} and not stats.dropped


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
