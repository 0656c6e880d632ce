"""The tile renderers against each other and against a plain per-polygon OpenCV rendering."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import shapely

from sdprep.core.layers import Layer
from sdprep.datasets import get_adapter
from sdprep.frames import TileSpec
from sdprep.raster import tiles
from sdprep.raster.tiles import (
    CityRasterizer,
    TileRasterizer,
    VectorRasterizer,
    cull_outside,
    overlap_groups,
    ranges,
    to_pixels,
)


def plain_render(tile: TileSpec, layers: list[Layer], pose: tuple[float, float, float]) -> np.ndarray:
    """One fillPoly per polygon, each ring transformed on its own: the rendering before batching."""
    out = np.zeros((len(layers), *tile.shape), np.uint8)
    a = tile.map_to_pixel_affine(np.array(pose))[None]
    for c, layer in enumerate(layers):
        rings = [[to_pixels(r, a) for r in part] for part in layer.parts]
        if layer.kind == "polygon":
            for part in rings:
                cv2.fillPoly(out[c], part, 1, lineType=cv2.LINE_8, shift=4)
        elif rings:
            width = max(1, round(layer.width_m / tile.res_m_per_px))
            cv2.polylines(out[c], [p[0] for p in rings], False, 1, width, lineType=cv2.LINE_8, shift=4)
    return out


def square(x: float, y: float, side: float) -> shapely.Polygon:
    return shapely.box(x, y, x + side, y + side)


def test_ranges_concatenates_aranges():
    got = ranges(np.array([3, 0, 7]), np.array([5, 0, 10]))
    assert got.tolist() == [3, 4, 7, 8, 9]
    assert ranges(np.array([2]), np.array([2])).size == 0


def test_overlapping_polygons_are_burnt_as_a_union_not_xor():
    a, b = square(0, 0, 20), square(10, 5, 20)  # overlap 10 x 15
    hole = shapely.Polygon(square(40, 0, 30).exterior, [square(50, 10, 10).exterior.coords])
    inside_hole = square(52, 12, 4)  # disjoint from the holed polygon's interior
    layer = Layer.from_geometries("x", "polygon", [a, b, hole, inside_hole])
    groups = overlap_groups(layer)
    assert groups[0] != groups[1]
    tile = TileSpec()
    pose = (30.0, 10.0, 0.4)
    ours = VectorRasterizer(tile, [layer]).render(pose)
    assert np.array_equal(ours, plain_render(tile, [layer], pose))
    a_px = tile.map_to_pixel_affine(np.array(pose))

    def pixel(x: float, y: float) -> int:
        u, v = a_px @ [x, y, 1.0]
        return int(ours[0, int(v), int(u)])

    assert pixel(15.0, 12.0) == 1  # inside both squares: a union (even-odd would clear it)
    assert pixel(5.0, 2.0) == 1 and pixel(25.0, 22.0) == 1
    assert pixel(58.0, 18.0) == 0  # in the hole, outside the small square
    assert pixel(54.0, 14.0) == 1  # the small square inside the hole
    assert ours.sum() >= shapely.union_all([a, b, hole, inside_hole]).area  # fillPoly grows outward


def test_culling_far_vertices_changes_no_pixel():
    # random walks that leave the tile on every side, cross its corners and come back: culled or
    # not, fillPoly and thick polylines draw the same pixels, and most far vertices are dropped
    rng = np.random.default_rng(7)
    h, w = 40, 120
    rings, kept_total, total = [], 0, 0
    for _ in range(300):
        n = int(rng.integers(3, 60))
        start = rng.uniform([-60, -60], [w + 60, h + 60])
        walk = start + np.cumsum(rng.normal(0, 12, (n, 2)), axis=0)
        walk = np.vstack([walk, walk[:1]])  # closed, as shapely's rings are
        rings.append(np.round(walk * 16).astype(np.int32))
    for k in range(0, len(rings), 6):
        group = rings[k : k + 6]
        lengths = np.array([len(r) for r in group])
        for thickness, margin in ((0, 4), (1, 5), (3, 6), (7, 8)):
            q, kept = cull_outside(np.concatenate(group), lengths, (h, w), margin)
            assert kept.sum() == len(q) and (kept >= 2).all()
            culled = np.split(q, np.cumsum(kept)[:-1])
            full, ours = np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)
            if thickness == 0:
                cv2.fillPoly(full, group, 1, lineType=cv2.LINE_8, shift=4)
                cv2.fillPoly(ours, culled, 1, lineType=cv2.LINE_8, shift=4)
            else:
                cv2.polylines(full, group, False, 1, thickness, cv2.LINE_8, 4)
                cv2.polylines(ours, culled, False, 1, thickness, cv2.LINE_8, 4)
            assert np.array_equal(ours, full)
            kept_total, total = kept_total + len(q), total + int(lengths.sum())
    assert kept_total < 0.75 * total  # it does cull: about half of these vertices are far outside
    # a ring wholly inside, or too short to drop anything, comes back as it was
    inside = np.array([[16, 16], [160, 16], [160, 160], [16, 16]], np.int32)
    q, kept = cull_outside(inside, np.array([4]), (h, w), 4)
    assert np.array_equal(q, inside) and kept.tolist() == [4]


def test_groups_never_share_interior(boston_world):
    layers = get_adapter("nuscenes").gt_layers(boston_world.dataroot, "boston-seaport", 2.0).layers
    for layer in layers:
        if layer.kind != "polygon":
            continue
        groups = overlap_groups(layer)
        geoms = layer.tree.geometries
        a, b = layer.tree.query(geoms, predicate="intersects")
        same = (a < b) & (groups[a] == groups[b])
        assert not shapely.relate_pattern(geoms[a[same]], geoms[b[same]], "T********").any()


def test_vector_renderer_matches_plain_rendering(boston_world, boston_align):
    from sdprep.align.skeleton import read_skeleton
    from sdprep.core.layers import sd_layers
    from sdprep.datasets.nuscenes import load_samples

    root = boston_world.dataroot
    samples = load_samples(root, "v1.0-mini", "mini_train") + load_samples(root, "v1.0-mini", "mini_val")
    skel = read_skeleton(next((boston_align / "skeleton").glob("*.parquet")))
    sets = [
        (TileSpec(), get_adapter("nuscenes").gt_layers(root, "boston-seaport", 2.0).layers),
        (
            TileSpec().with_margin(8),
            sd_layers(skel.ways.geometry, skel.ways.road_class, ("road",), 2.0).layers,
        ),
    ]
    poses = [s.pose for s in samples] + [(-5000.0, -5000.0, 0.3)]  # and one off the map
    for tile, layers in sets:
        r = VectorRasterizer(tile, layers)
        batch = r.render_many(np.array(poses))  # a worker renders a shard at a time
        assert batch.shape == (len(poses), len(layers), *tile.shape)
        for pose, drawn in zip(poses, batch, strict=True):
            expected = plain_render(tile, layers, pose)
            assert np.array_equal(drawn, expected)
            assert np.array_equal(r.render(pose), expected)
        assert not batch[-1].any()


def test_city_raster_is_close_to_the_vector_renderer(boston_world):
    from sdprep.datasets.nuscenes import load_samples

    root = boston_world.dataroot
    samples = load_samples(root, "v1.0-mini", "mini_train")
    tile = TileSpec()
    layers = get_adapter("nuscenes").gt_layers(root, "boston-seaport", 2.0).layers
    city, vec = CityRasterizer(tile, layers), VectorRasterizer(tile, layers)
    inter = np.zeros(4)
    union = np.zeros(4)
    for s in samples:
        a, b = city.render(s.pose).astype(bool), vec.render(s.pose).astype(bool)
        inter += (a & b).reshape(4, -1).sum(1)
        union += (a | b).reshape(4, -1).sum(1)
    iou = inter / union
    assert iou[:2].min() >= 0.97, iou  # polygons
    assert iou[2:].min() >= 0.9, iou  # 2 m lines: one pixel more or less is a third of them
    assert city.render((-5000.0, -5000.0, 0.3)).sum() == 0


def test_auto_falls_back_to_vector_beyond_the_budget(boston_world, monkeypatch):
    layers = get_adapter("nuscenes").gt_layers(boston_world.dataroot, "boston-seaport", 2.0).layers
    assert TileRasterizer(TileSpec(), layers).method == "vector"
    assert TileRasterizer(TileSpec(), layers, method="auto").method == "city"
    monkeypatch.setattr(tiles, "MAX_CITY_RASTER_PX", 1000)
    assert TileRasterizer(TileSpec(), layers, method="auto").method == "vector"


def test_a_shard_of_several_cities_gets_each_tile_from_its_own_city():
    from sdprep.raster.worker import render_by_city

    tile = TileSpec(x_min_m=-20, x_max_m=20, y_min_m=-10, y_max_m=10, res_m_per_px=0.5)

    def city(side: float) -> TileRasterizer:
        road = Layer.from_geometries("road", "polygon", [square(-side, -side, 2 * side)])
        line = Layer.from_geometries("edge", "line", [shapely.LineString([(-30, side), (30, side)])], 1.0)
        return TileRasterizer(tile, [road, line])

    rasterizers = {"a": city(3.0), "b": city(7.0), "c": city(12.0)}
    cities = np.array(["a", "a", "b", "a", "c", "c", "b"])  # runs, and a city coming back
    rng = np.random.default_rng(1)
    poses = np.column_stack([rng.uniform(-4, 4, (7, 2)), rng.uniform(-3, 3, 7)])
    got = render_by_city(rasterizers, poses, cities)
    want = np.stack([rasterizers[c].render(tuple(p)) for c, p in zip(cities, poses, strict=True)])
    assert got.shape == (7, 2, *tile.shape) and got.any()
    assert np.array_equal(got, want)
    # each city's tiles differ from another city's at the same pose: the test can tell them apart
    first = tuple(poses[0])
    assert not np.array_equal(rasterizers["a"].render(first), rasterizers["b"].render(first))
    with pytest.raises(ValueError, match="shape"):
        rasterizers["a"].render_many(poses[:2], np.zeros((3, 2, *tile.shape), np.uint8))
