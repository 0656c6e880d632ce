"""verify's camera view and camera checks: the calibration the Dataset hands the model, checked and drawn."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from camera_helpers import camera_checks, edited_copy, scaled_intrinsics
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.bev.dataset import IMAGE_MEAN, IMAGE_STD, StoreDataset
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.store import open_store
from sdprep.verify.run import verify_store


@pytest.fixture(scope="module")
def cam_store(boston_world, boston_align, tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("cam") / "s.zarr"
    cfg = RasterConfig(
        dataset="nuscenes", dataroot=boston_world.dataroot, align_dir=boston_align, store=store, shard_size=4
    )
    rasterize(cfg)
    return store


def test_a_correct_store_passes_and_draws_every_camera(cam_store, tmp_path):
    report = verify_store(cam_store, tmp_path / "v", samples=1, metric_samples=20)
    checks = camera_checks(report)
    assert set(checks) == {"camera images", "camera intrinsics", "camera extrinsics", "camera ground ahead"}
    assert all(c.passed for c in checks.values()), [c.line() for c in checks.values()]
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["cameras"]["checked"] and doc["cameras"]["ground_ahead_visible"] > 0.8
    sheets = [p for p in report.figures if p.parent.name == "cameras"]
    assert len(sheets) == 1 and sheets[0].stat().st_size > 20_000
    assert str(sheets[0].relative_to(tmp_path / "v")) in doc["figures"]


@pytest.mark.parametrize("factor", [4.0, 0.25])
def test_wrongly_scaled_intrinsics_fail_in_one_line(cam_store, tmp_path, factor):
    # intrinsics of an image `factor` times the size of the one stored (full-size K with a resized
    # image, or the other way round): the Dataset scales them by the stored image's size
    store = edited_copy(cam_store, tmp_path, "cam_intrinsics", scaled_intrinsics(factor))
    report = verify_store(store, tmp_path / "v", metric_samples=20, draw=False)
    check = camera_checks(report)["camera intrinsics"]
    assert not check.passed and not report.passed
    assert "principal point" in check.line() and "\n" not in check.line()


def test_inverted_extrinsics_fail_the_extrinsics_check(cam_store, tmp_path):
    # sensor_to_ego inverted (ego_to_sensor stored): a rotation still, but the front camera then sits
    # 1.7 m below the ground
    store = edited_copy(
        cam_store,
        tmp_path,
        "cam_sensor_to_ego",
        lambda t: np.linalg.inv(np.where(t.any(axis=(-2, -1), keepdims=True), t, np.eye(4))),
    )
    report = verify_store(store, tmp_path / "v", metric_samples=20, draw=False)
    check = camera_checks(report)["camera extrinsics"]
    assert not check.passed and "above the ground" in check.line()
    assert not report.passed


def test_cameras_upside_down_fail_the_ground_ahead_check(cam_store, tmp_path):
    # each camera's x and y axes flipped (turned 180 deg about its optical axis): rigid, at its
    # height and looking where it looked, so only the ground ahead tells (it lands above the horizon)
    def flip(t: np.ndarray) -> np.ndarray:
        t = t.copy()
        t[..., :3, :3] = t[..., :3, :3] @ np.diag([-1.0, -1.0, 1.0])
        return t

    store = edited_copy(cam_store, tmp_path, "cam_sensor_to_ego", flip)
    report = verify_store(store, tmp_path / "v", metric_samples=20, draw=False)
    checks = camera_checks(report)
    assert checks["camera extrinsics"].passed, checks["camera extrinsics"].line()
    assert not checks["camera ground ahead"].passed, checks["camera ground ahead"].line()
    assert not report.passed


@pytest.fixture(scope="module")
def uncached_store(boston_world, boston_align, tmp_path_factory) -> tuple[Path, Path]:
    """A store without the camera cache over a dataroot of links to the world's files (its own copy
    to break), and that dataroot."""
    out = tmp_path_factory.mktemp("nocache")
    root = out / "dataroot"
    shutil.copytree(boston_world.dataroot, root, copy_function=os.symlink)
    store = out / "s.zarr"
    cfg = RasterConfig(
        dataset="nuscenes",
        dataroot=root,
        align_dir=boston_align,
        store=store,
        shard_size=4,
        camera_cache=False,
    )
    rasterize(cfg)
    return store, root


def test_a_missing_camera_jpeg_fails_verify_naming_the_file(uncached_store, tmp_path):
    store, root = uncached_store
    rel = str(open_store(store).root["cam_path"][0, 3])
    gone = root / rel
    moved = tmp_path / "moved.jpg"
    shutil.move(gone, moved)
    try:
        out = tmp_path / "v"
        result = CliRunner().invoke(
            cli, ["verify", "--store", str(store), "--out", str(out), "--samples", "1"]
        )
    finally:
        shutil.move(moved, gone)
    assert result.exit_code == 1, result.output
    line = next(ln for ln in result.output.splitlines() if "camera images" in ln)
    assert line.startswith("FAIL") and str(gone) in line
    doc = json.loads((out / "verify.json").read_text())
    assert 0 in doc["cameras"]["unreadable_samples"] and doc["cameras"]["checked"]
    # the other samples are still checked, and still pass
    rest = {
        c["name"]: c
        for c in doc["checks"]
        if c["name"].startswith("camera ") and c["name"] != "camera images"
    }
    assert rest and all(c["passed"] for c in rest.values()), rest


def test_a_damaged_camera_jpeg_fails_verify_naming_the_file(uncached_store, tmp_path):
    store, root = uncached_store
    link = root / str(open_store(store).root["cam_path"][0, 1])
    target = Path(os.readlink(link))
    link.unlink()
    link.write_bytes(b"not a jpeg")
    try:
        report = verify_store(store, tmp_path / "v", samples=1, metric_samples=20, draw=False)
    finally:
        link.unlink()
        link.symlink_to(target)
    check = camera_checks(report)["camera images"]
    assert not check.passed and str(link) in check.line() and "cannot be decoded" in check.line()


def _shard0(store: Path, array: str) -> Path:
    """The file of ``array``'s first shard (samples 0 .. shard_size - 1), ``c/0/0...``."""
    return min(p for p in (store / array / "c" / "0").rglob("*") if p.is_file())


