"""sdprep rasterize: the store's contract, determinism across executors, resume after kill -9, refusals."""

from __future__ import annotations

import hashlib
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
from sdprep.frames.tile import TileSpec
from sdprep.raster import RasterConfig, rasterize
from sdprep.raster.worker import cached_runs
from sdprep.store import open_store, read_done
from sdprep.store.location import StoreLocation
from sdprep.store.zarr_store import writer_lock
from sdprep.synthetic.prepare import prepare_world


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


def tile_files(store: Path) -> list[Path]:
    """The shard files of the tile arrays ``sd`` and ``gt``."""
    return [p for p in sorted(store.rglob("*")) if p.is_file() and p.parts[-3] in ("sd", "gt")]


def test_store_layout_and_manifest(serial_store, boston_world):
    store, summary = serial_store
    root, m = open_store(store)
    n = m.n_samples
    assert n == summary.n_samples == 18
    # docs/contract.md sections 3, 4 and 6: channel names and order, the default tile, the arrays
    assert m.gt_channels == ("lane", "road_segment", "lane_divider", "road_divider")
    assert m.sd_channels == ("road",) and m.sd_margin_px == 0
    assert m.tile == TileSpec(-200.0, 200.0, -48.0, 48.0, 1.0) and m.tile.shape == (96, 400)
    assert m.dataset == "nuscenes" and m.split == "mini_train" and m.shard_size == 4
    assert list(m.alignments) == ["boston-seaport"] and m.sd_missing_cities == ()
    assert m.alignments["boston-seaport"].refine.requested  # the record of `sdprep align --refine`
    assert root["gt"].shape == (n, 4, 96, 400) and root["gt"].dtype == np.uint8
    assert root["sd"].shape == (n, 1, 96, 400)
    assert root["pose"].dtype == np.float64 and root["timestamp_us"].dtype == np.int64
    assert read_done(root).all()
    gt = root["gt"][:]
    assert set(np.unique(gt)) <= {0, 1} and set(np.unique(root["sd"][:])) <= {0, 1}
    assert root["sd"][:].any(axis=(1, 2, 3)).all()
    assert m.camera_channels == (
        "CAM_FRONT_LEFT",
        "CAM_FRONT",
        "CAM_FRONT_RIGHT",
        "CAM_BACK_LEFT",
        "CAM_BACK",
        "CAM_BACK_RIGHT",
    )
    assert (boston_world.dataroot / str(root["cam_path"][0, 1])).is_file()
    assert root["cam_intrinsics"].shape == (n, 6, 3, 3) and root["cam_sensor_to_ego"].shape == (n, 6, 4, 4)
    assert len(set(root["sample_token"][:].tolist())) == n
    # the ego sits on the road: GT road_segment under the ego pixel (x = 0 -> column 200, y = 0 -> row 48)
    assert gt[:, 1, 47:49, 199:201].any(axis=(1, 2)).mean() > 0.9
    assert summary.bytes_per_sample <= 8 * 1024
    assert len(tile_files(store)) <= 2 * (-(-n // 4))  # one shard file per 4 samples and array


def test_config_hash_is_the_documented_recipe(serial_store):
    """sha256 of the manifest JSON without when / where / by which version, plus the sample tokens.

    Recomputed here from the recipe in sdprep/raster/manifest.py's docstring: a store written before
    the manifest became typed resumes only while this stays the same.
    """
    store, _ = serial_store
    root, m = open_store(store)
    hashed = {
        k: v
        for k, v in m.to_dict().items()
        if k not in ("created", "sdprep_version", "config_hash", "sources")
    }
    hashed["alignments"] = {
        city: {k: v for k, v in rec.to_dict().items() if k not in ("created", "sdprep_version")}
        for city, rec in m.alignments.items()
    }
    tokens = "\n".join(str(t) for t in root["sample_token"][:].tolist())
    hashed["samples"] = hashlib.sha256(tokens.encode()).hexdigest()
    assert m.config_hash == hashlib.sha256(json.dumps(hashed, sort_keys=True).encode()).hexdigest()


def test_two_local_workers_write_the_same_bytes(serial_store, boston_world, boston_align, tmp_path):
    store, _ = serial_store
    two = tmp_path / "two.zarr"
    rasterize(config(boston_world, boston_align, two, shard_size=4, workers=2))
    assert data_files(two) == data_files(store)
    assert cached_runs() == []  # the driver dropped its context of each finished run


def test_one_dask_cluster_serves_two_runs_of_one_config_into_their_own_stores(
    serial_store, boston_world, boston_align, tmp_path
):
    """Long-lived workers keep a run's context between shards; the next run must not reuse it.

    Both runs have the same configuration (the config hash leaves out the store path), so a context
    cache keyed by the hash alone wrote the second run's shards into the first store.
    """
    from distributed import LocalCluster

    reference = data_files(serial_store[0])
    first, second = tmp_path / "first.zarr", tmp_path / "second.zarr"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        rasterize(
            config(boston_world, boston_align, first, shard_size=4, scheduler=cluster.scheduler_address)
        )
        written = {p: p.stat().st_mtime_ns for p in tile_files(first)}
        summary = rasterize(
            config(boston_world, boston_align, second, shard_size=4, scheduler=cluster.scheduler_address)
        )
    assert summary.rendered == 18
    for store in (first, second):
        root, _ = open_store(store)
        assert read_done(root).all(), store
        assert data_files(store) == reference, store
    assert open_store(first).manifest.config_hash == open_store(second).manifest.config_hash
    assert {p: p.stat().st_mtime_ns for p in written} == written, "the second run wrote into the first store"


def test_refusals(serial_store, boston_world, boston_align):
    store, _ = serial_store
    with pytest.raises(InputFileError, match="exists: pass --resume"):
        rasterize(config(boston_world, boston_align, store, shard_size=4))
    with pytest.raises(InputFileError, match=r"another configuration .*line_widths_m\.\w+ 2\.0 vs 3\.0"):
        rasterize(config(boston_world, boston_align, store, shard_size=4, divider_width_m=3.0, resume=True))
    with writer_lock(StoreLocation.parse(store)):
        with pytest.raises(InputFileError, match="is being written by"):
            rasterize(config(boston_world, boston_align, store, shard_size=4, resume=True))
    done = rasterize(config(boston_world, boston_align, store, shard_size=4, resume=True))
    assert done.rendered == 0 and done.n_samples == 18


def test_missing_alignment_is_an_error_unless_allowed(boston_world, tmp_path):
    with pytest.raises(InputFileError, match="sdprep align --city boston-seaport"):
        rasterize(config(boston_world, tmp_path / "no_align", tmp_path / "s.zarr"))
    summary = rasterize(config(boston_world, None, tmp_path / "s2.zarr", allow_missing_sd=True))
    root, manifest = open_store(tmp_path / "s2.zarr")
    assert manifest.sd_missing_cities == ("boston-seaport",) and manifest.alignments == {}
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
    expansion = json.loads(exp.read_text())
    lane_poly = next(p for p in expansion["polygon"] if p["token"] == expansion["lane"][0]["polygon_token"])
    ext = lane_poly["exterior_node_tokens"]
    ext[0], ext[1] = ext[1], ext[0]
    exp.write_text(json.dumps(expansion))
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
    store = open_store(tmp_path / "s.zarr").root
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
    # the clean store through the library (align, then rasterize), the victim through the CLI; no
    # --refine: what is compared is the store of one alignment, killed and resumed or not
    tile = TileSpec(res_m_per_px=0.25)
    clean = prepare_world(long_world, tmp_path, ["mini_train"], refine=False, tile=tile, shard_size=8)
    clean = clean.stores["mini_train"]
    args = [
        "rasterize",
        "--dataroot",
        str(long_world.dataroot),
        "--split",
        "mini_train",
        "--align",
        str(tmp_path / "align"),
        "--resolution",
        str(tile.res_m_per_px),
        "--shard-size",
        "8",
    ]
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
    assert not read_done(open_store(victim).root).all()
    resumed = subprocess.run(
        _cli(*args, "--store", str(victim), "--resume"), check=True, capture_output=True, text=True
    )
    assert "already done" in resumed.stdout and "stale writer lock" in resumed.stdout
    rendered = int(resumed.stdout.split("(")[1].split(" rendered")[0])
    victim_manifest = open_store(victim).manifest
    assert rendered < victim_manifest.n_samples
    assert victim_manifest.config_hash == open_store(clean).manifest.config_hash
    assert data_files(victim) == data_files(clean)
