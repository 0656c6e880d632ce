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
