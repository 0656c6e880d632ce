"""The multi-GPU commands of docs/model.md, run as written on two gloo ranks (CPU), evaluate included.

The commands are read from the docs page, so a change to them that stops them working fails here. Only
what a CPU run must change is changed: 2 processes instead of 8, `--device cpu`, the suite's stores, a
small fast model (`--model sd_only --width 8`), `--workers 0`.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from sdprep.bev.evaluate import evaluate  # noqa: E402
from sdprep.bev.train import LOG_NAME  # noqa: E402
from sdprep.store import open_store  # noqa: E402

DOCS = Path(__file__).resolve().parents[2] / "docs" / "model.md"
BIN = Path(sys.executable).parent


def documented(prefix: str) -> list[str]:
    """The command of docs/model.md that starts with ``prefix`` (continuation lines joined), as argv."""
    text = DOCS.read_text().replace("\\\n", " ")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip().startswith(prefix)]
    assert len(lines) == 1, f"docs/model.md should show one command starting {prefix!r}, found {len(lines)}"
    return shlex.split(re.sub(r"\s+#.*$", "", lines[0]))


def for_cpu(argv: list[str], values: dict[str, str], extra: list[str]) -> list[str]:
    """``argv`` with 2 ranks instead of 8 and the given option values replaced (each must be there)."""
    out = list(argv)
    values = {"--nproc_per_node": "2", **values}
    for option, value in values.items():
        assert option in out, f"the documented command has no {option}"
        out[out.index(option) + 1] = value
    assert out[0] == "torchrun"
    return [str(BIN / "torchrun"), *out[1:], *extra]


def run(argv: list[str]) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return done


@pytest.fixture(scope="module")
def ddp_run(bev_stores, tmp_path_factory):
    """The documented eight-GPU training command, on two gloo ranks."""
    out = tmp_path_factory.mktemp("ddp") / "run"
    argv = for_cpu(
        documented("torchrun --standalone --nproc_per_node 8 -m sdprep_cli train"),
        {
            "--store": str(bev_stores["mini_train"]),
            "--val-store": str(bev_stores["mini_val"]),
            "--device": "cpu",
            "--model": "sd_only",
            "--workers": "0",
            "--out": str(out),
        },
        ["--width", "8", "--epochs", "2"],
    )
    return out, run(argv)


def test_the_documented_multi_gpu_command_trains_on_two_ranks(ddp_run, bev_stores):
    out, done = ddp_run
    _, manifest = open_store(bev_stores["mini_train"])
    log = [json.loads(ln) for ln in (out / LOG_NAME).read_text().splitlines()]
    assert [r["epoch"] for r in log] == [0, 1]  # rank 0 alone writes: one line per epoch
    for entry in log:
        shares = entry["samples_per_rank"]
        # both ranks trained, on disjoint shares that together are the store (18 samples in 5 shards
        # of 4: rank 0 takes shards 0, 2, 4 = 10 samples, rank 1 shards 1, 3 = 8)
        assert shares == [10, 8] and sum(shares) == manifest.n_samples
        assert entry["world_size"] == 2 and entry["global_batch"] == 8 and "val" in entry
    assert (out / "checkpoint.pt").is_file()
    assert done.stdout.count("wrote ") == 1 and done.stdout.count("epoch 1: loss") == 1
    # the start line states world size, per-rank and global batch, lr and workers per rank
    start = [ln for ln in done.stdout.splitlines() if ln.startswith("world size 2")]
    assert len(start) == 1, done.stdout
    assert "--batch-size 4 per rank = global batch 8" in start[0]
    assert "not scaled" in start[0] and "--workers 0 per rank" in start[0]
    assert "samples per rank [10, 8] of 18" in start[0]


def test_evaluate_under_torchrun_sums_the_ranks_counts(ddp_run, bev_stores, tmp_path):
    """The documented torchrun evaluate on two ranks: the counts equal one process's, to the pixel."""
    out, _ = ddp_run
    ckpt, table = out / "checkpoint.pt", tmp_path / "eval.json"
    argv = for_cpu(
        documented("torchrun --standalone --nproc_per_node 8 -m sdprep_cli evaluate"),
        {
            "--store": str(bev_stores["mini_val"]),
            "--checkpoint": str(ckpt),
            "--device": "cpu",
            "--workers": "0",
            "--out": str(table),
        },
        [],
    )
    done = run(argv)
    ranked = json.loads(table.read_text())
    batch = int(argv[argv.index("--batch-size") + 1])
    one = evaluate(bev_stores["mini_val"], ckpt, batch_size=batch)
    assert ranked["world_size"] == 2 and one["world_size"] == 1
    assert ranked["counts"] == one["counts"] and ranked["iou"] == one["iou"]
    assert ranked["n_samples"] == one["n_samples"] == 6
    assert sum(c["all"]["union"] for c in one["counts"].values()) > 0
    assert done.stdout.count("road_segment") == 1  # rank 0 alone prints the table


def test_python_m_sdprep_cli_is_the_sdprep_command():
    done = subprocess.run(
        [sys.executable, "-m", "sdprep_cli", "evaluate", "--help"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and "--merge" in done.stdout and "Usage: sdprep evaluate" in done.stdout
