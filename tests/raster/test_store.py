"""sdprep rasterize: the store's contract, determinism across executors, resume after kill -9, refusals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from sdprep.errors import InputFileError
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.schema import validate
from sdprep.store import open_store, read_done
from sdprep.store.zarr_store import writer_lock


def config(world, align, store, **kw):
    return RasterConfig(
        dataset="nuscenes",
        dataroot=world.dataroot,
        align_dir=align,
        store=store,
        version="v1.0-mini",
        split="mini_train",
        **kw,
    )


def data_files(store: Path) -> dict[str, bytes]:
    """Every file of the store but the root metadata (which holds the creation time) and the lock."""
    return {
        str(p.relative_to(store)): p.read_bytes()
        for p in sorted(store.rglob("*"))
        if p.is_file() and p.relative_to(store) != Path("zarr.json") and not p.name.startswith(".")
    }


@pytest.fixture(scope="module")
def serial_store(boston_world, boston_align, tmp_path_factory):
    store = tmp_path_factory.mktemp("stores") / "serial.zarr"
    summary = rasterize(config(boston_world, boston_align, store, shard_size=4))
    return store, summary


def test_store_layout_and_manifest(serial_store, boston_world):
    store, summary = serial_store
    root = open_store(store)
    m = root.attrs["sdprep"]
    validate("store", m)
    n = m["n_samples"]
    assert n == summary.n_samples == 18
    assert m["gt_channels"] == ["lane", "road_segment", "lane_divider", "road_divider"]
    assert m["sd_channels"] == ["road"] and m["sd_margin_px"] == 0
    assert m["tile_range_m"] == {"x_min": -200.0, "x_max": 200.0, "y_min": -48.0, "y_max": 48.0}
    assert m["resolution_m_per_px"] == 1.0 and "boston-seaport" in m["alignments"]
    assert root["gt"].shape == (n, 4, 96, 400) and root["gt"].dtype == np.uint8
    assert root["sd"].shape == (n, 1, 96, 400)
    assert root["pose"].dtype == np.float64 and root["timestamp_us"].dtype == np.int64
    assert read_done(root).all()
    gt = root["gt"][:]
    assert set(np.unique(gt)) <= {0, 1} and set(np.unique(root["sd"][:])) <= {0, 1}
    assert root["sd"][:].any(axis=(1, 2, 3)).all()
    assert m["camera_channels"] == [
        "CAM_FRONT_LEFT",
        "CAM_FRONT",
        "CAM_FRONT_RIGHT",
        "CAM_BACK_LEFT",
        "CAM_BACK",
        "CAM_BACK_RIGHT",
    ]
    assert (boston_world.dataroot / str(root["cam_path"][0, 1])).is_file()
    assert root["cam_intrinsics"].shape == (n, 6, 3, 3) and root["cam_sensor_to_ego"].shape == (n, 6, 4, 4)
    assert len(set(root["sample_token"][:].tolist())) == n
    # the ego sits on the road: GT road_segment under the ego pixel (x = 0 -> column 200, y = 0 -> row 48)
    assert gt[:, 1, 47:49, 199:201].any(axis=(1, 2)).mean() > 0.9
    assert summary.bytes_per_sample <= 8 * 1024
    tile_files = [p for p in store.rglob("*") if p.is_file() and p.parts[-3] in ("sd", "gt")]
    assert len(tile_files) <= 2 * (-(-n // 4))  # one shard file per 4 samples and array


def test_workers_and_localcluster_write_the_same_bytes(serial_store, boston_world, boston_align, tmp_path):
    store, _ = serial_store
    reference = data_files(store)
    two = tmp_path / "two.zarr"
    rasterize(config(boston_world, boston_align, two, shard_size=4, workers=2))
    assert data_files(two) == reference
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask_store = tmp_path / "dask.zarr"
        rasterize(
            config(boston_world, boston_align, dask_store, shard_size=4, scheduler=cluster.scheduler_address)
        )
    assert data_files(dask_store) == reference


def test_refusals(serial_store, boston_world, boston_align):
    store, _ = serial_store
    with pytest.raises(InputFileError, match="exists: pass --resume"):
        rasterize(config(boston_world, boston_align, store, shard_size=4))
    with pytest.raises(InputFileError, match="another configuration"):
        rasterize(config(boston_world, boston_align, store, shard_size=4, divider_width_m=3.0, resume=True))
    with writer_lock(store):
        with pytest.raises(InputFileError, match="is being written by"):
            rasterize(config(boston_world, boston_align, store, shard_size=4, resume=True))
    done = rasterize(config(boston_world, boston_align, store, shard_size=4, resume=True))
    assert done.rendered == 0 and done.n_samples == 18


def test_missing_alignment_is_an_error_unless_allowed(boston_world, tmp_path):
    with pytest.raises(InputFileError, match="sdprep align --city boston-seaport"):
        rasterize(config(boston_world, tmp_path / "no_align", tmp_path / "s.zarr"))
    summary = rasterize(config(boston_world, None, tmp_path / "s2.zarr", allow_missing_sd=True))
    root = open_store(tmp_path / "s2.zarr")
    assert root.attrs["sdprep"]["sd_missing_cities"] == ["boston-seaport"]
    assert not root["sd"][:].any() and root["gt"][:].any()
    assert any("no alignment" in n for n in summary.notes)


def test_off_map_pose_and_invalid_polygon_are_counted_not_fatal(boston_world, boston_align, tmp_path):
    import shutil

    root = tmp_path / "nuscenes"
    shutil.copytree(boston_world.dataroot, root, ignore=shutil.ignore_patterns("samples"))
    # one keyframe's LIDAR_TOP ego pose far off the HD map
    tables = root / "v1.0-mini"
    sample_data = json.loads((tables / "sample_data.json").read_text())
    scene = json.loads((tables / "scene.json").read_text())[0]
    lidar = next(
        r
        for r in sample_data
        if r["sample_token"] == scene["first_sample_token"] and r["filename"].startswith("samples/LIDAR_TOP")
    )
    poses = json.loads((tables / "ego_pose.json").read_text())
    for p in poses:
        if p["token"] == lidar["ego_pose_token"]:
            p["translation"] = [-3000.0, -3000.0, 0.0]
    (tables / "ego_pose.json").write_text(json.dumps(poses))
    # one lane polygon turned into a bow-tie (self-intersecting): the devkit drops it, we repair it
    exp = root / "maps" / "expansion" / "boston-seaport.json"
    m = json.loads(exp.read_text())
    lane_poly = next(p for p in m["polygon"] if p["token"] == m["lane"][0]["polygon_token"])
    ext = lane_poly["exterior_node_tokens"]
    ext[0], ext[1] = ext[1], ext[0]
    exp.write_text(json.dumps(m))
    scenes = {s["name"] for s in json.loads((tables / "scene.json").read_text())}
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"mine": sorted(scenes)}))
    cfg = RasterConfig(
        dataset="nuscenes",
        dataroot=root,
        align_dir=boston_align,
        store=tmp_path / "s.zarr",
        split="mine",
        split_file=split,
    )
    summary = rasterize(cfg)
    assert summary.empty_gt == 1 and any("empty GT" in n for n in summary.notes)
    assert any("repaired" in n for n in summary.notes)
    store = open_store(tmp_path / "s.zarr")
    assert int(np.asarray(store["empty_gt"][:]).sum()) == 1 and read_done(store).all()


@pytest.fixture(scope="module")
def long_world(tmp_path_factory):
    from sdprep.synthetic import WorldConfig, build_world

    return build_world(
        WorldConfig(seed=21, n_scenes=10, keyframes_per_scene=40, image_width_px=64),
        tmp_path_factory.mktemp("long"),
    )


def _cli(*args):
    return [sys.executable, "-m", "sdprep_cli.main", *args]


def test_kill_9_half_way_then_resume_equals_a_clean_run(long_world, tmp_path):
    from sdprep.align import AlignConfig, align_city

    align = tmp_path / "align"
    align_city(
        AlignConfig(
            dataset="nuscenes",
            city="boston",
            dataroot=long_world.dataroot,
            osm=long_world.osm_paths[1],
            out=align,
        )
    )
    args = [
        "rasterize",
        "--dataroot",
        str(long_world.dataroot),
        "--split",
        "mini_train",
        "--align",
        str(align),
        "--resolution",
        "0.25",
        "--shard-size",
        "8",
    ]
    clean = tmp_path / "clean.zarr"
    subprocess.run(_cli(*args, "--store", str(clean)), check=True, capture_output=True)
    victim = tmp_path / "victim.zarr"
    proc = subprocess.Popen(
        _cli(*args, "--store", str(victim)), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    fraction = 0.0
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        try:
            done = np.asarray(zarr.open_group(str(victim), mode="r")["done"][:])
            fraction = done.mean()
        except Exception:  # noqa: BLE001 - the store is still being created
            fraction = 0.0
        if fraction >= 0.4:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.01)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert 0.4 <= fraction < 1.0
    assert not read_done(open_store(victim)).all()
    resumed = subprocess.run(
        _cli(*args, "--store", str(victim), "--resume"), check=True, capture_output=True, text=True
    )
    assert "already done" in resumed.stdout and "stale writer lock" in resumed.stdout
    rendered = int(resumed.stdout.split("(")[1].split(" rendered")[0])
    n = open_store(victim).attrs["sdprep"]["n_samples"]
    assert rendered < n
    assert data_files(victim) == data_files(clean)
