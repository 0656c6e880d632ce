"""One-command GPU check (make gpu-check) of the paper's model: train, torchrun, evaluate, speed.

On a machine with CUDA, with the paper's model (EfficientNet-B0 image trunk, ``--width 64``): a
generated world (its OSM extract aligned without ``--refine``: the check times the model, not the
alignment) rasterized with the defaults (camera cache on); one minute of ``sdprep train --device
cuda`` (AMP: autocast + GradScaler); one epoch under ``torchrun --nproc_per_node <every GPU> -m
sdprep_cli train`` (NCCL); ``sdprep evaluate`` of the checkpoint in one process and under torchrun
(the ranks' summed counts against the one process's); AMP training samples/s of ``concat`` for a
minute in this process (the library's own training step, :class:`sdprep.bev.train.TrainStep`, of the
paper's recipe: Adam, its lr, weight decay and gradient clipping, batch 4; peak memory); and each
variant's inference latency / FPS by the paper's protocol (batch 1, forward only, fp32, after
warm-up, CUDA-synchronised; six 128 x 352 images, 400 x 96 output at 1 m) with its peak GPU memory,
beside the paper's V100 figures. Writes one JSON (``--out``) and exits 1 on any failure. Without
CUDA it says so in one line and exits 0.
``--device cpu`` runs the same steps at tiny sizes with the small trunk (the test suite runs it so the
script cannot rot); ``--quick`` shortens the CUDA check to a few minutes (the suite's CUDA test).
docs/model.md ("GPU check").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sdprep.bev.config import ImageTrunkName, Variant

# The paper's single-V100 inference speeds (BLOS-BEV, Wu et al., its speed table): LSS and the
# concat fusion, batch 1.
PAPER_V100_FPS = {"lss": 14.3, "concat": 12.8}
PAPER_TRUNK: ImageTrunkName = "efficientnet-b0"
TRAIN_BATCH = 4  # LSS's batch, the paper's recipe


@dataclass(frozen=True)
class Sizes:
    """How big each step runs: the CUDA check's sizes (full or quick) or the CPU smoke test's."""

    keyframes: int  # per scene (8 train + 2 val scenes)
    image_width_px: int
    train_minutes: float
    train_epochs: int  # the one-process run stops at train_minutes or after these epochs
    width: int  # model width (64: the paper's)
    image_trunk: ImageTrunkName  # efficientnet-b0: the paper's; small: the CPU test trunk
    latency_iters: int
    warmup_iters: int
    throughput_s: float  # seconds of timed AMP training steps (after warm-up)
    nproc: int
    ddp_minutes: float | None = None  # cap of the torchrun epoch (None: the whole epoch)


def sizes_for(device: str, quick: bool = False) -> Sizes:
    """The CUDA check at the paper's model (``quick``: shorter), or tiny sizes on CPU."""
    if device == "cuda":
        import torch

        gpus = max(1, torch.cuda.device_count())
        if quick:
            return Sizes(4, 1600, 0.25, 10_000, 64, PAPER_TRUNK, 10, 3, 10.0, gpus)
        return Sizes(12, 1600, 1.0, 10_000, 64, PAPER_TRUNK, 50, 10, 60.0, gpus)
    return Sizes(2, 160, 0.05, 1, 8, "small", 1, 0, 0.0, 1, ddp_minutes=0.05)


def _bin(name: str) -> str:
    """A console script of this interpreter's environment (torchrun, sdprep)."""
    return str(Path(sys.executable).parent / name)


def _run(name: str, cmd: list[str], timeout_s: float) -> dict[str, Any]:
    """Run one step: its command, exit code, seconds and the tail of its output."""
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        rc, text = proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as exc:
        # on POSIX the partial output comes back as bytes even with text=True
        partial = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else exc.stdout or ""
        rc, text = 124, f"{name}: timed out after {timeout_s:.0f} s; {partial}"
    seconds = time.perf_counter() - t
    print(f"{name}: exit {rc} in {seconds:.0f} s", flush=True)
    return {"command": cmd, "rc": rc, "seconds": round(seconds, 1), "output_tail": text[-3000:]}


def _train_args(store: Path, out: Path, device: str, sizes: Sizes, epochs: int, workers: int) -> list[str]:
    return [
        *("train", "--store", str(store), "--model", "concat", "--device", device),
        *("--image-trunk", sizes.image_trunk, "--width", str(sizes.width), "--epochs", str(epochs)),
        *("--batch-size", str(TRAIN_BATCH), "--workers", str(workers), "--out", str(out)),
    ]


