"""The full-size generator (bench/bench_scale.py's inputs) at a tiny size, and the lean table reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sdprep.datasets import nuscenes
from sdprep.datasets.nuscenes import iter_table_rows, load_samples, load_samples_devkit
from sdprep.errors import ConfigError, InputFileError
from sdprep.frames.cities import NUSCENES_CITIES
from sdprep.synthetic.scale import ScaleConfig, build_scale_inputs, crop_archive


@pytest.fixture(scope="module")
def scale_inputs(tmp_path_factory):
    cfg = ScaleConfig(
        n_scenes=8,
        keyframes_per_scene=3,
        sweeps_per_keyframe=2,
        osm_padding_nodes=450,
        av2_logs=2,
        av2_frames_per_log=20,
    )
    return build_scale_inputs(cfg, tmp_path_factory.mktemp("scale"))


def key(s):
    cams = tuple((c.channel, c.path, c.intrinsics.tobytes(), c.sensor_to_ego.tobytes()) for c in s.cameras)
    return s.token, s.city, s.timestamp_us, s.pose, cams


def test_config_is_checked():
    with pytest.raises(ConfigError, match="n_scenes"):
        ScaleConfig(n_scenes=900)
    with pytest.raises(ConfigError, match="sweeps_per_keyframe"):
        ScaleConfig(sweeps_per_keyframe=-1)


def test_tables_and_maps_have_the_sizes_asked_for(scale_inputs):
    tables = scale_inputs.nuscenes_root / "v1.0-trainval"
    sample_data = json.loads((tables / "sample_data.json").read_text())
    ego_pose = json.loads((tables / "ego_pose.json").read_text())
    # per scene: 3 keyframes and 2 sweeps after each keyframe but the last, and 6 cameras x 3 keyframes
    assert len(sample_data) == len(ego_pose) == 8 * (3 + 2 * 2 + 6 * 3) == scale_inputs.n_sample_data
    assert sum(r["is_key_frame"] for r in sample_data) == 8 * 3 * 7
    logs = json.loads((tables / "log.json").read_text())
    assert sorted({lg["location"] for lg in logs}) == sorted(c.name for c in NUSCENES_CITIES)
    for city in NUSCENES_CITIES:
        doc = json.loads(
            (scale_inputs.nuscenes_root / "maps" / "expansion" / f"{city.name}.json").read_text()
        )
        assert doc["canvas_edge"] == list(city.extent_m)
        xy = np.array([[n["x"], n["y"]] for n in doc["node"]])
        span = xy.max(axis=0) - xy.min(axis=0)
        assert (span >= 0.7 * np.array(city.extent_m)).all() and (xy.max(axis=0) <= city.extent_m).all()
    splits = json.loads(scale_inputs.split_file.read_text())
    assert [len(splits[s]) for s in ("quarter", "half", "all")] == [2, 4, 8]


def test_pbf_holds_the_cities_and_the_padding(scale_inputs):
    import osmium

    fp = osmium.FileProcessor(str(scale_inputs.osm_pbf))
    ids = [o.id for o in fp if o.is_node()]
    assert len(ids) == scale_inputs.osm_nodes and ids == sorted(ids) and len(set(ids)) == len(ids)
    from sdprep.osm import read_road_ways

    ways, _ = read_road_ways(scale_inputs.osm_pbf)
    lats = np.concatenate([np.asarray(g.coords)[:, 1] for g in ways.geometry])
    assert (lats > 49.9).any() and (np.abs(lats - 42.34) < 0.1).any() and (np.abs(lats - 1.29) < 0.1).any()


def test_av2_logs_have_cropped_archives(scale_inputs):
    archives = sorted(scale_inputs.av2_root.rglob("log_map_archive_*.json"))
    assert len(archives) == 2
    full = {
        "lane_segments": {"1": {"left_lane_boundary": [{"x": 0.0, "y": 0.0}], "right_lane_boundary": []}},
        "drivable_areas": {"2": {"area_boundary": [{"x": 500.0, "y": 0.0}]}},
    }
    cut = crop_archive(full, (-1.0, -1.0, 1.0, 1.0))
    assert list(cut["lane_segments"]) == ["1"] and cut["drivable_areas"] == {}


def test_lean_loader_matches_the_devkit(scale_inputs, boston_world):
    root, sf = scale_inputs.nuscenes_root, scale_inputs.split_file
    for split in ("quarter", "all"):
        ours, ref = (
            load_samples(root, "v1.0-trainval", split, sf),
            load_samples_devkit(root, "v1.0-trainval", split, sf),
        )
        assert [key(s) for s in ours] == [key(s) for s in ref]
    ours = load_samples(boston_world.dataroot, "v1.0-mini", "mini_train")
    ref = load_samples_devkit(boston_world.dataroot, "v1.0-mini", "mini_train")
    assert len(ours[0].cameras) == 6 and [key(s) for s in ours] == [key(s) for s in ref]
    assert len(load_samples(root, "v1.0-trainval", "all", sf)[0].cameras) == 6


def test_table_rows_stream_across_chunks(tmp_path, monkeypatch):
    rows = [{"token": f"t{i}", "nested": {"a": [i, {"b": "}{"}]}, "s": "x}y"} for i in range(50)]
    rows += [{"token": "a}b", "is_key_frame": True, "q": 'say \\"}\\"'}]  # a brace in a string, escapes
    rows += [{"token": "plain", "is_key_frame": False}]
    path = tmp_path / "t.json"
    path.write_text(json.dumps(rows, indent=2))
    monkeypatch.setattr(nuscenes, "_CHUNK_CHARS", 37)
    assert list(iter_table_rows(path)) == rows
    assert [r["token"] for r in iter_table_rows(path, lambda t: '"plain"' in t)] == ["plain"]
    bad = tmp_path / "bad.json"
    bad.write_text('[{"token": "a"}, {"token": ')
    with pytest.raises(InputFileError, match="truncated|not valid"):
        list(iter_table_rows(bad))


def test_missing_tables_name_the_folder(tmp_path: Path):
    with pytest.raises(InputFileError, match="no nuScenes tables"):
        load_samples(tmp_path, "v1.0-mini", "mini_train")