def _drop_chunk(store: Path, array: str) -> None:
    """Remove the file of shard 0 of ``array``: zarr then reads its fill value (zeros, empty bytes)."""
    _shard0(store, array).unlink()


def _damage_chunk(store: Path, array: str) -> None:
    path = _shard0(store, array)
    data = bytearray(path.read_bytes())
    data[: len(data) // 2] = b"\x07" * (len(data) // 2)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    ("storage", "damage"),
    [("jpeg95", _drop_chunk), ("jpeg95", _damage_chunk), ("zstd", _drop_chunk), ("zstd", _damage_chunk)],
    ids=["jpeg95-missing", "jpeg95-damaged", "zstd-missing", "zstd-damaged"],
)
def test_a_missing_or_damaged_cache_entry_fails_verify(cam_store, zstd_store, tmp_path, storage, damage):
    src = cam_store if storage == "jpeg95" else zstd_store
    store = tmp_path / "s.zarr"
    shutil.copytree(src, store)
    damage(store, "cam_jpeg" if storage == "jpeg95" else "cam_image")
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=40, draw=False)
    check = camera_checks(report)["camera images"]
    assert not check.passed and not report.passed, check.line()
    assert str(store) in check.line()  # the store, and the array's file or the sample in it


@pytest.fixture(scope="module")
def zstd_store(boston_world, boston_align, tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("zstd") / "s.zarr"
    cfg = RasterConfig(
        dataset="nuscenes",
        dataroot=boston_world.dataroot,
        align_dir=boston_align,
        store=store,
        shard_size=4,
        camera_storage="zstd",
    )
    rasterize(cfg)
    return store


def _blank_slot(paths: np.ndarray) -> np.ndarray:
    paths = paths.astype(object)
    paths[0, 5] = ""
    return paths.astype(str)


@pytest.mark.parametrize("which", ["uncached", "jpeg95", "zstd"])
def test_a_sample_without_one_camera_loads_and_verifies(
    cam_store, zstd_store, uncached_store, tmp_path, which
):
    src = {"uncached": uncached_store[0], "jpeg95": cam_store, "zstd": zstd_store}[which]
    store = edited_copy(src, tmp_path, "cam_path", _blank_slot)
    ds = StoreDataset(store, cameras=True)
    item = ds[0]  # the slot without an image: black, its stored matrices kept
    black = ((0.0 - IMAGE_MEAN) / IMAGE_STD).astype(np.float32)
    np.testing.assert_allclose(
        item["images"][5].numpy(), np.broadcast_to(black[:, None, None], (3, 128, 352))
    )
    assert item["images"][:5].std() > 0.05
    intr, ext = ds.calibration(0)
    np.testing.assert_array_equal(
        intr[5], np.asarray(open_store(store).root["cam_intrinsics"][0, 5], np.float32)
    )
    np.testing.assert_array_equal(item["intrinsics"].numpy(), intr)
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=40, draw=False)
    checks = camera_checks(report)
    assert all(c.passed for c in checks.values()), [c.line() for c in checks.values()]


def test_projection_is_the_inverse_of_the_models_lift():
    import torch

    from sdprep.bev.config import ModelConfig
    from sdprep.bev.model import LiftSplat
    from sdprep.verify.camera import project

    lift = LiftSplat(ModelConfig(width=8))
    k = torch.tensor([[[[200.0, 0, 170], [0, 150, 66], [0, 0, 1]]]])
    rot = torch.tensor([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # a front camera: z forward, x right
    t = torch.eye(4)[None, None].clone()
    t[0, 0, :3, :3], t[0, 0, :3, 3] = rot, torch.tensor([1.5, 0.2, 1.6])
    pts = lift.geometry(k, t)[0, 0]  # (D, fH, fW, 3) ego points of the frustum
    uv, depth = project(pts.reshape(-1, 3).double().numpy(), k[0, 0].numpy(), t[0, 0].numpy())
    want = lift.pixels[None, ..., :2].expand(pts.shape[0], -1, -1, -1).reshape(-1, 2).double().numpy()
    np.testing.assert_allclose(uv, want, atol=1e-3)
    assert (depth > 0).all()
