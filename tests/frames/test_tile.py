"""The tile convention (docs/contract.md section 3) against the devkit's get_map_mask on synthetic maps."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from sdprep.errors import ConfigError
from sdprep.frames import Se2, TileSpec
from sdprep.synthetic.hdmap import HdGeometry, nuscenes_map_json


def our_mask(tile: TileSpec, pose: np.ndarray, polygons: list[Polygon]) -> np.ndarray:
    """Pixel-centre-in-polygon through TileSpec: the reference definition of docs/contract.md section 3."""
    centres = tile.pixel_centres_ego().reshape(-1, 2)
    in_map = Se2(pose[None]).transform_points(centres)
    union = shapely.union_all(polygons)
    return shapely.contains_xy(union, in_map[:, 0], in_map[:, 1]).reshape(tile.shape)


def devkit_map(tmp_path, polygons, map_name="boston-seaport"):
    from nuscenes.map_expansion.map_api import NuScenesMap

    geom = HdGeometry(road_segments=[(p, False) for p in polygons], drivable=polygons)
    (tmp_path / "maps" / "expansion").mkdir(parents=True, exist_ok=True)
    obj = nuscenes_map_json(geom, (3000.0, 2200.0), np.random.default_rng(0))
    (tmp_path / "maps" / "expansion" / f"{map_name}.json").write_text(json.dumps(obj))
    return NuScenesMap(dataroot=str(tmp_path), map_name=map_name)


def test_default_tile_shape_and_axes():
    tile = TileSpec()
    assert tile.shape == (96, 400)
    c = tile.pixel_centres_ego()
    assert c[0, 0].tolist() == [-199.5, -47.5]
    assert c[0, 1, 0] - c[0, 0, 0] == 1.0  # columns increase forward
    assert c[1, 0, 1] - c[0, 0, 1] == 1.0  # rows increase to the left
    assert TileSpec(res_m_per_px=0.5).shape == (192, 800)


def test_marker_front_left_lands_where_spec_says_and_where_the_devkit_puts_it(tmp_path):
    """A block 100.3-109.7 m ahead and 20.3-23.7 m to the left of an ego heading north-east.

    Its edges stay off pixel edges: there the devkit's cv2.fillPoly takes boundary pixels in.
    """
    tile = TileSpec()
    pose = np.array([1000.0, 800.0, np.radians(40.0)])
    ego = Se2(pose[None])
    marker = Polygon(
        ego.transform_points(np.array([[100.3, 20.3], [109.7, 20.3], [109.7, 23.7], [100.3, 23.7]]))
    )
    ours = our_mask(tile, pose, [marker])
    rows, cols = np.nonzero(ours)
    assert (cols.min(), cols.max()) == (300, 309)  # centres x = 100.5 .. 109.5: columns 300..309
    assert (rows.min(), rows.max()) == (68, 71)  # centres y = 20.5 .. 23.5: rows 68..71 (rows grow left)
    nmap = devkit_map(tmp_path, [marker])
    patch_box, angle = tile.devkit_patch(pose)
    dev = nmap.get_map_mask(patch_box, angle, ["road_segment"], canvas_size=tile.shape)[0].astype(bool)
    assert np.array_equal(dev, ours)


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(300, 2500),
    y=st.floats(300, 1800),
    yaw=st.floats(-np.pi, np.pi),
    res=st.sampled_from([1.0, 0.5]),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_boxes_equal_the_devkit_pixel_for_pixel(tmp_path_factory, x, y, yaw, res, seed):
    """Boxes aligned with the tile, anywhere in it, at any heading: the devkit's mask equals ours.

    cv2.fillPoly (inside the devkit) rounds vertices and takes boundary pixels in, so the two fill
    rules agree exactly when a box's lower edges sit in the upper half of a devkit pixel and its upper
    edges in the lower half (in devkit pixel units, where centres are integers); the boxes are drawn
    so. A half-pixel error in the convention (or in devkit_patch) breaks the equality.
    """
    rng = np.random.default_rng(seed)
    tile = TileSpec(res_m_per_px=res)
    pose = np.array([x, y, yaw])
    boxes = []
    for _ in range(6):
        # edges in devkit pixels d = (ego - min)/res - 0.5: lower frac in (0.55, 0.95), upper (0.05, 0.45)
        iu, iv = rng.integers(0, tile.width_px - 30), rng.integers(0, tile.height_px - 20)
        u0, u1 = iu + rng.uniform(0.55, 0.95), iu + rng.integers(2, 25) + rng.uniform(0.1, 0.4)
        v0, v1 = iv + rng.uniform(0.55, 0.95), iv + rng.integers(2, 15) + rng.uniform(0.1, 0.4)
        corners_px = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]]) + 0.5
        boxes.append(Polygon(Se2(pose[None]).transform_points(tile.pixel_to_ego(corners_px))))
    ours = our_mask(tile, pose, boxes)
    nmap = devkit_map(tmp_path_factory.mktemp("tile"), boxes)
    patch_box, angle = tile.devkit_patch(pose)
    dev = nmap.get_map_mask(patch_box, angle, ["road_segment"], canvas_size=tile.shape)[0].astype(bool)
    assert ours.sum() > 0
    assert np.array_equal(dev, ours)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    x=st.floats(300, 2500),
    y=st.floats(300, 1800),
    yaw=st.floats(-np.pi, np.pi),
    res=st.sampled_from([1.0, 0.5]),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_roads_agree_with_devkit_up_to_its_fill_rule(tmp_path_factory, x, y, yaw, res, seed):
    """Arbitrary roads: ours and the devkit's masks differ only by pixels that touch the other mask.

    The devkit's masks are ours grown by 0-1 px per edge (its fill rule; IoU 0.91-0.96 measured on
    8-20 m roads at 1 m/px), and it rounds polygon vertices to whole pixels, which moves a long
    diagonal edge by up to half a pixel either way; so IoU is not the measure here.
    """
    rng = np.random.default_rng(seed)
    tile = TileSpec(res_m_per_px=res)
    pose = np.array([x, y, yaw])
    polys = []
    for _ in range(4):
        centre = pose[:2] + rng.uniform(-150, 150, 2)
        road = shapely.LineString([centre - rng.uniform(-200, 200, 2), centre + rng.uniform(-200, 200, 2)])
        polys.append(road.buffer(rng.uniform(4.0, 10.0), cap_style="flat"))
    ours = our_mask(tile, pose, polys)
    nmap = devkit_map(tmp_path_factory.mktemp("tile"), polys)
    patch_box, angle = tile.devkit_patch(pose)
    dev = nmap.get_map_mask(patch_box, angle, ["road_segment"], canvas_size=tile.shape)[0].astype(bool)
    kernel = np.ones((3, 3), np.uint8)
    grown_ours = cv2.dilate(ours.astype(np.uint8), kernel).astype(bool)
    grown_dev = cv2.dilate(dev.astype(np.uint8), kernel).astype(bool)
    # The devkit clips polygons to its patch and rounds the clipped vertices, which can set a lone
    # pixel on the canvas border (seen: x=300, y=300, yaw=0.5, seed=237); the interior is compared.
    assert np.logical_and(ours, dev).sum() >= 0.97 * ours.sum()
    assert np.logical_and(ours, ~grown_dev)[1:-1, 1:-1].sum() <= 0.002 * max(ours.sum(), 1)
    assert np.logical_and(dev, ~grown_ours)[1:-1, 1:-1].sum() <= 0.002 * max(dev.sum(), 1)


@settings(max_examples=50, deadline=None)
@given(
    px=st.floats(-199, 199),
    py=st.floats(-47, 47),
    x=st.floats(-1e4, 1e4),
    y=st.floats(-1e4, 1e4),
    yaw=st.floats(-np.pi, np.pi),
)
def test_map_to_pixel_affine_matches_ego_to_pixel(px, py, x, y, yaw):
    tile = TileSpec()
    pose = np.array([x, y, yaw])
    p_map = Se2(pose[None]).transform_points(np.array([[px, py]]))[0]
    a = tile.map_to_pixel_affine(pose)
    assert np.allclose(a @ np.append(p_map, 1.0), tile.ego_to_pixel(np.array([px, py])), atol=1e-6)
    assert np.allclose(tile.pixel_to_ego(tile.ego_to_pixel(np.array([[px, py]]))), [[px, py]], atol=1e-9)


def test_bad_tile_specs_raise_config_error():
    with pytest.raises(ConfigError, match="resolution"):
        TileSpec(res_m_per_px=0)
    with pytest.raises(ConfigError, match="whole number"):
        TileSpec(res_m_per_px=0.7)
    with pytest.raises(ConfigError, match="must exceed"):
        TileSpec(x_min_m=10, x_max_m=-10)
    assert TileSpec().with_margin(10).shape == (116, 420)