def _log_rate(out: Path) -> dict[str, Any]:
    """Samples per rank and end-to-end samples/s (data loading included) of a run's log.jsonl."""
    log = out / "log.jsonl"
    if not log.is_file():
        return {}
    entries = [json.loads(ln) for ln in log.read_text().splitlines()]
    total = sum(sum(e["samples_per_rank"]) for e in entries)
    return {
        "epochs": len(entries),
        "samples_per_rank": entries[-1]["samples_per_rank"],
        "samples_per_s": round(total / max(entries[-1]["seconds"], 1e-9), 2),
    }


def pipeline_steps(work: Path, device: str, sizes: Sizes) -> dict[str, Any]:
    """World -> stores -> train (timed) -> torchrun train (an epoch) -> evaluate (one process, torchrun)."""
    from sdprep.synthetic import WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare

    t = time.perf_counter()
    cfg = WorldConfig(keyframes_per_scene=sizes.keyframes, image_width_px=sizes.image_width_px)
    # without --refine: the model's inputs have the same sizes, and the check is the model's
    stores = ("mini_train", "mini_val")
    _, prepared = build_and_prepare(cfg, work / "world", stores, shard_size=8, refine=False)
    train, val = prepared.stores["mini_train"], prepared.stores["mini_val"]
    steps: dict[str, Any] = {"prepare": {"rc": 0, "seconds": round(time.perf_counter() - t, 1)}}
    workers = 4 if device == "cuda" else 0
    args = _train_args(train, work / "run", device, sizes, sizes.train_epochs, workers)
    steps["train"] = _run(
        "train (1 process)",
        [_bin("sdprep"), *args, "--max-minutes", str(sizes.train_minutes)],
        60 * sizes.train_minutes + 180,
    )
    steps["train"].update(_log_rate(work / "run"))
    torchrun = [_bin("torchrun"), "--standalone", "--nproc_per_node", str(sizes.nproc), "-m", "sdprep_cli"]
    ddp = _train_args(train, work / "ddp", device, sizes, 1, workers)
    ddp += [] if sizes.ddp_minutes is None else ["--max-minutes", str(sizes.ddp_minutes)]
    steps["ddp"] = _run(f"torchrun train x{sizes.nproc}", [*torchrun, *ddp], 300)
    steps["ddp"].update(_log_rate(work / "ddp"))
    ckpt = work / "run" / "checkpoint.pt"
    ev = ["evaluate", "--store", str(val), "--checkpoint", str(ckpt), "--device", device]
    ev += ["--batch-size", str(TRAIN_BATCH), "--workers", str(workers)]
    one, ranked = work / "evaluate.json", work / "evaluate-ddp.json"
    steps["evaluate"] = _run("evaluate (1 process)", [_bin("sdprep"), *ev, "--out", str(one)], 180)
    steps["evaluate_ddp"] = _run(
        f"torchrun evaluate x{sizes.nproc}", [*torchrun, *ev, "--out", str(ranked)], 180
    )
    if one.is_file():
        steps["evaluate"]["result"] = json.loads(one.read_text())
    if one.is_file() and ranked.is_file():
        a, b = json.loads(one.read_text())["counts"], json.loads(ranked.read_text())["counts"]
        # reported, not required: cuDNN may pick other kernels in another process and flip a pixel
        steps["evaluate_ddp"]["pixels_differing_from_one_process"] = sum(
            abs(a[c][band][k] - b[c][band][k]) for c in a for band in a[c] for k in a[c][band]
        )
    steps["latency_store"] = str(val)
    return steps


def _config(ds: Any, variant: Variant, sizes: Sizes) -> Any:
    from sdprep.bev.train import model_config_for

    return dataclasses.replace(model_config_for(ds, variant, sizes.width), image_trunk=sizes.image_trunk)


def _peak_mib(device: str) -> float | None:
    import torch

    return round(torch.cuda.max_memory_allocated() / 2**20, 1) if device == "cuda" else None


def _reset_peak(device: str) -> None:
    import torch

    if device == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()


def _sync(device: str) -> None:
    import torch

    if device == "cuda":
        torch.cuda.synchronize()


