"""sdprep evaluate: pixel counts beside the IoU, parts of a store (--samples), and merging them exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402
from sdprep_cli.main import cli  # noqa: E402

from sdprep.bev.config import (  # noqa: E402
    VARIANTS,  # noqa: E402
    TrainConfig,  # noqa: E402
)
from sdprep.bev.evaluate import SampleRange, evaluate, merge_evaluations  # noqa: E402
from sdprep.bev.train import train  # noqa: E402
from sdprep.errors import ConfigError  # noqa: E402
from sdprep.schema import load_schema, validate  # noqa: E402
from sdprep.store import open_store  # noqa: E402


@pytest.fixture(scope="module")
def checkpoint(bev_stores, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "run"
    cfg = TrainConfig(
        store=bev_stores["mini_train"], out=out, variant="sd_only", epochs=2, width=8, workers=0, lr=3e-3
    )
    train(cfg, log=lambda s: None)
    return out / "checkpoint.pt"


def test_counts_are_the_pixels_of_the_predictions(bev_stores, checkpoint):
    """The counts recomputed here from the model's logits and the store's GT, by numpy, band by band."""
    from sdprep.bev.checkpoint import load_checkpoint
    from sdprep.bev.dataset import StoreDataset

    store = bev_stores["mini_val"]
    doc = evaluate(store, checkpoint, batch_size=1)
    validate("evaluate", doc)
    model = load_checkpoint(checkpoint).eval()
    ds = StoreDataset(store)
    root, manifest = open_store(store)
    x = np.abs(ds.tile.column_centres_x_m())
    with torch.no_grad():
        pred = np.concatenate([(model(ds.batch([i])) > 0).numpy() for i in range(len(ds))])
    truth = np.asarray(root["gt"][:]).astype(bool)
    for c, cls in enumerate(manifest.gt_channels):
        for band, (lo, hi) in zip(
            ["0-50m", "50-100m", "100-150m", "150-200m"],
            [(0, 50), (50, 100), (100, 150), (150, 200)],
            strict=True,
        ):
            cols = (x >= lo) & (x < hi)
            p, t = pred[:, c][..., cols], truth[:, c][..., cols]
            got = doc["counts"][cls][band]
            assert got == {"intersection": int((p & t).sum()), "union": int((p | t).sum())}
        union = doc["counts"][cls]["all"]["union"]
        assert union == int((pred[:, c] | truth[:, c]).sum())
        assert doc["iou"][cls]["all"] == (
            doc["counts"][cls]["all"]["intersection"] / union if union else None
        )
    assert doc["n_samples"] == manifest.n_samples and doc["parts"] == [
        {"store": str(store), "samples": [0, 6]}
    ]


def test_the_merged_halves_equal_the_whole_exactly(bev_stores, checkpoint, tmp_path):
    store = bev_stores["mini_val"]  # 6 samples in shards of 4: the halves cut a shard
    whole = evaluate(store, checkpoint, batch_size=1)
    a = evaluate(store, checkpoint, batch_size=1, samples=SampleRange.parse(":3"), out=tmp_path / "a.json")
    b = evaluate(store, checkpoint, batch_size=1, samples=SampleRange.parse("3:"), out=tmp_path / "b.json")
    assert a["counts"] != whole["counts"] != b["counts"]  # each half is a part, not the whole
    merged = merge_evaluations([b, a])
    assert merged["counts"] == whole["counts"]  # integers: exact equality
    assert merged["iou"] == whole["iou"]
    assert merged["n_samples"] == 6 and [p["samples"] for p in merged["parts"]] == [[0, 3], [3, 6]]
    assert merged["store"] == str(store)
    # the same through the CLI, from the files
    run = CliRunner().invoke(
        cli,
        [
            "evaluate",
            "--merge",
            str(tmp_path / "a.json"),
            str(tmp_path / "b.json"),
            "--out",
            str(tmp_path / "m.json"),
        ],
    )
    assert run.exit_code == 0, run.output
    assert "2 evaluations merged, 6 samples" in run.output and "road_segment" in run.output
    from_files = json.loads((tmp_path / "m.json").read_text())
    assert from_files["counts"] == whole["counts"] and from_files["iou"] == whole["iou"]
    validate("evaluate", from_files)


def test_merge_refuses_what_does_not_add_up(bev_stores, checkpoint, tmp_path):
    store = bev_stores["mini_val"]
    a = evaluate(store, checkpoint, samples=SampleRange(0, 4))
    overlapping = evaluate(store, checkpoint, samples=SampleRange(3, 6))
    with pytest.raises(ConfigError, match="both hold samples 3:4"):
        merge_evaluations([a, overlapping], ["a.json", "b.json"])
    noisy = evaluate(store, checkpoint, samples=SampleRange(4, 6), noise=True)
    with pytest.raises(ConfigError, match="noise differs"):
        merge_evaluations([a, noisy], ["a.json", "n.json"])
    other = {**evaluate(store, checkpoint, samples=SampleRange(4, 6)), "checkpoint_sha256": "0" * 64}
    with pytest.raises(ConfigError, match="checkpoint_sha256 differs"):
        merge_evaluations([a, other])
    # through the CLI: one line, exit 2
    (tmp_path / "a.json").write_text(json.dumps(a))
    (tmp_path / "b.json").write_text(json.dumps(overlapping))
    run = CliRunner().invoke(cli, ["evaluate", "--merge", str(tmp_path / "a.json"), str(tmp_path / "b.json")])
    assert run.exit_code == 2 and run.output.count("\n") == 1 and "disjoint" in run.output
    (tmp_path / "bad.json").write_text(json.dumps({**a, "counts": {"lane": {}}}))
    run = CliRunner().invoke(
        cli, ["evaluate", "--merge", str(tmp_path / "a.json"), str(tmp_path / "bad.json")]
    )
    assert run.exit_code == 2 and "bad.json does not match evaluate.schema.json" in run.output


def test_samples_and_evaluate_options(bev_stores, checkpoint, tmp_path):
    store = str(bev_stores["mini_val"])
    base = ["evaluate", "--store", store, "--checkpoint", str(checkpoint)]
    run = CliRunner().invoke(
        cli,
        [
            *base,
            "--samples",
            "2:5",
            "--batch-size",
            "2",
            "--workers",
            "1",
            "--device",
            "cpu",
            "--out",
            str(tmp_path / "e.json"),
        ],
    )
    assert run.exit_code == 0, run.output
    assert f"on {store} samples 2:5" in run.output
    doc = json.loads((tmp_path / "e.json").read_text())
    assert doc["parts"][0]["samples"] == [2, 5] and doc["n_samples"] == 3
    assert doc["counts"] == evaluate(store, checkpoint, samples=SampleRange(2, 5))["counts"]
    for bad, says in [
        ("0:7", "has samples 0:6"),
        ("4:4", "non-empty"),
        ("a:b", "use START:STOP"),
        ("3", "START:STOP"),
    ]:
        run = CliRunner().invoke(cli, [*base, "--samples", bad])
        assert run.exit_code == 2 and says in run.output and run.output.count("\n") == 1, (bad, run.output)
    run = CliRunner().invoke(cli, ["evaluate", "--store", store])
    assert run.exit_code == 2 and "needs --store and --checkpoint" in run.output
    run = CliRunner().invoke(cli, [*base, "--merge", str(tmp_path / "e.json")])
    assert run.exit_code == 2 and "JSONs only" in run.output


def test_the_schema_knows_every_variant_and_the_cli_takes_the_librarys_defaults():
    from sdprep_cli.evaluate import evaluate as command

    from sdprep.bev.config import EvalOptions

    assert load_schema("evaluate")["properties"]["variant"]["enum"] == list(VARIANTS)
    params = {p.name: p for p in command.params}
    for name in ("batch_size", "workers", "device"):
        assert params[name].default == getattr(EvalOptions, name)
    with pytest.raises(ConfigError, match="--batch-size must be >= 1"):
        EvalOptions(batch_size=0)
