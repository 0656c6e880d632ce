"""Per-sample SD polylines in the store: they match the sd tiles, carry the skeleton's tags, are optional."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from sdprep.align.io import read_alignments
from sdprep.align.skeleton import read_skeleton
from sdprep.bev.polylines import sample_polylines
from sdprep.datasets import get_adapter
from sdprep.frames.poses import rotation_2d
from sdprep.frames.tile import TileSpec
from sdprep.raster import RasterConfig, rasterize
from sdprep.raster.manifest import AXIS_CONVENTION, build_manifest
from sdprep.raster.vectors import VECTOR_CLASSES, PolylineShard, SdVectorizer, WayTable, read_shard, resample
from sdprep.store import open_store, read_done
from sdprep.store.location import StoreLocation
from sdprep.store.zarr_store import create_store

MARGIN_PX = 6


def config(world, align, store, **kw):
    return RasterConfig(
        dataset="nuscenes",
        dataroot=world.dataroot,
        align_dir=align,
        store=store,
        version="v1.0-mini",
        split="mini_train",
        shard_size=4,
        camera_cache=False,
        **kw,
    )


@pytest.fixture(scope="module")
def stores(boston_world, boston_align, tmp_path_factory) -> dict[str, Path]:
    """The Boston world's mini_train with polylines (default) and without, both with an SD margin."""
    root = tmp_path_factory.mktemp("vector_stores")
    out = {}
    for name, vectors in (("with", True), ("without", False)):
        out[name] = root / f"{name}.zarr"
        rasterize(config(boston_world, boston_align, out[name], sd_margin_px=MARGIN_PX, sd_vectors=vectors))
    return out


def draw(lines: list[np.ndarray], tile, width_m: float) -> np.ndarray:
    """The polylines drawn with OpenCV on ``tile``'s grid at ``width_m`` (centres at half-integers)."""
    img = np.zeros(tile.shape, np.uint8)
    shift = 4
    pts = [
        np.round(((line - [tile.x_min_m, tile.y_min_m]) / tile.res_m_per_px - 0.5) * (1 << shift)).astype(
            np.int32
        )
        for line in lines
    ]
    cv2.polylines(img, pts, False, 1, max(1, round(width_m / tile.res_m_per_px)), cv2.LINE_8, shift)
    return img


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = int((a | b).sum())
    return int((a & b).sum()) / union if union else 1.0


