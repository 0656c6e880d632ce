"""verify's camera view on the real nuScenes keyframe, with the real road surface around it.

The keyframe of ../shared/data/nuscenes-cameras (six real JPEGs, real calibration and ego pose) in
a copy of nuscenes-real-subset whose map expansion gets the real drivable area of the map's semantic
prior around the keyframe as road_segment records: the dataroot docs/figures/make_real_camera_figure.py
builds for docs/verify.md's figure. Skipped without ../shared/data.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from camera_helpers import camera_checks, edited_copy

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
    # build_dataroot inside exits when the prior's frame disagrees with the excerpts
    return _figure_module().build_store(tmp_path_factory.mktemp("realcam"), refine=False)


def test_the_real_road_surface_lands_on_the_road_of_the_real_front_camera(real_cam_store, tmp_path):
    root, manifest = open_store(real_cam_store)
    gt = np.asarray(root["gt"][0])
    assert gt[manifest.gt_channels.index("road_segment")].mean() > 0.05  # the prior's road is in the tile
    report = verify_store(real_cam_store, tmp_path / "v", samples=1, metric_samples=1)
    checks = camera_checks(report)
    assert all(c.passed for c in checks.values()), [c.line() for c in checks.values()]
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["cameras"]["ground_ahead_points"] > 20
    assert doc["cameras"]["ground_ahead_visible"] >= 0.8  # docs/verify.md's figure: 91 %
    sheets = [p for p in report.figures if p.parent.name == "cameras"]
    assert len(sheets) == 1 and sheets[0].stat().st_size > 100_000


@pytest.mark.parametrize("factor", [4.0, 0.25])
def test_the_real_keyframe_with_wrongly_scaled_intrinsics_fails(real_cam_store, tmp_path, factor):
    def scale(k: np.ndarray) -> np.ndarray:
        k = k.copy()
        k[..., :2, :] *= factor
        return k

    store = edited_copy(real_cam_store, tmp_path, "cam_intrinsics", scale)
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=1, draw=False)
    check = camera_checks(report)["camera intrinsics"]
    assert not check.passed and "principal point" in check.line()
