"""GT tiles against the nuScenes devkit's get_map_mask (the reference): generated maps, a real-schema map."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sdprep.datasets import get_adapter
from sdprep.datasets.nuscenes import load_samples
from sdprep.frames import TileSpec
from sdprep.raster.tiles import TileRasterizer

LAYERS = ["lane", "road_segment", "lane_divider", "road_divider"]


def near(a, b):
    """Fraction of a's pixels within 1 px of b's."""
    grown = cv2.dilate(b.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return np.logical_and(a, grown).sum() / max(a.sum(), 1)


def test_gt_agrees_with_get_map_mask(boston_world):
    from nuscenes.map_expansion.map_api import NuScenesMap

    root = boston_world.dataroot
    samples = load_samples(root, "v1.0-mini", "mini_train") + load_samples(root, "v1.0-mini", "mini_val")
    tile = TileSpec()
    ours_r = TileRasterizer(tile, get_adapter("nuscenes").gt_layers(root, "boston-seaport", 2.0).layers)
    nmap = NuScenesMap(dataroot=str(root), map_name="boston-seaport")
    inter = np.zeros(2)
    union = np.zeros(2)
    per_sample = []
    near_ours = []
    near_dev = []
    devkit_failures = 0
    for s in samples:
        ours = ours_r.render(s.pose).astype(bool)
        patch, angle = tile.devkit_patch(np.array(s.pose))
        try:
            dev = nmap.get_map_mask(patch, angle, LAYERS, canvas_size=tile.shape).astype(bool)
        except (
            TypeError
        ):  # shapely 2: 'MultiLineString' object is not iterable (divider re-entering the patch)
            devkit_failures += 1
            continue
        for k in (0, 1):
            inter[k] += np.logical_and(ours[k], dev[k]).sum()
            union[k] += np.logical_or(ours[k], dev[k]).sum()
            if dev[k].sum() > 500:
                per_sample.append(
                    np.logical_and(ours[k], dev[k]).sum() / np.logical_or(ours[k], dev[k]).sum()
                )
        for k in (2, 3):
            if ours[k].any() or dev[k].any():
                near_ours.append(near(ours[k], dev[k]))
                near_dev.append(near(dev[k], ours[k]))
    assert devkit_failures < len(samples) // 4
    iou = inter / union
    # the default (vector) renderer: ~0.996 over the split and >= 0.98 on every tile of this world
    assert iou[0] >= 0.99 and iou[1] >= 0.99, iou
    assert min(per_sample) >= 0.97, min(per_sample)
    assert np.mean(near_ours) >= 0.98 and np.mean(near_dev) >= 0.98
    assert min(near_ours) >= 0.9 and min(near_dev) >= 0.9


def test_pose_off_the_map_gives_an_empty_tile(boston_world):
    r = TileRasterizer(
        TileSpec(), get_adapter("nuscenes").gt_layers(boston_world.dataroot, "boston-seaport", 2.0).layers
    )
    assert r.render((-5000.0, -5000.0, 0.3)).sum() == 0
    assert r.render(
        (boston_world.truth["hd_extent_m"][0] + 300, boston_world.truth["hd_extent_m"][1] + 5, 0.0)
    ).any()


def test_gt_agrees_with_get_map_mask_on_a_map_in_the_real_schema(shared_data, tmp_path):
    """A map another project wrote (22 lane and 22 road polygons fold back along themselves)."""
    import math

    import shapely
    from nuscenes.map_expansion.map_api import NuScenesMap

    expansion = tmp_path / "maps" / "expansion"
    expansion.mkdir(parents=True)
    real = shared_data / "nuscenes-map-format" / "boston-thomaspark.json"
    (expansion / "boston-seaport.json").symlink_to(real)
    city = get_adapter("nuscenes").gt_layers(tmp_path, "boston-seaport", 2.0)
    assert city.repaired_polygons == 44
    tile = TileSpec()
    ours_r = TileRasterizer(tile, city.layers)
    nmap = NuScenesMap(dataroot=str(tmp_path), map_name="boston-seaport")
    rng = np.random.default_rng(0)
    lanes = city.layers[0].tree.geometries
    inter = np.zeros(2)
    union = np.zeros(2)
    for _ in range(60):  # ego poses on lane vertices, any heading
        xy = shapely.get_coordinates(lanes[rng.integers(len(lanes))])
        pose = (*xy[rng.integers(len(xy))], rng.uniform(-math.pi, math.pi))
        patch, angle = tile.devkit_patch(np.array(pose))
        try:
            dev = nmap.get_map_mask(patch, angle, LAYERS[:2], canvas_size=tile.shape).astype(bool)
        except TypeError:  # the devkit under shapely 2 (see test_gt_agrees_with_get_map_mask)
            continue
        ours = ours_r.render(pose)[:2].astype(bool)
        inter += (ours & dev).reshape(2, -1).sum(1)
        union += (ours | dev).reshape(2, -1).sum(1)
    iou = inter / union
    # the folds drawn as one-pixel lines along their length gave lane 0.934, road 0.947
    assert iou[0] >= 0.98 and iou[1] >= 0.98, iou


def test_repaired_polygons_keep_their_surfaces_and_lose_their_folds():
    import shapely

    from sdprep.core.layers import valid_polygons

    # a bow-tie with a spike: make_valid gives a collection of a MultiPolygon and a line
    bow = shapely.Polygon([(0, 0), (10, 10), (10, 0), (0, 10), (0, 0), (-5, 0), (0, 0)])
    parts, repaired = valid_polygons(bow)
    assert repaired and len(parts) == 2 and sum(p.area for p in parts) == pytest.approx(50.0)
    # a 40 m ring traced out and back 2 mm apart (a fold) beside a real 3 m-wide lane
    fold = [(0, 0), (40, 0.002), (40, 0), (0, 0.002), (0, 0)]
    lane = [(0, 10), (40, 10), (40, 13), (0, 13), (0, 10)]
    parts, repaired = valid_polygons(shapely.MultiPolygon([shapely.Polygon(fold), shapely.Polygon(lane)]))
    assert repaired and [p.area for p in parts] == [pytest.approx(120.0)]
    valid = shapely.box(0, 0, 1, 1)
    assert valid_polygons(valid) == ([valid], False)