def test_polylines_drawn_match_the_sd_tile_of_every_sample(stores):
    """Read as the Dataset reads them (``sample_polylines``, clipped to the margin-free tile) and drawn
    independently (cv2.polylines at the store's SD width): IoU >= 0.95 with each sample's SD tile."""
    root, m = open_store(stores["with"])
    assert m.schema_version == 2 and m.sd_vectors is not None
    assert m.axis_convention.endswith("(docs/contract.md section 3)")
    tile = m.sd_tile
    assert m.sd_vectors.clip_range_m == {
        "x_min": tile.x_min_m,
        "x_max": tile.x_max_m,
        "y_min": tile.y_min_m,
        "y_max": tile.y_max_m,
    }
    sd = np.asarray(root["sd"][:])[:, :, MARGIN_PX:-MARGIN_PX, MARGIN_PX:-MARGIN_PX]  # the Dataset's crop
    n_shards = root["sd_polylines"].shape[0]
    assert n_shards == -(-m.n_samples // m.shard_size)
    scores, n_lines = [], 0
    for k in range(n_shards):
        shard = read_shard(root["sd_polylines"], k, "test")
        assert shard.n_samples == min(m.shard_size, m.n_samples - k * m.shard_size)
        for j in range(shard.n_samples):
            lines = sample_polylines(shard, j, m.tile, clip=True).lines  # StoreDataset's call
            n_lines += len(lines)
            for line in lines:  # clipped to the tile, ego frame, float32
                assert line.dtype == np.float32 and line.shape[1] == 2 and len(line) >= 2
                assert line[:, 0].min() >= m.tile.x_min_m - 1e-3 and line[:, 0].max() <= m.tile.x_max_m + 1e-3
                assert line[:, 1].min() >= m.tile.y_min_m - 1e-3 and line[:, 1].max() <= m.tile.y_max_m + 1e-3
            drawn = draw(lines, m.tile, m.line_widths_m["sd"])
            scores.append(iou(drawn, sd[k * m.shard_size + j].max(axis=0)))
    assert len(scores) == m.n_samples and n_lines > m.n_samples
    assert min(scores) >= 0.95, scores


def test_polylines_carry_the_skeleton_tags(stores, boston_align):
    """Each polyline's osm_id is a way of the skeleton, with that way's class, oneway and lanes."""
    root, m = open_store(stores["with"])
    assert m.sd_vectors is not None and m.sd_vectors.classes == VECTOR_CLASSES
    ways = read_skeleton(boston_align / "skeleton" / "boston-seaport.parquet").ways
    by_id = {
        int(i): (VECTOR_CLASSES.index(c), int(o), int(n))
        for i, c, o, n in zip(ways.osm_id, ways.road_class, ways.oneway, ways.lanes, strict=True)
    }
    seen = set()
    for k in range(root["sd_polylines"].shape[0]):
        shard = read_shard(root["sd_polylines"], k, "test")
        for a in range(len(shard.osm_id)):
            want = by_id[int(shard.osm_id[a])]
            assert (int(shard.road_class[a]), int(shard.oneway[a]), int(shard.lanes[a])) == want
            seen.add(int(shard.osm_id[a]))
    assert len(seen) >= 3


def test_without_polylines_the_tiles_are_the_same_bytes(stores):
    """--no-sd-vectors: no sd_polylines array nor manifest entry; sd, gt, pose identical either way."""
    with_root, with_m = open_store(stores["with"])
    root, m = open_store(stores["without"])
    assert (
        m.sd_vectors is None and "sd_polylines" not in root and "sd_vectors" not in dict(root.attrs["sdprep"])
    )
    assert m.config_hash != with_m.config_hash
    for name in ("sd", "gt", "pose", "sample_token", "empty_gt"):
        assert np.array_equal(np.asarray(root[name][:]), np.asarray(with_root[name][:])), name


def test_a_store_of_schema_version_1_opens_and_resumes_as_written(boston_world, boston_align, tmp_path):
    """A version-1 store (the first axis wording, no polylines) is opened and completed by --resume."""
    cfg = config(boston_world, boston_align, tmp_path / "v1.zarr")
    samples = get_adapter("nuscenes").load_samples(cfg.dataroot, cfg.split, cfg.version, None, 1)
    alignments, missing = read_alignments(cfg.align_dir, (s.city for s in samples), False)
    # version 1 named a contract file outside the repository in its axis wording
    v1_wording = AXIS_CONVENTION.replace("docs/contract.md section 3", "SPEC section 3")
    fresh = build_manifest(cfg, samples, alignments, missing)
    v1 = replace(fresh, schema_version=1, axis_convention=v1_wording)
    legacy = build_manifest(cfg, samples, alignments, missing, like=v1)
    assert legacy.schema_version == 1 and legacy.axis_convention == v1_wording
    assert legacy.sd_vectors is None
    create_store(
        StoreLocation.parse(cfg.store),
        legacy,
        samples,
        (1, *legacy.sd_tile.shape),
        (4, *legacy.tile.shape),
        4,
    )
    assert open_store(cfg.store).manifest.schema_version == 1
    summary = rasterize(RasterConfig(**{**cfg.__dict__, "resume": True}))
    root, m = open_store(cfg.store)
    assert summary.rendered == m.n_samples and read_done(root).all()
    assert m.schema_version == 1 and m.config_hash == legacy.config_hash and "sd_polylines" not in root
    # the tiles are those of a fresh store of this version
    fresh = tmp_path / "v2.zarr"
    rasterize(config(boston_world, boston_align, fresh))
    assert np.array_equal(np.asarray(root["sd"][:]), np.asarray(open_store(fresh).root["sd"][:]))
    shutil.rmtree(fresh)


def test_resample_spaces_points_evenly_along_the_line():
    line = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]], np.float32)
    out = resample(line, 8)
    assert out.shape == (8, 2) and out.dtype == np.float32
    assert np.allclose(out[0], [0, 0]) and np.allclose(out[-1], [3, 4])
    steps = np.hypot(*np.diff(out, axis=0).T)
    assert np.allclose(steps, 1.0, atol=1e-5)  # 7 m in 7 equal steps, the corner included


