"""av2 GT vectors of the real logs in ../shared/data/av2, exported and checked against the log map archives.

The export (``sdprep export maptrv2 --dataset av2``) of the four real logs carries MapTRv2's three av2
classes; every instance is checked against the archive's own JSON, read here with the json module
(not through the av2 API the export uses): each vertex lies on the geometry its class is made of
(divider: a boundary between two neighbouring non-intersection lane segments; ped_crossing: a
crossing's outline; boundary: a drivable area's outline), within the patch; and, the other way,
every piece of the drivable areas' outer outline inside the shrunk patch is covered by a boundary
instance, every crossing inside it by a ped_crossing instance.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from real_roots import AV2_CITIES, av2_root

from sdprep.export.maptrv2 import MaptrExportConfig, export_maptrv2, read_infos

pytestmark = pytest.mark.slow  # about a minute: two cities aligned, four logs exported
CITIES = AV2_CITIES
STRIDE = 150
ON_M = 0.01  # a vertex on its source geometry (the lane graph rounds to 1 mm)
PATCH_X_M, PATCH_Y_M, SHRINK_M = 30.0, 15.0, 0.2
SIMPLIFY_M = 0.2  # the converter's LineString.simplify(0.2) of the divider paths


@pytest.fixture(scope="module")
def exported(shared_data, tmp_path_factory):
    """The real logs linked as a split folder, their SD roads aligned, the export read back."""
    root = av2_root(shared_data, tmp_path_factory.mktemp("real_av2_export"), split="val", refine=False)
    cfg = MaptrExportConfig(
        dataset="av2",
        dataroot=root / "dataroot",
        align_dir=root / "align",
        out=root / "av2_map_infos_val.pkl",
        split="val",
        frame_stride=STRIDE,
    )
    summary = export_maptrv2(cfg)
    return summary, read_infos(cfg.out), shared_data / "av2"


def _archive(av2_root: Path, log_id: str) -> dict:
    (path,) = sorted((av2_root / log_id / "map").glob("log_map_archive_*.json"))
    return json.loads(path.read_text())


def _xy(points: list[dict]) -> np.ndarray:
    return np.array([[p["x"], p["y"]] for p in points], np.float64)


def _to_city(info: dict, inst: np.ndarray) -> np.ndarray:
    """(N, 3) ego-frame vertices -> (N, 2) city frame, with the info's own pose."""
    return (np.asarray(inst)[:, :3] @ np.asarray(info["e2g_rotation"]).T + info["e2g_translation"])[:, :2]


def _patch_city(info: dict, shrink_m: float) -> shapely.Polygon:
    """The patch, shrunk, in the city frame: rotated by the yaw only, as the converter places it."""
    hx, hy = PATCH_X_M - shrink_m, PATCH_Y_M - shrink_m
    r = np.asarray(info["e2g_rotation"])
    yaw = np.arctan2(r[1, 0], r[0, 0])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]], np.float64)
    return shapely.Polygon(corners @ rot.T + np.asarray(info["e2g_translation"])[:2])


def _distance(points: np.ndarray, geoms: list) -> np.ndarray:
    union = shapely.union_all(geoms)
    return shapely.distance(shapely.points(points), union)


def test_the_export_of_the_real_logs_carries_the_three_classes(exported):
    summary, doc, _ = exported
    assert doc["metadata"]["dataset"] == "av2" and doc["samples"] is doc["infos"]
    assert summary.n_infos == len(doc["infos"]) > 60  # 4 logs of about 2650 poses, every 150th
    assert {i["log_id"] for i in doc["infos"]} == {
        "3b3570b4-7b0b-3268-a571-b0889dbf40b6",
        "3bffdcff-c3a7-38b6-a0f2-64196d130958",
        "7fab2350-7eaf-3b7e-a39d-6937a4c1bede",
        "adcf7d18-0510-35b0-a2fa-b4cea13a6d76",
    }
    for name in ("divider", "ped_crossing", "boundary"):
        assert summary.instances[name] > 100, summary.instances
    for info in doc["infos"]:
        assert info["token"] == f"{info['log_id']}_{info['timestamp']}"
        for name, instances in info["annotation"].items():
            for inst in instances:
                assert inst.ndim == 2 and inst.shape[1] == 3 and inst.dtype == np.float64, name
                assert np.isfinite(inst).all()
                # the patch is placed by the yaw, the vertices moved by the full pose (roll, pitch): a
                # vertex on the patch's edge may land a few mm past it, as in MapTRv2's converter
                assert np.all(np.abs(inst[:, 0]) <= PATCH_X_M + 0.05), name
                assert np.all(np.abs(inst[:, 1]) <= PATCH_Y_M + 0.05), name


