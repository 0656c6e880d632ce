"""verify's camera view on the real nuScenes keyframe, with the real road surface around it.

The keyframe of ../shared/data/nuscenes-cameras (six real JPEGs, real calibration and ego pose) in
a copy of nuscenes-real-subset whose map expansion gets the real drivable area of the map's semantic
prior around the keyframe as road_segment records: the dataroot docs/figures/make_real_camera_figure.py
builds for docs/verify.md's figure. Skipped without ../shared/data.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import zarr

from sdprep.align.pipeline import AlignConfig, align_city
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.store import open_store
from sdprep.verify.run import verify_store

pytestmark = pytest.mark.slow

FIGURE = Path(__file__).resolve().parents[2] / "docs" / "figures" / "make_real_camera_figure.py"


def _figure_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_real_camera_figure", FIGURE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def real_cam_store(shared_data, tmp_path_factory) -> Path:
    fig = _figure_module()
    out = tmp_path_factory.mktemp("realcam")
    root = fig.build_dataroot(out)  # exits when the prior's frame disagrees with the excerpts
    align = out / "align"
    align_city(
        AlignConfig(
            dataset="nuscenes",
            city=fig.CITY,
            dataroot=root,
            osm=shared_data / "nuscenes-real-subset" / f"{fig.CITY}.osm.gz",
            out=align,
            margin_m=1500.0,
        )
    )
    split = out / "split.txt"
    split.write_text(fig.SCENE + "\n")
    store = out / "real.zarr"
    cfg = RasterConfig(dataset="nuscenes", dataroot=root, align_dir=align, store=store, split_file=split)
    rasterize(replace(cfg, camera_cache=True))
    return store


def _camera_checks(report) -> dict[str, object]:
    return {c.name: c for c in report.checks if c.name.startswith("camera")}


def test_the_real_road_surface_lands_on_the_road_of_the_real_front_camera(real_cam_store, tmp_path):
    root, manifest = open_store(real_cam_store)
    gt = np.asarray(root["gt"][0])
    assert gt[manifest.gt_channels.index("road_segment")].mean() > 0.05  # the prior's road is in the tile
    report = verify_store(real_cam_store, tmp_path / "v", samples=1, metric_samples=1)
    checks = _camera_checks(report)
    assert all(c.passed for c in checks.values()), [c.line() for c in checks.values()]
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["cameras"]["ground_ahead_points"] > 20
    assert doc["cameras"]["ground_ahead_visible"] >= 0.8  # docs/verify.md's figure: 91 %
    sheets = [p for p in report.figures if p.parent.name == "cameras"]
    assert len(sheets) == 1 and sheets[0].stat().st_size > 100_000


@pytest.mark.parametrize("factor", [4.0, 0.25])
def test_the_real_keyframe_with_wrongly_scaled_intrinsics_fails(real_cam_store, tmp_path, factor):
    store = tmp_path / "edited.zarr"
    shutil.copytree(real_cam_store, store)
    group = zarr.open_group(store, mode="r+", zarr_format=3)
    k = np.asarray(group["cam_intrinsics"][:])
    k[..., :2, :] *= factor
    group["cam_intrinsics"][:] = k
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=1, draw=False)
    check = _camera_checks(report)["camera intrinsics"]
    assert not check.passed and "principal point" in check.line()
