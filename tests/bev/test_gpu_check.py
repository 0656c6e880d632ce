"""bench/gpu_check.py's CPU path (tiny sizes), so the GPU check cannot rot where no GPU is lent."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import torch

from sdprep.bev.config import VARIANTS

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "gpu_check.py"


def test_cpu_path_runs_every_step_and_writes_the_report(tmp_path):
    out = tmp_path / "report.json"
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--device", "cpu", "--out", str(out), "--workdir", str(tmp_path / "w")],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["ok"] is True and report["device"] == "cpu"
    assert set(report["steps"]) == {"prepare", "train", "ddp", "evaluate"}
    assert all(step["rc"] == 0 for step in report["steps"].values())
    assert (tmp_path / "w" / "run" / "checkpoint.pt").is_file() and (tmp_path / "w" / "ddp").is_dir()
    assert report["steps"]["evaluate"]["result"]["variant"] == "concat"
    assert set(report["latency"]) == set(VARIANTS)
    for row in report["latency"].values():
        assert row["ms"] > 0 and row["fps"] > 0 and row["params"] > 0 and row["peak_gpu_mib"] is None


def test_without_cuda_it_says_so_in_one_line_and_exits_0(tmp_path):
    if torch.cuda.is_available():
        return  # a CUDA machine runs the real check instead (make gpu-check)
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(tmp_path / "r.json")], capture_output=True, text=True
    )
    assert run.returncode == 0 and run.stdout.strip().count("\n") == 0
    assert "no CUDA device" in run.stdout and not (tmp_path / "r.json").exists()