def test_clipping_in_the_ego_frame_and_shards_of_two_cities():
    """A way crossing the tile is cut at its edges, in the ego frame; a shard of two cities concatenates."""
    import shapely

    geoms = np.array(
        [
            shapely.LineString([(0, 0), (10, 0)]),
            shapely.MultiLineString([[(500, 0), (520, 0)], [(600, 0), (700, 0)]]),
        ],
        dtype=object,
    )
    ways = WayTable.from_skeleton(
        geoms, ["primary", "minor"], np.array([11, 12]), np.array([1, 0], np.int8), np.array([2, 0], np.int16)
    )
    vec = SdVectorizer(TileSpec(), ways)
    a = vec.shard(np.array([[5000.0, 5000.0, 0.0], [0.0, 0.0, 0.3]]))  # nothing near; a rotated ego
    b = vec.shard(np.array([[650.0, 0.0, np.pi]]))  # facing west from x = 650 m
    assert a.sample_offsets.tolist() == [0, 0, 1] and b.sample_offsets.tolist() == [0, 2]
    c, s = np.cos(0.3), np.sin(0.3)
    assert np.allclose(a.xy_m, [[0, 0], [10 * c, -10 * s]], atol=1e-5)
    got = sample_polylines(b, 0, TileSpec(), clip=False)  # as the Dataset reads a margin-free store
    lines = got.lines
    # the part 500-520 m lies 130-150 m ahead; the part 600-700 m is cut to the tile's x in [-200, 200]
    assert [sorted(ln[:, 0].round(3).tolist()) for ln in lines] == [[130.0, 150.0], [-50.0, 50.0]]
    assert got.attrs["class"].tolist() == [VECTOR_CLASSES.index("minor")] * 2
    assert got.attrs["osm_id"].tolist() == [12, 12]
    both = PolylineShard.concat([a, b])
    assert both.n_samples == 3 and both.sample_offsets.tolist() == [0, 0, 1, 3]
    assert [x.tolist() for x in sample_polylines(both, 2, TileSpec(), clip=False).lines] == [
        x.tolist() for x in lines
    ]
    assert sample_polylines(both, 0, TileSpec(), clip=False).lines == []
    assert both.osm_id.tolist() == [11, 12, 12]


def test_the_dataset_s_noise_shift_equals_rasterizing_at_the_moved_pose(stores, boston_align):
    """A stored sample's polylines moved by an SD-noise draw (dx, dy, yaw) and clipped to the tile are
    the skeleton vectorized at the ego pose moved by that draw: the Dataset and the rasterizer move
    and clip alike (vertices to 1 cm). The draws stay within the store's 6 m margin (a
    larger one reaches past the stored range)."""
    root, m = open_store(stores["with"])
    w = read_skeleton(boston_align / "skeleton" / "boston-seaport.parquet").ways
    ways = WayTable.from_skeleton(w.geometry, w.road_class, w.osm_id, w.oneway, w.lanes)
    pose = np.asarray(root["pose"][:], np.float64)
    shard = read_shard(root["sd_polylines"], 0, "test")
    for j, (dx, dy, yaw) in enumerate([(2.5, -1.5, 0.01), (-3.0, 0.5, -0.01), (0.0, 0.0, 0.0)]):
        moved = sample_polylines(shard, j, m.tile, clip=True, shift=(dx, dy, yaw))
        x, y, h = pose[j, :3]
        t = np.array([x, y]) + rotation_2d(h) @ np.array([dx, dy])
        ref = SdVectorizer(m.tile, ways).shard(np.array([[t[0], t[1], h + yaw]]))
        assert len(moved.lines) == len(ref.road_class) > 0
        got = np.concatenate(moved.lines)
        assert sorted(np.round(got, 2).tolist()) == sorted(np.round(ref.xy_m, 2).tolist())
        assert sorted(moved.attrs["osm_id"].tolist()) == sorted(ref.osm_id.tolist())
