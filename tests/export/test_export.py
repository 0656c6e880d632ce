"""``export_maptrv2`` on the generated Boston world: MapTRv2's keys and frames, sd_map, JSON, the SD tile.

Checked independently of the code under test: the info keys against MapTRv2's ``_fill_trainval_infos``
(hustvl/MapTR maptrv2, tools/maptrv2/custom_nusc_map_converter.py), ``sensor2lidar_*`` against the
transforms composed from the devkit's records, the annotation frame by moving GT dividers back onto
the map expansion's own lines (read as JSON), ``sd_map`` by moving it back onto the skeleton, and
``sd_map`` drawn over the store's ``sd`` tile of the same sample (acceptance: IoU >= 0.95).
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import shapely

from sdprep.align.skeleton import read_skeleton
from sdprep.export.maptrv2 import MaptrExportConfig, export_maptrv2, read_infos
from sdprep.frames.poses import Se3, rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.raster import RasterConfig, rasterize
from sdprep.raster.tiles import draw_ego_lines
from sdprep.schema import validate
from sdprep.store import open_store
from sdprep.vectors import lidar2global, patch_angle_deg

# MapTRv2's _fill_trainval_infos keys, and obtain_sensor2top's (+ cam_intrinsic for cameras)
INFO_KEYS = {
    "lidar_path",
    "token",
    "prev",
    "next",
    "can_bus",
    "frame_idx",
    "sweeps",
    "cams",
    "map_location",
    "scene_token",
    "lidar2ego_translation",
    "lidar2ego_rotation",
    "ego2global_translation",
    "ego2global_rotation",
    "timestamp",
    "annotation",
}
SENSOR_KEYS = {
    "data_path",
    "type",
    "sample_data_token",
    "sensor2ego_translation",
    "sensor2ego_rotation",
    "ego2global_translation",
    "ego2global_rotation",
    "timestamp",
    "sensor2lidar_rotation",
    "sensor2lidar_translation",
}
CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]


@pytest.fixture(scope="module")
def exported(boston_world, boston_align, tmp_path_factory):
    out = tmp_path_factory.mktemp("export")
    cfg = MaptrExportConfig(
        dataset="nuscenes",
        dataroot=boston_world.dataroot,
        align_dir=boston_align,
        out=out / "nuscenes_map_infos_temporal_train.pkl",
        split="mini_train",
        write_json=True,
        figures=out / "figures",
        figure_samples=2,
    )
    summary = export_maptrv2(cfg)
    return cfg, summary, read_infos(cfg.out)


def _tables(world) -> dict[str, dict[str, dict]]:
    root = world.dataroot / "v1.0-mini"
    return {
        name: {r["token"]: r for r in json.loads((root / f"{name}.json").read_text())}
        for name in ("sample", "sample_data", "calibrated_sensor", "ego_pose", "scene")
    }


def test_infos_have_maptrv2s_keys_in_its_order(exported, boston_world):
    cfg, summary, doc = exported
    infos = doc["infos"]
    tables = _tables(boston_world)
    # MapTRv2 walks nusc.sample in table order, keeping the split's scenes
    split_scenes = {i["scene_token"] for i in infos}
    want = [t for t, s in tables["sample"].items() if s["scene_token"] in split_scenes]
    assert [i["token"] for i in infos] == want and summary.n_infos == len(want) > 10
    for info in infos:
        assert set(info) == INFO_KEYS | {"sd_map"}
        sample = tables["sample"][info["token"]]
        assert (info["prev"], info["next"], info["timestamp"]) == (
            sample["prev"],
            sample["next"],
            sample["timestamp"],
        )
        assert list(info["cams"]) == CAMERAS
        for cam in info["cams"].values():
            assert set(cam) == SENSOR_KEYS | {"cam_intrinsic"} and cam["cam_intrinsic"].shape == (3, 3)
        for sweep in info["sweeps"]:
            assert set(sweep) == SENSOR_KEYS and sweep["type"] == "lidar"
        assert isinstance(info["lidar2ego_rotation"], list) and len(info["lidar2ego_rotation"]) == 4
        assert info["lidar_path"].startswith(str(boston_world.dataroot))
        # no CAN bus expansion in the world: 18 zeros, said so in the metadata
        assert info["can_bus"].shape == (18,) and not info["can_bus"].any()
    # frame_idx counts the keyframes of a scene from 0
    by_scene: dict[str, list[int]] = {}
    for info in infos:
        by_scene.setdefault(info["scene_token"], []).append(info["frame_idx"])
    assert all(v == list(range(len(v))) for v in by_scene.values())
    meta = doc["metadata"]
    assert meta["version"] == "v1.0-mini" and meta["can_bus"].startswith("zeros: no CAN bus expansion")
    assert meta["map_classes"] == ["divider", "ped_crossing", "boundary", "centerline"]
    assert meta["sd_range_m"] == [-25.0, -40.0, 25.0, 40.0] and meta["sd_range_default"]


def test_sensor2lidar_is_the_composed_transform(exported, boston_world):
    _, _, doc = exported
    t = _tables(boston_world)

    def global_T(sd_token: str) -> np.ndarray:
        sd = t["sample_data"][sd_token]
        cs, pose = t["calibrated_sensor"][sd["calibrated_sensor_token"]], t["ego_pose"][sd["ego_pose_token"]]
        ego_T = Se3.from_quaternion(pose["rotation"], pose["translation"]).matrix()
        return ego_T @ Se3.from_quaternion(cs["rotation"], cs["translation"]).matrix()

    n = 0
    for info in doc["infos"]:
        lidar_token = next(
            sd["token"]
            for sd in t["sample_data"].values()
            if sd["sample_token"] == info["token"] and sd["is_key_frame"] and "LIDAR_TOP" in sd["filename"]
        )
        lidar_T_global = np.linalg.inv(global_T(lidar_token))
        for sensor in [*info["cams"].values(), *info["sweeps"]]:
            want = lidar_T_global @ global_T(sensor["sample_data_token"])
            np.testing.assert_allclose(sensor["sensor2lidar_rotation"], want[:3, :3], atol=1e-9)
            np.testing.assert_allclose(sensor["sensor2lidar_translation"], want[:3, 3], atol=1e-7)
            n += 1
    assert n > 6 * len(doc["infos"])


def _lidar_pose(info: dict) -> tuple[np.ndarray, np.ndarray]:
    t, q = lidar2global(
        info["lidar2ego_translation"],
        info["lidar2ego_rotation"],
        info["ego2global_translation"],
        info["ego2global_rotation"],
    )
    return t[:2], rotation_2d(np.radians(patch_angle_deg(q)))


def test_dividers_moved_back_lie_on_the_map_expansions_lines(exported, boston_world):
    """The annotation frame: R(lidar yaw) p + lidar xy puts every divider vertex on an HD divider line."""
    _, _, doc = exported
    expansion = json.loads((boston_world.dataroot / "maps" / "expansion" / "boston-seaport.json").read_text())
    nodes = {n["token"]: (n["x"], n["y"]) for n in expansion["node"]}
    node_tokens = {line["token"]: line["node_tokens"] for line in expansion["line"]}
    lines = [
        shapely.LineString([nodes[t] for t in node_tokens[rec["line_token"]]])
        for layer in ("road_divider", "lane_divider")
        for rec in expansion[layer]
    ]
    hd = shapely.union_all(lines)
    n = 0
    for info in doc["infos"]:
        t, rot = _lidar_pose(info)
        for inst in info["annotation"]["divider"]:
            assert (
                inst.shape[1] == 2
                and np.abs(inst[:, 0]).max() <= 15 + 1e-6
                and np.abs(inst[:, 1]).max() <= 30 + 1e-6
            )
            on_map = inst @ rot.T + t
            assert shapely.distance(shapely.points(on_map), hd).max() < 1e-3
            n += 1
    assert n > 2 * len(doc["infos"])


def test_sd_map_moved_back_lies_on_the_skeleton_and_covers_it(exported, boston_align):
    _, _, doc = exported
    ways = read_skeleton(boston_align / "skeleton" / "boston-seaport.parquet").ways
    skeleton = shapely.union_all(list(ways.geometry))
    by_id = {
        int(i): (c, int(o), int(n))
        for i, c, o, n in zip(ways.osm_id, ways.road_class, ways.oneway, ways.lanes, strict=True)
    }
    for info in doc["infos"]:
        sd = info["sd_map"]
        x0, y0, x1, y1 = sd["range_m"]
        assert sd["frame"] == "lidar" and sd["city"] == "boston-seaport" and sd["residual_m"]["n"] > 0
        t, rot = _lidar_pose(info)
        drawn = []
        for k, line in enumerate(sd["polylines"]):
            assert line.dtype == np.float64 and line.shape[1] == 2 and len(line) >= 2
            assert line[:, 0].min() >= x0 - 1e-6 and line[:, 0].max() <= x1 + 1e-6
            assert line[:, 1].min() >= y0 - 1e-6 and line[:, 1].max() <= y1 + 1e-6
            on_map = line @ rot.T + t
            assert shapely.distance(shapely.points(on_map), skeleton).max() < 1e-3
            assert by_id[sd["osm_id"][k]] == (sd["road_class"][k], sd["oneway"][k], sd["lanes"][k])
            drawn.append(shapely.LineString(on_map))
        inside = shapely.Polygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) * 0.99 @ rot.T + t)
        want = shapely.intersection(skeleton, inside)
        if not want.is_empty:
            probe = shapely.get_coordinates(
                shapely.line_interpolate_point(want, np.arange(0, want.length, 1.0))
            )
            assert shapely.distance(shapely.points(probe), shapely.union_all(drawn)).max() < 1e-3


def test_the_json_is_the_same_document(exported):
    cfg, summary, doc = exported
    assert summary.json_out == cfg.out.with_suffix(".json")
    js = json.loads(summary.json_out.read_text())
    validate("maptrv2_infos", js, "json")
    assert [i["token"] for i in js["infos"]] == [i["token"] for i in doc["infos"]]
    a, b = js["infos"][3], doc["infos"][3]
    for name in ("divider", "boundary"):
        assert len(a["annotation"][name]) == len(b["annotation"][name]) > 0
        for x, y in zip(a["annotation"][name], b["annotation"][name], strict=True):
            np.testing.assert_array_equal(np.asarray(x), y)  # JSON floats round-trip exactly
    np.testing.assert_allclose(
        np.concatenate(a["sd_map"]["polylines"]), np.concatenate(b["sd_map"]["polylines"])
    )
    assert a["sd_map"]["osm_id"] == b["sd_map"]["osm_id"]


def test_figures_are_written(exported):
    _, summary, doc = exported
    assert len(summary.figures) == 2
    for path in summary.figures:
        assert path.suffix == ".png" and path.stat().st_size > 10_000
        assert cv2.imread(str(path)) is not None


def _draw(lines: list[np.ndarray], tile: TileSpec, width_m: float) -> np.ndarray:
    """The polylines burnt on ``tile``'s grid at ``width_m`` by the rasterizer's own line drawing."""
    img = np.zeros(tile.shape, np.uint8)
    if not lines:
        return img
    lengths = np.array([len(line) for line in lines], np.int64)
    return draw_ego_lines(img, tile, np.concatenate(lines).astype(np.float64), lengths, width_m)


def test_sd_map_drawn_over_the_sd_tile_agrees(exported, boston_world, boston_align, tmp_path):
    """Acceptance: sd_map moved from the LiDAR frame to the tile's ego frame and drawn at the tile's
    line width agrees with the store's ``sd`` tile inside the SD range: IoU >= 0.95 per sample."""
    _, _, doc = exported
    store = tmp_path / "train.zarr"
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=boston_world.dataroot,
            align_dir=boston_align,
            store=store,
            version="v1.0-mini",
            split="mini_train",
            camera_cache=False,
            sd_vectors=False,
        )
    )
    root, m = open_store(store)
    tokens = [str(t) for t in root["sample_token"][:]]
    sd, poses = np.asarray(root["sd"][:]), np.asarray(root["pose"][:])
    width = m.line_widths_m["sd"]
    tile = m.sd_tile
    centres = tile.pixel_centres_ego().reshape(-1, 2)
    scores = []
    for info in doc["infos"]:
        i = tokens.index(info["token"])
        ego_xy, ego_rot = poses[i, :2], rotation_2d(poses[i, 2])
        t, rot = _lidar_pose(info)
        lines = [((line @ rot.T + t) - ego_xy) @ ego_rot for line in info["sd_map"]["polylines"]]
        drawn = _draw(lines, tile, width)
        # the SD range in the tile: pixel centres whose LiDAR-frame point is a line width inside it
        lidar = ((centres @ ego_rot.T + ego_xy) - t) @ rot
        x0, y0, x1, y1 = info["sd_map"]["range_m"]
        inside = (
            (lidar[:, 0] > x0 + width)
            & (lidar[:, 0] < x1 - width)
            & (lidar[:, 1] > y0 + width)
            & (lidar[:, 1] < y1 - width)
        ).reshape(tile.shape)
        a, b = drawn.astype(bool) & inside, sd[i].max(axis=0).astype(bool) & inside
        union = int((a | b).sum())
        assert union > 0
        scores.append(int((a & b).sum()) / union)
    print(
        f"sd_map over the sd tile: IoU min {min(scores):.4f}, median {np.median(scores):.4f}, n {len(scores)}"
    )
    assert len(scores) == len(doc["infos"]) and min(scores) >= 0.95, scores