def test_every_vertex_lies_on_what_its_class_is_made_of(exported):
    _, doc, av2_root = exported
    checked = dict.fromkeys(("divider", "ped_crossing", "boundary"), 0)
    for info in doc["infos"]:
        archive = _archive(av2_root, info["log_id"])
        lanes = archive["lane_segments"].values()
        boundaries = [
            shapely.LineString(_xy(ls[f"{side}_lane_boundary"]))
            for ls in lanes
            for side in ("left", "right")
            if not ls["is_intersection"] and ls[f"{side}_neighbor_id"] is not None
        ]
        crossings = [
            shapely.Polygon(np.vstack([_xy(pc["edge1"]), _xy(pc["edge2"])[::-1]])).exterior
            for pc in archive["pedestrian_crossings"].values()
        ]
        areas = [
            shapely.Polygon(_xy(da["area_boundary"])).exterior for da in archive["drivable_areas"].values()
        ]
        patch = _patch_city(info, 0.0)
        for name, source in (("divider", boundaries), ("ped_crossing", crossings), ("boundary", areas)):
            for inst in info["annotation"][name]:
                if len(inst) == 0:
                    continue
                xy = _to_city(info, inst)
                d = _distance(xy, source)
                if name == "divider":
                    # dividers are simplified at 0.2 m (vertices kept are the map's own) before the
                    # clip, so a vertex the clip puts on the patch's edge may lie up to 0.2 m off
                    on_edge = shapely.distance(shapely.points(xy), patch.exterior) < ON_M
                    assert d[on_edge].max(initial=0.0) < SIMPLIFY_M + ON_M, (info["token"], d)
                    d = d[~on_edge]
                assert d.max(initial=0.0) < ON_M, (name, info["token"], float(d.max()))
                checked[name] += 1
    assert min(checked.values()) > 100, checked


def test_the_drivable_outline_and_the_crossings_in_the_patch_are_all_there(exported):
    _, doc, av2_root = exported
    covered_m = 0.0
    for info in doc["infos"]:
        archive = _archive(av2_root, info["log_id"])
        local = _patch_city(info, SHRINK_M + 0.05)  # a hair inside the clip
        surface = shapely.union_all(
            [shapely.Polygon(_xy(da["area_boundary"])) for da in archive["drivable_areas"].values()]
        )
        outline = shapely.intersection(shapely.boundary(surface), local)
        if not outline.is_empty:
            drawn = [
                shapely.LineString(_to_city(info, i)) for i in info["annotation"]["boundary"] if len(i) > 1
            ]
            assert drawn, info["token"]
            probe = shapely.line_interpolate_point(outline, np.arange(0, outline.length, 0.5))
            probe = np.asarray(shapely.get_coordinates(probe))
            assert _distance(probe, drawn).max() < ON_M, info["token"]
            covered_m += outline.length
        inside = [
            pc
            for pc in archive["pedestrian_crossings"].values()
            if shapely.Polygon(np.vstack([_xy(pc["edge1"]), _xy(pc["edge2"])[::-1]])).within(local)
        ]
        drawn_peds = [i for i in info["annotation"]["ped_crossing"] if len(i) > 1]
        assert len(drawn_peds) >= (1 if inside else 0), info["token"]
        for pc in inside:  # each crossing wholly inside the patch is outlined by an instance
            corners = np.vstack([_xy(pc["edge1"]), _xy(pc["edge2"])])
            peds = [shapely.LineString(_to_city(info, i)) for i in drawn_peds]
            assert _distance(corners, peds).max() < ON_M, info["token"]
    assert covered_m > 1000.0
