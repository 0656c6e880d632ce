"""verify's camera view and camera checks: the calibration the Dataset hands the model, checked and drawn."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from camera_helpers import camera_checks, edited_copy

from sdprep.raster.job import RasterConfig, rasterize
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
    assert set(checks) == {"camera intrinsics", "camera extrinsics", "camera ground ahead"}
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
    def scale(k):
        k = k.copy()
        k[..., :2, :] *= factor
        return k

    store = edited_copy(cam_store, tmp_path, "cam_intrinsics", scale)
    report = verify_store(store, tmp_path / "v", metric_samples=20, draw=False)
    check = camera_checks(report)["camera intrinsics"]
    assert not check.passed and not report.passed
    assert "principal point" in check.line() and "\n" not in check.line()


def test_inverted_extrinsics_send_the_ground_ahead_out_of_the_front_camera(cam_store, tmp_path):
    store = edited_copy(
        cam_store,
        tmp_path,
        "cam_sensor_to_ego",
        lambda t: np.linalg.inv(np.where(t.any(axis=(-2, -1), keepdims=True), t, np.eye(4))),
    )
    report = verify_store(store, tmp_path / "v", metric_samples=20, draw=False)
    checks = camera_checks(report)
    assert not checks["camera ground ahead"].passed or not checks["camera extrinsics"].passed
    assert not report.passed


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