def test_sd_corruption_moves_the_sd_map_seeded_and_leaves_the_gt(exported, tmp_path):
    """--sd-corruption: the suite's corruption of each frame's polylines, the same every run."""
    cfg, _, clean = exported
    docs = []
    for k in range(2):
        out = tmp_path / f"c{k}.pkl"
        export_maptrv2(
            MaptrExportConfig(
                dataset="nuscenes",
                dataroot=cfg.dataroot,
                align_dir=cfg.align_dir,
                out=out,
                split="mini_train",
                sd_corruption="offset:3,seed=5",
            )
        )
        docs.append(read_infos(out))
    a, b = docs
    assert a["metadata"]["sd_corruption"] == "offset:3,seed=5" and a["metadata"]["sd_corruption_seed"] == 5
    moved = 0
    for ca, cb, c0 in zip(a["infos"], b["infos"], clean["infos"], strict=True):
        assert ca["sd_map"]["osm_id"] == cb["sd_map"]["osm_id"]  # seeded: the same every run
        for x, y in zip(ca["sd_map"]["polylines"], cb["sd_map"]["polylines"], strict=True):
            np.testing.assert_array_equal(x, y)
        for name in ("divider", "boundary"):  # the GT is untouched
            assert len(ca["annotation"][name]) == len(c0["annotation"][name])
        if c0["sd_map"]["polylines"] and ca["sd_map"]["polylines"]:
            d = shapely.hausdorff_distance(
                shapely.MultiLineString(c0["sd_map"]["polylines"]),
                shapely.MultiLineString(ca["sd_map"]["polylines"]),
            )
            moved += d > 1.0
    assert moved >= len(clean["infos"]) // 2
