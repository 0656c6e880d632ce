"""``sd_map`` as an SD-prior model takes it: fixed-count polylines with a one-hot class, MapTR's BEV raster.

Golden values from elsewhere: points evenly spaced along a known polyline (by hand), and the mask
MapTRv2's own ``line_ego_to_mask`` makes (hustvl/MapTR maptrv2,
projects/mmdet3d_plugin/datasets/nuscenes_offlinemap_dataset.py: shapely ``affinity.scale`` by the
canvas / patch ratio about the origin, a shift by half the canvas, ``int32`` coordinates, a 3 px
``cv2.polylines``), ported below.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from shapely import LineString, affinity

from sdprep.errors import ConfigError
from sdprep.export.config import PC_RANGES
from sdprep.export.sd_prior import MAPTR_BEV_HW, sd_raster, sd_vectors
from sdprep.raster.vectors import VECTOR_CLASSES

PC = PC_RANGES["nuscenes"]  # x -15..15 (right), y -30..30 (forward)


def _sd_map(lines, classes):
    n = len(lines)
    return {
        "polylines": [np.asarray(line, np.float64) for line in lines],
        "road_class": list(classes),
        "osm_id": list(range(100, 100 + n)),
        "oneway": [1] * n,
        "lanes": [2] * n,
    }


def test_polylines_are_resampled_evenly_with_a_one_hot_class():
    # an L: 10 m up then 10 m right; 5 points are 5 m apart along it
    sd = _sd_map([[[0, 0], [0, 10], [10, 10]], [[-5, -5], [5, -5]]], [VECTOR_CLASSES[0], VECTOR_CLASSES[2]])
    v = sd_vectors(sd, n_points=5)
    assert v.points.shape == (2, 5, 2) and v.points.dtype == np.float32
    np.testing.assert_allclose(v.points[0], [[0, 0], [0, 5], [0, 10], [5, 10], [10, 10]], atol=1e-5)
    np.testing.assert_allclose(v.points[1], [[-5, -5], [-2.5, -5], [0, -5], [2.5, -5], [5, -5]], atol=1e-5)
    assert v.one_hot.shape == (2, len(VECTOR_CLASSES)) and v.one_hot.sum(axis=1).tolist() == [1, 1]
    assert v.one_hot[0, 0] == 1 and v.one_hot[1, 2] == 1
    assert v.mask.all() and v.osm_id.tolist() == [100, 101] and v.classes == VECTOR_CLASSES


def test_normalised_padded_and_filtered():
    sd = _sd_map([[[-15, -30], [15, 30]], [[0, 0], [1, 1]]], [VECTOR_CLASSES[1], "not_a_class"])
    v = sd_vectors(sd, n_points=3, pc_range=PC, max_polylines=4)
    assert v.points.shape == (4, 3, 2) and v.mask.tolist() == [True, False, False, False]
    np.testing.assert_allclose(v.points[0], [[0, 0], [0.5, 0.5], [1, 1]], atol=1e-6)  # MapTR's [0, 1] box
    assert not v.points[1:].any() and not v.one_hot[1:].any()
    with pytest.raises(ConfigError):
        sd_vectors(sd, n_points=1)


def test_the_raster_is_on_maptrs_grid():
    h, w = MAPTR_BEV_HW["nuscenes"]
    assert (h, w) == (200, 100)
    # a line along y = 0 across the patch, and one along x = 7.5 m (right)
    sd = _sd_map([[[-15, 0], [15, 0]], [[7.5, -30], [7.5, 30]]], [VECTOR_CLASSES[0], VECTOR_CLASSES[1]])
    one = sd_raster(sd, PC, (h, w))
    assert one.shape == (1, h, w) and one.dtype == np.uint8
    row = int(0 * h / 60 + h / 2)  # 100
    col = int(7.5 * w / 30 + w / 2)  # 75
    assert one[0][row, 10] == 1 and one[0][row - 4, 10] == 0 and one[0][row + 4, 10] == 0
    assert one[0][50, col] == 1 and one[0][50, col - 4] == 0 and one[0][50, col + 4] == 0
    per_class = sd_raster(sd, PC, (h, w), classes=VECTOR_CLASSES[:2])
    assert per_class.shape == (2, h, w)
    assert per_class[0][row, 10] == 1 and per_class[0][50, col] == 0 and per_class[1][50, col] == 1
    assert ((per_class[0] | per_class[1]) == one[0]).all()


def _maptr_line_ego_to_mask(line, mask, canvas_hw, patch_hw, thickness=3):
    """MapTRv2's ``VectorizedLocalMap.line_ego_to_mask``, ported (see the module docstring)."""
    scale_x, scale_y = canvas_hw[1] / patch_hw[1], canvas_hw[0] / patch_hw[0]
    trans_x, trans_y = canvas_hw[1] / 2, canvas_hw[0] / 2
    line = affinity.scale(line, scale_x, scale_y, origin=(0, 0))
    line = affinity.affine_transform(line, [1.0, 0.0, 0.0, 1.0, trans_x, trans_y])
    coords = np.array(list(line.coords), dtype=np.int32)[:, :2].reshape((-1, 2))
    cv2.polylines(mask, np.int32([coords]), False, color=1, thickness=thickness)


@pytest.mark.parametrize("dataset", ["nuscenes", "av2"])
def test_the_raster_equals_maptrs_own_mask(dataset):
    rng = np.random.default_rng(0)
    pc = PC_RANGES[dataset]
    hw = MAPTR_BEV_HW[dataset]
    patch_hw = (pc[4] - pc[1], pc[3] - pc[0])
    lines = [np.cumsum(rng.normal(0, 4, (6, 2)), axis=0) for _ in range(12)]
    sd = _sd_map(lines, [VECTOR_CLASSES[0]] * len(lines))
    want = np.zeros(hw, np.uint8)
    for line in lines:
        _maptr_line_ego_to_mask(LineString(line), want, hw, patch_hw)
    got = sd_raster(sd, pc, hw)[0]
    assert want.sum() > 500 and (got == want).all()
