"""verify's camera view on real nuScenes keyframes, with the real road around them.

Each keyframe (six real JPEGs, real calibration and ego pose) added to a copy of nuscenes-real-subset
by docs/figures/make_real_camera_figure.py (the script of docs/verify.md's figure): every keyframe of
../shared/data/nuscenes-cameras-on-map, on the HD excerpts of its map (real lanes and dividers), and
the keyframe of nuscenes-cameras off them, whose map expansion gets the real drivable area of the
map's semantic prior around it as road_segment records. Skipped without ../shared/data.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from camera_helpers import camera_checks, edited_copy, scaled_intrinsics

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
    """The off-map keyframe's store (build_dataroot exits if the prior's frame is not the excerpts')."""
    fig = _figure_module()
    out = tmp_path_factory.mktemp("realcam")
    return fig.build_store(out, refine=False, keyframe=fig.OFF_MAP_KEYFRAME, city=fig.OFF_MAP_CITY)


def _on_map_keyframes() -> list[Path]:
    folder = Path(__file__).resolve().parents[3] / "shared" / "data" / "nuscenes-cameras-on-map"
    return sorted(p.parent for p in folder.glob("*/calibration.json"))


@pytest.fixture(scope="module", params=_on_map_keyframes() or [None], ids=lambda p: p.name if p else "none")
def on_map_stores(request, shared_data, tmp_path_factory) -> dict[str, Path]:
    """A keyframe of nuscenes-cameras-on-map on its map: its stores with --camera-fit squash and lss."""
    if request.param is None:
        pytest.skip("no keyframe in ../shared/data/nuscenes-cameras-on-map")
    fig = _figure_module()
    out = tmp_path_factory.mktemp("onmap")
    prepared = fig.prepare(out, refine=False, keyframe=request.param)
    return {fit: fig.keyframe_store(prepared, out, fit) for fit in ("squash", "lss")}


@pytest.mark.parametrize("fit", ["squash", "lss"])
def test_a_keyframe_on_its_map_has_lanes_and_dividers_and_passes_the_camera_checks(
    on_map_stores, tmp_path, fit
):
    store = on_map_stores[fit]
    root, manifest = open_store(store)
    gt = np.asarray(root["gt"][0])
    layer = {name: int(gt[manifest.gt_channels.index(name)].sum()) for name in manifest.gt_channels}
    # the real HD excerpts around the keyframe: lanes and dividers (road dividers where the road has one)
    assert layer["lane"] > 20 and layer["lane_divider"] + layer["road_divider"] > 20, layer
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=1)
    checks = camera_checks(report)
    assert set(checks) == {"camera images", "camera intrinsics", "camera extrinsics", "camera ground ahead"}
    assert all(c.passed for c in checks.values()), [c.line() for c in checks.values()]
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["cameras"]["ground_ahead_points"] > 20 and doc["cameras"]["camera_fit"] == fit
    sheets = [p for p in report.figures if p.parent.name == "cameras"]
    assert len(sheets) == 1 and sheets[0].stat().st_size > 100_000


@pytest.mark.parametrize("factor", [4.0, 0.25])
def test_a_keyframe_on_its_map_with_wrongly_scaled_intrinsics_fails(on_map_stores, tmp_path, factor):
    store = edited_copy(on_map_stores["squash"], tmp_path, "cam_intrinsics", scaled_intrinsics(factor))
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=1, draw=False)
    check = camera_checks(report)["camera intrinsics"]
    assert not check.passed and "principal point" in check.line() and not report.passed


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
    store = edited_copy(real_cam_store, tmp_path, "cam_intrinsics", scaled_intrinsics(factor))
    report = verify_store(store, tmp_path / "v", samples=1, metric_samples=1, draw=False)
    check = camera_checks(report)["camera intrinsics"]
    assert not check.passed and "principal point" in check.line()