def latency(store: Path, device: str, sizes: Sizes) -> dict[str, Any]:
    """Per variant, the paper's protocol: ms per forward (batch 1, fp32, after warm-up, synchronised)."""
    import torch

    from sdprep.bev.config import VARIANTS
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.model import BlosBev

    ds = StoreDataset(store, cameras=True)
    batch = {k: v.to(device) for k, v in ds.batch([0]).items()}
    out: dict[str, Any] = {}
    for variant in VARIANTS:
        model = BlosBev(_config(ds, variant, sizes)).to(device).eval()
        _reset_peak(device)
        with torch.inference_mode():
            for _ in range(sizes.warmup_iters):
                model(batch)
            _sync(device)
            t = time.perf_counter()
            for _ in range(sizes.latency_iters):
                model(batch)
            _sync(device)
        ms = (time.perf_counter() - t) / sizes.latency_iters * 1e3
        out[variant] = {
            "ms": round(ms, 2),
            "fps": round(1e3 / ms, 1),
            "paper_v100_fps": PAPER_V100_FPS.get(variant),
            "params": sum(p.numel() for p in model.parameters()),
            "peak_gpu_mib": _peak_mib(device),
        }
        paper = f" (paper, V100: {PAPER_V100_FPS[variant]} FPS)" if variant in PAPER_V100_FPS else ""
        print(f"{variant}: {ms:.1f} ms, {1e3 / ms:.1f} FPS{paper}", flush=True)
    return out


def paper_step(ds: Any, work: Path, device: str, sizes: Sizes, variant: Variant = "concat") -> Any:
    """The library's training step of the paper's recipe on ``ds`` (:class:`sdprep.bev.train.TrainStep`).

    Built by :func:`sdprep.bev.train.model_and_step` from the recipe's :class:`TrainConfig`, as
    ``sdprep train`` builds it: its optimizer, lr, weight decay and gradient clipping, AMP on CUDA; the
    model at ``sizes``' width and trunk, in training mode.
    """
    from sdprep.bev.config import TrainConfig
    from sdprep.bev.train import model_and_step

    cfg = TrainConfig.from_recipe(
        "paper",
        ds.store,
        work,
        variant=variant,
        device=device,
        batch_size=TRAIN_BATCH,
        width=sizes.width,
        image_trunk=sizes.image_trunk,
    )
    step, _, _ = model_and_step(cfg, ds, device, print)
    step.model.train()
    return step


def train_throughput(store: Path, device: str, sizes: Sizes, variant: Variant = "concat") -> dict[str, Any]:
    """AMP training samples/s of the library's training step in this process (data loading excluded).

    The step is the paper recipe's (:func:`paper_step`: Adam, its lr, weight decay and clipping,
    batch 4), the one ``sdprep train`` runs for every batch.
    """
    from sdprep.bev.dataset import StoreDataset

    ds = StoreDataset(store, cameras=True)
    batch = {k: v.to(device) for k, v in ds.batch(list(range(min(TRAIN_BATCH, len(ds))))).items()}
    train_step = paper_step(ds, store.parent, device, sizes, variant)

    def step() -> None:
        train_step(batch)

    _reset_peak(device)
    for _ in range(max(1, sizes.warmup_iters)):
        step()
    _sync(device)
    steps, t = 0, time.perf_counter()
    while steps == 0 or time.perf_counter() - t < sizes.throughput_s:
        step()
        steps += 1
        if steps % 10 == 0:
            _sync(device)
    _sync(device)
    seconds = time.perf_counter() - t
    rate = steps * len(batch["gt"]) / seconds
    print(
        f"train {variant} (AMP, batch {len(batch['gt'])}): {rate:.1f} samples/s over {seconds:.0f} s",
        flush=True,
    )
    return {
        "variant": variant,
        "batch": len(batch["gt"]),
        "steps": steps,
        "seconds": round(seconds, 1),
        "samples_per_s": round(rate, 2),
        "peak_gpu_mib": _peak_mib(device),
    }


def check(device: str, out: Path, work: Path, quick: bool = False) -> bool:
    """Every step on ``device``; writes the report to ``out``; whether all passed."""
    import torch

    sizes = sizes_for(device, quick)
    report: dict[str, Any] = {
        "device": torch.cuda.get_device_name(0) if device == "cuda" else "cpu",
        "gpus": torch.cuda.device_count() if device == "cuda" else 0,
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "sizes": dataclasses.asdict(sizes),
        "paper_v100_fps": PAPER_V100_FPS,
    }
    ok = False
    try:
        steps = pipeline_steps(work, device, sizes)
        report["steps"] = steps
        store = Path(steps.pop("latency_store"))
        report["train_throughput"] = train_throughput(store, device, sizes)
        report["latency"] = latency(store, device, sizes)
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
    ap.add_argument("--quick", action="store_true", help="CUDA: shorter runs (a few minutes in all)")
    args = ap.parse_args()
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            print("gpu check skipped: no CUDA device here (torch.cuda.is_available() is False)")
            return 0
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        return 0 if check(args.device, args.out, args.workdir, args.quick) else 1
    with tempfile.TemporaryDirectory() as tmp:
        return 0 if check(args.device, args.out, Path(tmp), args.quick) else 1


if __name__ == "__main__":
    sys.exit(main())
