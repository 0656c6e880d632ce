"""GT tiles against the nuScenes devkit's get_map_mask (the reference) on generated worlds."""

from __future__ import annotations

import cv2
import numpy as np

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
