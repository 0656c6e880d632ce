"""Benchmark: Dataset samples/s with an SD corruption against the clean Dataset (make_loader, 2 workers).

Each member of the suite at level 2 and the training mix (``suite:3,mix``), SD + GT batches of 32
from a generated store (480 samples, 16 px SD margin). The machine is shared and its load moves
during a run, so the clean rate is measured between every two corrupted ones and each corrupted
rate is compared with the mean of the clean rates beside it (say how loaded the machine was).
python bench/bench_corrupt.py [--workdir W]   (W reused when it holds the store)
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def rate(store: Path, spec: str | None, epochs: int = 2) -> float:
    """SD + GT samples/s of make_loader (2 workers, batches of 32, workers warm) under ``spec``."""
    from sdprep.bev.dataset import StoreDataset, make_loader

    loader = make_loader(StoreDataset(store, sd_corruption=spec), 32, num_workers=2)
    sum(len(b["gt"]) for b in loader)  # epoch 0 starts the workers
    t = time.perf_counter()
    n = 0
    for epoch in range(1, epochs + 1):
        loader.set_epoch(epoch)
        n += sum(len(b["gt"]) for b in loader)
    return n / (time.perf_counter() - t)


def main() -> None:
    """Build (or reuse) the store, then time the clean and corrupted Dataset."""
    from sdprep.sdprior import NAMES
    from sdprep.synthetic import WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare

    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        store = work / "mini_train.zarr"
        if not store.exists():
            world = WorldConfig(seed=2, n_scenes=10, keyframes_per_scene=60, image_width_px=64)
            build_and_prepare(world, work, ["mini_train"], refine=False, sd_margin_px=16, camera_cache=False)
        print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores)")
        specs = [*(f"{n}:2" for n in NAMES), "suite:3,mix"]
        clean = [rate(store, None)]
        for spec in specs:
            r = rate(store, spec)
            clean.append(rate(store, None))
            ref = (clean[-2] + clean[-1]) / 2
            print(f"  {spec:<14} {r:>7.0f} samples/s  {100 * r / ref:>5.0f} % of clean ({ref:.0f} beside it)")
        print(f"clean: {min(clean):.0f} to {max(clean):.0f} samples/s over the run")
        print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
