"""bench/gpu_check.py: its CPU path (tiny sizes) everywhere, so it cannot rot; the real check on CUDA."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from sdprep.bev.config import RECIPES, VARIANTS, TrainConfig
from sdprep.bev.dataset import StoreDataset
from sdprep.bev.train import TrainStep, train

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)
SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "gpu_check.py"
NO_CUDA = "no CUDA device here: the GPU check (make gpu-check) did not run; the CPU path below did"


def _check(tmp_path: Path, *args: str, timeout: int) -> dict:
    out = tmp_path / "report.json"
    run = subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--out", str(out), "--workdir", str(tmp_path / "w")],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    return json.loads(out.read_text())


def _assert_every_step(report: dict, tmp_path: Path) -> None:
    assert report["ok"] is True, report.get("error")
    assert set(report["steps"]) == {"prepare", "train", "ddp", "evaluate", "evaluate_ddp"}
    assert all(step["rc"] == 0 for step in report["steps"].values())
    assert (tmp_path / "w" / "run" / "checkpoint.pt").is_file() and (tmp_path / "w" / "ddp").is_dir()
    assert report["steps"]["evaluate"]["result"]["variant"] == "concat"
    assert report["steps"]["train"]["samples_per_s"] > 0
    assert len(report["steps"]["ddp"]["samples_per_rank"]) == report["sizes"]["nproc"]
    assert set(report["latency"]) == set(VARIANTS)
    assert report["latency"]["concat"]["paper_v100_fps"] == 12.8
    assert report["train_throughput"]["samples_per_s"] > 0


def test_cpu_path_runs_every_step_and_writes_the_report(tmp_path):
    report = _check(tmp_path, "--device", "cpu", timeout=600)  # ~2 min of CPU; a loaded machine takes longer
    assert report["device"] == "cpu" and report["sizes"]["image_trunk"] == "small"
    _assert_every_step(report, tmp_path)
    # one process: the torchrun evaluation is the one-process one, to the pixel
    assert report["steps"]["evaluate_ddp"]["pixels_differing_from_one_process"] == 0
    for row in report["latency"].values():
        assert row["ms"] > 0 and row["fps"] > 0 and row["params"] > 0 and row["peak_gpu_mib"] is None


@pytest.mark.skipif(not torch.cuda.is_available(), reason=NO_CUDA)
def test_the_gpu_check_on_cuda(tmp_path):
    """The paper's model on every GPU of this machine (--quick: a few minutes, less than make gpu-check)."""
    report = _check(tmp_path, "--device", "cuda", "--quick", timeout=900)
    assert report["gpus"] == torch.cuda.device_count() >= 1
    assert report["sizes"]["image_trunk"] == "efficientnet-b0" and report["sizes"]["width"] == 64
    _assert_every_step(report, tmp_path)
    assert sum(report["steps"]["ddp"]["samples_per_rank"]) > 0
    for row in report["latency"].values():
        assert row["fps"] > 0 and row["peak_gpu_mib"] > 0
    assert report["train_throughput"]["peak_gpu_mib"] > 0


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is here: the check runs instead of its skip line")
def test_without_cuda_it_says_so_in_one_line_and_exits_0(tmp_path):
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(tmp_path / "r.json")], capture_output=True, text=True
    )
    assert run.returncode == 0 and run.stdout.strip().count("\n") == 0
    assert "no CUDA device" in run.stdout and not (tmp_path / "r.json").exists()


def _gpu_check_module(monkeypatch):
    """bench/gpu_check.py imported as a module (registered, as its dataclasses need)."""
    spec = importlib.util.spec_from_file_location("gpu_check", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "gpu_check", module)
    spec.loader.exec_module(module)
    return module


def test_the_throughput_is_timed_on_the_librarys_training_step(bev_stores, tmp_path, monkeypatch):
    """The GPU check's step is train()'s TrainStep with the paper recipe's optimizer, lr, wd and clip."""
    gpu_check = _gpu_check_module(monkeypatch)
    ds = StoreDataset(bev_stores["mini_train"], cameras=True)
    step = gpu_check.paper_step(ds, tmp_path, "cpu", gpu_check.sizes_for("cpu"))
    paper = RECIPES["paper"]
    assert type(step) is TrainStep and paper["optimizer"] == "adam" and type(step.opt) is torch.optim.Adam
    group = step.opt.param_groups[0]
    assert (group["lr"], group["weight_decay"]) == (paper["lr"], paper["weight_decay"]) == (1e-3, 1e-7)
    assert step.max_grad_norm == paper["max_grad_norm"] == 5.0
    # the clipping runs: after a step on a batch, the gradients' norm is at most the recipe's
    step(ds.batch([0, 1]))
    norm = torch.linalg.vector_norm(
        torch.stack([p.grad.norm() for p in step.model.parameters() if p.grad is not None])
    )
    assert float(norm) <= 5.0 + 1e-4
    # and train() runs this very step for every batch
    calls = []
    original = TrainStep.__call__
    monkeypatch.setattr(TrainStep, "__call__", lambda self, batch: calls.append(1) or original(self, batch))
    cfg = TrainConfig.from_recipe(
        "paper",
        ds.store,
        tmp_path / "run",
        variant="sd_only",
        width=4,
        image_trunk="small",
        steps=2,
        workers=0,
    )
    train(cfg, log=lambda s: None)
    assert len(calls) == 2
    # the throughput the check reports is timed on it: one warm-up step and one timed at the CPU sizes
    report = gpu_check.train_throughput(Path(ds.store), "cpu", gpu_check.sizes_for("cpu"))
    assert len(calls) == 2 + 1 + report["steps"] and report["steps"] >= 1
