"""bench/gpu_check.py: its CPU path (tiny sizes) everywhere, so it cannot rot; the real check on CUDA."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from sdprep.bev.config import VARIANTS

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
