"""StoreDataset(sd_corruption=...), train / evaluate --sd-corruption and evaluate --robustness."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402
from sdprep_cli.main import cli  # noqa: E402

from sdprep.align.skeleton import read_skeleton  # noqa: E402
from sdprep.bev.config import TrainConfig  # noqa: E402
from sdprep.bev.dataset import StoreDataset  # noqa: E402
from sdprep.bev.evaluate import SampleRange, evaluate, merge_evaluations  # noqa: E402
from sdprep.bev.train import train  # noqa: E402
from sdprep.core.layers import sd_layers  # noqa: E402
from sdprep.errors import ConfigError, InputFileError  # noqa: E402
from sdprep.frames.poses import rotation_2d  # noqa: E402
from sdprep.pipeline import rasterize_splits, store_path  # noqa: E402
from sdprep.raster.tiles import TileRasterizer  # noqa: E402
from sdprep.raster.vectors import read_shard, to_ego  # noqa: E402
from sdprep.sdprior import NAMES, SdPolylines, draw_sd  # noqa: E402
from sdprep.store import open_store  # noqa: E402
from sdprep.synthetic.prepare import world_align_config  # noqa: E402


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.fixture(scope="module")
def checkpoint(bev_stores, tmp_path_factory):
    out = tmp_path_factory.mktemp("corrupt_eval") / "run"
    cfg = TrainConfig(
        store=bev_stores["mini_train"], out=out, variant="sd_only", epochs=2, width=8, workers=0, lr=3e-3
    )
    train(cfg, log=lambda s: None)
    return out / "checkpoint.pt"


def test_gt_is_untouched_and_level_0_gives_the_stored_tiles(bev_stores):
    store = bev_stores["mini_train"]
    clean = StoreDataset(store)
    positions = list(range(len(clean)))
    ref = clean.batch(positions)
    for spec in ("suite:3", "delete:3,mask:2,pose:3"):
        bad = StoreDataset(store, sd_corruption=spec).batch(positions)
        assert bad["gt"].numpy().tobytes() == ref["gt"].numpy().tobytes()
        assert torch.equal(bad["pose"], ref["pose"])
        assert not torch.equal(bad["sd"], ref["sd"])
    zero = StoreDataset(store, sd_corruption="delete:0,offset:0").batch(positions)
    assert zero["sd"].numpy().tobytes() == ref["sd"].numpy().tobytes()


def test_clean_polylines_drawn_back_give_the_stored_tile(bev_stores, boston_align):
    """Within IoU 0.99 per sample: the stored polylines are clipped to the tile, and OpenCV's thick line
    of a segment cut at the tile's edge differs by a pixel here and there along its length. Drawn from
    the unclipped skeleton in the ego frame, the same drawing gives the stored tile's bytes exactly."""
    store = bev_stores["mini_train"]
    root, m = open_store(store)
    tile = m.tile.with_margin(m.sd_margin_px)
    sd = np.asarray(root["sd"][:])
    pose = np.asarray(root["pose"][:])
    shard = int(root["sd"].shards[0])
    width = m.line_widths_m["sd"]
    ious, exact = [], 0
    skel = read_skeleton(next((boston_align / "skeleton").glob("*.parquet")))
    geoms, classes = skel.ways.geometry, skel.ways.road_class
    layers = sd_layers(geoms, classes, m.sd_channels, width).layers
    renderer = TileRasterizer(tile, layers)
    import shapely

    parts = shapely.get_parts(np.asarray(geoms, dtype=object))
    for i in range(m.n_samples):
        stored = SdPolylines.from_shard(read_shard(root["sd_polylines"], i // shard, "t"), i % shard)
        ious.append(iou(draw_sd(stored, tile, m.sd_channels, width), sd[i]))
        lines = [to_ego(np.asarray(p.coords)[:, :2], pose[i, :2], rotation_2d(pose[i, 2])) for p in parts]
        whole = SdPolylines.from_lines(lines, np.zeros(len(lines), np.int8), np.arange(len(lines)))
        drawn = draw_sd(whole, tile, ("road",), width)
        assert drawn.tobytes() == renderer.render(tuple(pose[i]))[:1].tobytes()
        exact += int(np.array_equal(draw_sd(stored, tile, m.sd_channels, width), sd[i]))
    assert min(ious) >= 0.99 and np.mean(ious) >= 0.995, (min(ious), np.mean(ious), exact)


def test_the_corrupted_tile_and_polylines_show_the_same_map(bev_stores):
    store = bev_stores["mini_train"]
    ds = StoreDataset(store, vectors=True, sd_corruption="outdated:3,offset:3,seed=4")
    clean = StoreDataset(store, vectors=True)
    lower = []
    for k in range(len(ds)):
        item = ds[k]
        lines = SdPolylines.from_lines(
            [t.numpy() for t in item["sd_polylines"]],
            item["sd_polyline_class"].numpy(),
            item["sd_polyline_osm_id"].numpy(),
        )
        drawn = draw_sd(lines, ds.tile, ds.manifest.sd_channels, ds.manifest.line_widths_m["sd"])
        assert iou(drawn, item["sd"].numpy()) >= 0.97  # clipped again to the margin-free tile
        lower.append(iou(clean[k]["sd"].numpy(), item["sd"].numpy()))
    assert np.mean(lower) < 0.8  # and it is another map than the clean one


def test_a_store_without_polylines_is_refused_in_one_line(boston_world, boston_align, tmp_path):
    pbf = next(p for p in boston_world.osm_paths if p.name.endswith(".osm.pbf"))
    align = world_align_config(boston_world, boston_align.parent, osm=pbf)
    rasterize_splits(
        align, ("mini_val",), tmp_path, version=boston_world.truth.get("version"), sd_vectors=False
    )
    store = store_path(tmp_path, "mini_val")
    with pytest.raises(InputFileError, match="no SD polylines.*without --no-sd-vectors"):
        StoreDataset(store, sd_corruption="delete:1")
    StoreDataset(store, sd_corruption="delete:0")  # the identity needs none


def test_train_with_the_suite_mix_and_a_bad_spec(bev_stores, tmp_path):
    store = str(bev_stores["mini_train"])
    base = [
        "train",
        "--store",
        store,
        "--model",
        "sd_only",
        "--epochs",
        "1",
        "--width",
        "8",
        "--workers",
        "0",
    ]
    run = CliRunner().invoke(cli, [*base, "--sd-corruption", "suite:3,mix", "--out", str(tmp_path / "a")])
    assert run.exit_code == 0, run.output
    log = [json.loads(line) for line in (tmp_path / "a" / "log.jsonl").read_text().splitlines()]
    assert log[0]["settings"]["train"]["sd_corruption"] == "suite:3,mix"
    bad = CliRunner().invoke(cli, [*base, "--sd-corruption", "delete:9", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "delete" in bad.output and "[0, 3]" in bad.output
    assert len(bad.output.strip().splitlines()) == 1


def test_robustness_holds_every_member_and_level_with_counts_that_merge(bev_stores, checkpoint, tmp_path):
    store = bev_stores["mini_train"]
    halves = [
        evaluate(store, checkpoint, batch_size=4, robustness=True, samples=SampleRange.parse(p))
        for p in (":4", "4:8")
    ]
    whole = merge_evaluations(halves)
    assert set(whole["robustness"]) == set(NAMES)
    for name, row in whole["robustness"].items():
        assert set(row) == {"1", "2", "3"}
        mean = [row[lv]["iou"]["mean"]["all"] for lv in ("1", "2", "3")]
        assert whole["robustness_score"][name] == pytest.approx(np.mean(mean) / whole["iou"]["mean"]["all"])
    # the merged table is that of evaluating the corruption alone on the whole range
    alone = evaluate(store, checkpoint, batch_size=4, sd_corruption="delete:2", samples=SampleRange(0, 8))
    assert alone["counts"] == whole["robustness"]["delete"]["2"]["counts"]
    assert alone["sd_corruption"] == "delete:2,seed=0"
    with pytest.raises(ConfigError, match="sd_corruption differs"):
        merge_evaluations([halves[0], alone])
    plain = evaluate(store, checkpoint, batch_size=4, samples=SampleRange(4, 8))
    with pytest.raises(ConfigError, match="robustness table"):
        merge_evaluations([halves[0], plain])
    # the CLI writes the JSON and prints the table
    out = tmp_path / "r.json"
    args = ["--checkpoint", str(checkpoint), "--robustness", "--samples", ":4", "--out", str(out)]
    run = CliRunner().invoke(cli, ["evaluate", "--store", str(store), *args])
    assert run.exit_code == 0, run.output
    assert "score" in run.output and all(name in run.output for name in NAMES)
    assert json.loads(out.read_text())["robustness"] == halves[0]["robustness"]


def test_a_batch_is_its_samples_read_one_by_one(bev_stores):
    store = bev_stores["mini_train"]
    ds = StoreDataset(store, vectors=True, sd_corruption="suite:3,mix,seed=2")
    positions = list(range(len(ds)))
    for epoch in (0, 3):
        ds.epoch = epoch
        whole = ds.batch(positions, epoch=epoch)
        items = [ds[k] for k in positions]
        assert whole["sd"].numpy().tobytes() == np.stack([it["sd"].numpy() for it in items]).tobytes()
        packed = ds.collate(items)
        assert all(torch.equal(whole[key], packed[key]) for key in packed if key.startswith("sd_polyline"))


def test_reclassed_ways_keep_the_stored_road_tile_and_change_their_class(bev_stores):
    store = bev_stores["mini_train"]
    clean = StoreDataset(store, vectors=True)
    bad = StoreDataset(store, vectors=True, sd_corruption="reclass:3")
    assert clean.manifest.sd_channels == ("road",)
    positions = list(range(len(clean)))
    a, b = clean.batch(positions), bad.batch(positions)
    assert a["sd"].numpy().tobytes() == b["sd"].numpy().tobytes()  # no channel draws a class
    assert torch.equal(a["sd_polyline_offsets"], b["sd_polyline_offsets"])
    assert not torch.equal(a["sd_polyline_class"], b["sd_polyline_class"])


def test_loader_workers_run_one_blas_thread():
    from threadpoolctl import threadpool_info

    from sdprep.bev.loader import one_blas_thread

    before = {i["internal_api"]: i["num_threads"] for i in threadpool_info()}
    try:
        one_blas_thread(0)
        assert all(i["num_threads"] == 1 for i in threadpool_info())
    finally:
        from threadpoolctl import threadpool_limits

        threadpool_limits(max(before.values(), default=1))


def _stages(ds: StoreDataset, k: int, spec: str):
    """The corruption stages of sample ``k`` of ``ds`` as the Dataset keys them."""
    from sdprep.sdprior import SdBatch, parse_corruption_spec
    from sdprep.sdprior.corrupt import corrupt_stages

    ds._open()
    i = ds.indices[k]
    block = ds._shard(i // ds.shard)
    clean = SdBatch.from_shard(block["sd_vectors"], [i % ds.shard])
    st = corrupt_stages(
        clean,
        parse_corruption_spec(spec),
        tokens=[ds._token[i]],
        cities=[ds._city[i]],
        poses=ds._pose[i : i + 1],
        tile=ds.sd_tile,
        clip=False,
    )
    return st, block["sd"][i % ds.shard]


def test_mask_zeroes_whole_cells_of_the_stored_tile_and_cuts_the_polylines_there(bev_stores):
    """P-MapNet's patch masking of the tile: the stored tile, its masked cells zeroed, bit for bit."""
    from sdprep.sdprior.draw import mask_tiles, needs_polylines

    store = bev_stores["mini_train"]
    ds = StoreDataset(store, vectors=True, sd_corruption="mask:2")
    m, (h, w) = ds.margin, ds.hw
    cleared = 0
    for k in range(len(ds)):
        st, stored = _stages(ds, k, "mask:2")
        grid = st.edits.masks[0]
        assert grid is not None and st.lines_changed[0] == False  # noqa: E712  (no line drawn again)
        expect = stored[None].copy()
        mask_tiles(expect, [grid], ds.sd_tile)
        item = ds[k]
        assert item["sd"].numpy().tobytes() == expect[0][:, m : m + h, m : m + w].tobytes()
        cleared += int(stored.sum() - expect.sum())
        # no polyline piece inside a masked cell (piece midpoints, as the cut assigns them)
        xy = [t.numpy().astype(np.float64) for t in item["sd_polylines"]]
        for line in xy:
            mid = 0.5 * (line[1:] + line[:-1])
            col = np.searchsorted(grid.xs_m, mid[:, 0], side="right") - 1
            row = np.searchsorted(grid.ys_m, mid[:, 1], side="right") - 1
            inside = (col >= 0) & (col < grid.grid) & (row >= 0) & (row < grid.grid)
            assert not grid.masked[row[inside], col[inside]].any()
    assert cleared > 0  # the masks did clear lit pixels
    plain = StoreDataset(store, sd_corruption="mask:2,pose:1")  # no polylines read: the same tiles
    assert not needs_polylines(plain.corruption, plain.manifest.sd_channels, False)
    both = StoreDataset(store, vectors=True, sd_corruption="mask:2,pose:1")
    positions = list(range(len(plain)))
    assert plain.batch(positions)["sd"].numpy().tobytes() == both.batch(positions)["sd"].numpy().tobytes()


def test_pose_moves_the_stored_tile_as_the_sd_noise_does_and_composes_with_it(bev_stores):
    """``pose`` is the SD noise's move of the tile (one resampling, with the noise's when both apply)."""
    from test_vectors_dataset import draw, mean_distance_px

    from sdprep.bev.noise import SdNoise
    from sdprep.sdprior.corrupt import then_shift
    from sdprep.sdprior.draw import perturb_sd

    store = bev_stores["mini_train"]
    posed = StoreDataset(store, vectors=True, sd_corruption="pose:3")
    both = StoreDataset(store, vectors=True, sd_corruption="pose:3", noise=SdNoise(seed=5))
    t = posed.tile
    for k in range(0, len(posed), 2):
        st, stored = _stages(posed, k, "pose:3")
        shift = tuple(st.edits.shifts[0].tolist())
        assert st.edits.posed[0] and np.hypot(*shift[:2]) > 0
        item = posed[k]
        expect = perturb_sd(stored, posed.margin, posed.res, shift, posed.hw, posed.ego_px)
        assert item["sd"].numpy().tobytes() == expect.tobytes()
        noise = both.noise.draw(both.indices[k], 0)
        item2 = both[k]
        expect2 = perturb_sd(stored, both.margin, both.res, then_shift(shift, noise), both.hw, both.ego_px)
        assert item2["sd"].numpy().tobytes() == expect2.tobytes()
        for it in (item, item2):  # the polylines, moved exactly, lie on the moved tile
            sd, drawn = it["sd"].numpy().max(axis=0), draw(it["sd_polylines"], t)
            assert mean_distance_px(sd, drawn) < 0.5 and mean_distance_px(drawn, sd) < 0.5


def test_a_deletion_that_drew_none_of_a_samples_ways_keeps_its_stored_tile(bev_stores):
    """Not drawn again: the stored tile, not the redraw of the stored polylines (IoU 0.99 to it)."""
    store = bev_stores["mini_train"]
    clean = StoreDataset(store, vectors=True)
    bad = StoreDataset(store, vectors=True, sd_corruption="delete:2.5")
    kept = deleted = 0
    for k in range(len(clean)):
        a, b = clean[k], bad[k]
        if len(b["sd_polylines"]) == len(a["sd_polylines"]):
            assert b["sd"].numpy().tobytes() == a["sd"].numpy().tobytes()
            assert all(torch.equal(x, y) for x, y in zip(a["sd_polylines"], b["sd_polylines"], strict=True))
            kept += 1
        else:
            deleted += 1
    assert kept > 0 and deleted > 0


@pytest.mark.parametrize("spec", ["offset:3", "outdated:2,mask:2", "suite:3,mix,seed=5", "warp:2,pose:3"])
def test_a_batch_drawn_into_the_kept_buffer_with_the_band_skipped_is_the_full_drawing(
    bev_stores, monkeypatch, spec
):
    """The Dataset draws into one kept buffer and skips the lines of the margin it crops away: its
    tiles are those of a fresh, whole drawing, and a batch is not changed by the next one drawn."""
    import sdprep.bev.dataset as dataset_module

    store = bev_stores["mini_train"]
    ds = StoreDataset(store, sd_corruption=spec)
    assert ds.margin > 0
    halves = [list(range(0, len(ds) // 2)), list(range(len(ds) // 2, len(ds)))]
    fast = [ds.batch(p, epoch=1) for p in halves]
    first = fast[0]["sd"].numpy().copy()
    ds.batch(halves[1], epoch=2)  # drawn into the same buffer
    assert fast[0]["sd"].numpy().tobytes() == first.tobytes()
    whole = dataset_module.corrupt_and_draw

    def fresh(*args, **kwargs):
        return whole(*args, **{**kwargs, "out": None, "inner_px": 0})

    monkeypatch.setattr(dataset_module, "corrupt_and_draw", fresh)
    slow = [ds.batch(p, epoch=1) for p in halves]
    for a, b in zip(fast, slow, strict=True):
        assert a["sd"].numpy().tobytes() == b["sd"].numpy().tobytes()
