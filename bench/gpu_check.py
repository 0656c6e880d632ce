"""One-command GPU check (make gpu-check): train, DDP, evaluate and inference speed on CUDA, in minutes.

On a machine with CUDA: a generated world rasterized with the defaults (camera cache on); one minute
of ``sdprep train --device cuda`` (AMP: autocast + GradScaler, sdprep.bev.train); a few steps under
``torchrun --nproc_per_node <all GPUs>`` (NCCL); ``sdprep evaluate`` of the trained checkpoint;
then each model variant's inference latency / FPS at the paper's settings (six 128 x 352 images,
400 x 96 output at 1 m, batch 1, fp32) with its peak GPU memory. Writes one JSON (``--out``) and
exits 1 on any failure. Without CUDA it says so in one line and exits 0. ``--device cpu`` runs the
same steps at tiny sizes (the test suite runs it so the script cannot rot). docs/model.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Sizes:
    """How big each step runs: the CUDA check's sizes or the CPU smoke test's."""

    keyframes: int  # per scene (8 train + 2 val scenes)
    image_width_px: int
    train_minutes: float
    train_epochs: int
    width: int  # model width (64: the paper's)
    latency_iters: int
    warmup_iters: int
    nproc: int


def sizes_for(device: str) -> Sizes:
    """The CUDA check at full model width, or tiny sizes on CPU."""
    if device == "cuda":
        import torch

        return Sizes(12, 1600, 1.0, 10_000, 64, 50, 10, max(1, torch.cuda.device_count()))
    return Sizes(2, 160, 0.05, 1, 8, 1, 0, 1)


def _sdprep() -> list[str]:
    """The ``sdprep`` entry point of this interpreter's environment."""
    exe = shutil.which("sdprep", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "sdprep_cli.main"]


def _run(name: str, cmd: list[str], timeout_s: float, env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run one step: its command, exit code, seconds and the tail of its output."""
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
        rc, text = proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as exc:
        rc, text = 124, f"{name}: timed out after {timeout_s:.0f} s; {exc.stdout or ''}"
    seconds = time.perf_counter() - t
    print(f"{name}: exit {rc} in {seconds:.0f} s", flush=True)
    return {"command": cmd, "rc": rc, "seconds": round(seconds, 1), "output_tail": text[-3000:]}


def _train_args(store: Path, out: Path, device: str, sizes: Sizes, epochs: int, workers: int) -> list[str]:
    return [
        "train",
        "--store",
        str(store),
        "--model",
        "concat",
        "--device",
        device,
        "--width",
        str(sizes.width),
        "--epochs",
        str(epochs),
        "--batch-size",
        "4",
        "--workers",
        str(workers),
        "--out",
        str(out),
    ]


def pipeline_steps(work: Path, device: str, sizes: Sizes) -> dict[str, Any]:
    """World -> stores -> train (timed) -> torchrun train (a few steps) -> evaluate."""
    from sdprep.synthetic import WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare

    t = time.perf_counter()
    cfg = WorldConfig(keyframes_per_scene=sizes.keyframes, image_width_px=sizes.image_width_px)
    _, prepared = build_and_prepare(cfg, work / "world", ("mini_train", "mini_val"), shard_size=8)
    train, val = prepared.stores["mini_train"], prepared.stores["mini_val"]
    steps: dict[str, Any] = {"prepare": {"rc": 0, "seconds": round(time.perf_counter() - t, 1)}}
    workers = 2 if device == "cuda" else 0
    args = _train_args(train, work / "run", device, sizes, sizes.train_epochs, workers)
    steps["train"] = _run(
        "train",
        [*_sdprep(), *args, "--max-minutes", str(sizes.train_minutes)],
        60 * sizes.train_minutes + 120,
    )
    ddp = _train_args(train, work / "ddp", device, sizes, 1, workers)
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    steps["ddp"] = _run(
        f"torchrun x{sizes.nproc}", [*torchrun, "--nproc_per_node", str(sizes.nproc), *_sdprep(), *ddp], 180
    )
    ckpt, table = work / "run" / "checkpoint.pt", work / "evaluate.json"
    steps["evaluate"] = _run(
        "evaluate",
        [*_sdprep(), "evaluate", "--store", str(val), "--checkpoint", str(ckpt), "--out", str(table)],
        120,
    )
    if table.is_file():
        steps["evaluate"]["result"] = json.loads(table.read_text())
    steps["latency_store"] = str(val)
    return steps


def latency(store: Path, device: str, sizes: Sizes) -> dict[str, Any]:
    """Per variant: ms per forward pass (batch 1, fp32), FPS, parameters, peak GPU memory (MiB)."""
    import torch

    from sdprep.bev.config import VARIANTS
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.model import BlosBev
    from sdprep.bev.train import model_config_for

    ds = StoreDataset(store, cameras=True)
    batch = {k: v.to(device) for k, v in ds.batch([0]).items()}
    out: dict[str, Any] = {}
    for variant in VARIANTS:
        model = BlosBev(model_config_for(ds, variant, sizes.width)).to(device).eval()
        if device == "cuda":
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats()
        with torch.inference_mode():
            for _ in range(sizes.warmup_iters):
                model(batch)
            _sync(device)
            t = time.perf_counter()
            for _ in range(sizes.latency_iters):
                model(batch)
            _sync(device)
        ms = (time.perf_counter() - t) / sizes.latency_iters * 1e3
        peak = torch.cuda.max_memory_allocated() / 2**20 if device == "cuda" else None
        out[variant] = {
            "ms": round(ms, 2),
            "fps": round(1e3 / ms, 1),
            "params": sum(p.numel() for p in model.parameters()),
            "peak_gpu_mib": None if peak is None else round(peak, 1),
        }
        print(f"{variant}: {ms:.1f} ms, {1e3 / ms:.1f} FPS", flush=True)
    return out


def _sync(device: str) -> None:
    import torch

    if device == "cuda":
        torch.cuda.synchronize()


def check(device: str, out: Path, work: Path) -> bool:
    """Every step on ``device``; writes the report to ``out``; whether all passed."""
    import torch

    sizes = sizes_for(device)
    report: dict[str, Any] = {
        "device": torch.cuda.get_device_name(0) if device == "cuda" else "cpu",
        "gpus": torch.cuda.device_count() if device == "cuda" else 0,
        "torch": torch.__version__,
        "sizes": sizes.__dict__,
    }
    ok = False
    try:
        steps = pipeline_steps(work, device, sizes)
        report["steps"] = steps
        report["latency"] = latency(Path(steps.pop("latency_store")), device, sizes)
        ok = all(s["rc"] == 0 for s in steps.values())
    except Exception as exc:  # noqa: BLE001 - any failure goes into the report and the exit code
        report["error"] = f"{type(exc).__name__}: {exc}"
    report["ok"] = ok
    out.write_text(json.dumps(report, indent=1))
    print(f"gpu check {'passed' if ok else 'FAILED'}: {out}")
    return ok


def main() -> int:
    """CLI: the check, or one line and exit 0 where CUDA is absent."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", choices=("cuda", "cpu"), default="cuda")
    ap.add_argument("--out", type=Path, default=Path("gpu_check.json"), help="the JSON report")
    ap.add_argument("--workdir", type=Path, default=None, help="keep the world and runs here")
    args = ap.parse_args()
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            print("gpu check skipped: no CUDA device here (torch.cuda.is_available() is False)")
            return 0
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        return 0 if check(args.device, args.out, args.workdir) else 1
    with tempfile.TemporaryDirectory() as tmp:
        return 0 if check(args.device, args.out, Path(tmp)) else 1


if __name__ == "__main__":
    sys.exit(main())
