"""Benchmark: Dataset samples/s with an SD corruption against the clean Dataset (make_loader, 2 workers).

Each member of the suite at level 2 and the training mix (``suite:3,mix``), SD + GT batches of 32,
on two stores: a generated world (480 samples, 16 px SD margin; always) and, where ../shared/data
is beside the repository, the real nuScenes excerpts with their real OSM aligned (202 samples; real
OSM density: ~40 polylines and ~280 vertices a sample, ~15x the generated world's). The corrupted
Dataset redraws every changed tile with OpenCV (the clean one reads stored tiles), so its cost
grows with the polylines drawn; the report prints each store's density beside its rates. The
machine is shared and its load moves during a run, so the clean rate is measured between every two
corrupted ones and each corrupted rate is compared with the mean of the clean rates beside it.
python bench/bench_corrupt.py [--workdir W] [--epochs N]   (W reused when it holds the stores)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def rate(store: Path, spec: str | None, epochs: int) -> float:
    """SD + GT samples/s of make_loader (2 workers, batches of 32, workers warm) under ``spec``."""
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.loader import make_loader

    loader = make_loader(StoreDataset(store, sd_corruption=spec), 32, num_workers=2)
    sum(len(b["gt"]) for b in loader)  # epoch 0 starts the workers
    t = time.perf_counter()
    n = 0
    for epoch in range(1, epochs + 1):
        loader.set_epoch(epoch)
        n += sum(len(b["gt"]) for b in loader)
    return n / (time.perf_counter() - t)


def density(store: Path) -> str:
    """Polylines and vertices per sample of ``store``'s SD polylines."""
    from sdprep.raster.vectors import read_shard
    from sdprep.store import open_store

    root, m = open_store(store)
    lines = verts = 0
    for s in range(int(root["sd_polylines"].shape[0])):
        shard = read_shard(root["sd_polylines"], s, str(store))
        lines, verts = lines + len(shard.road_class), verts + len(shard.xy_m)
    per = f"{lines / m.n_samples:.1f} polylines and {verts / m.n_samples:.0f} vertices a sample"
    return f"{m.n_samples} samples, {per}"


def generated_store(work: Path) -> Path:
    """The generated world's mini_train store (built unless it exists)."""
    from sdprep.synthetic import WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare

    store = work / "generated" / "mini_train.zarr"
    if not store.exists():
        world = WorldConfig(seed=2, n_scenes=10, keyframes_per_scene=60, image_width_px=64)
        build_and_prepare(
            world, store.parent, ["mini_train"], refine=False, sd_margin_px=16, camera_cache=False
        )
    return store


def real_store(work: Path) -> Path | None:
    """The store of the real nuScenes excerpts with their real OSM (None without ../shared/data)."""
    if not (SHARED / "nuscenes-real-subset").is_dir():
        return None
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' real dataroots
    import real_roots  # type: ignore[import-not-found]

    root = work / "real"
    store = root / "all.zarr"
    if not store.exists():
        if not (root / "align").is_dir():
            real_roots.nuscenes_root(SHARED, root)
        real_roots.nuscenes_store(root, store, sd_margin_px=16)
    return store


def run(name: str, store: Path, epochs: int) -> list[float]:
    """Print the clean and corrupted rates of ``store``; returns the corrupted ratios."""
    from sdprep.sdprior import NAMES

    print(f"{name}: {density(store)}")
    specs = [*(f"{n}:2" for n in NAMES), "suite:3,mix"]
    clean = [rate(store, None, epochs)]
    ratios = []
    for spec in specs:
        r = rate(store, spec, epochs)
        clean.append(rate(store, None, epochs))
        ref = (clean[-2] + clean[-1]) / 2
        ratios.append(r / ref)
        print(f"  {spec:<14} {r:>7.0f} samples/s  {100 * r / ref:>5.0f} % of clean ({ref:.0f} beside it)")
    print(
        f"  clean: {min(clean):.0f} to {max(clean):.0f} samples/s over the run; "
        f"lowest ratio {100 * min(ratios):.0f} %"
    )
    return ratios


def main() -> None:
    """Build (or reuse) the stores, then time the clean and corrupted Dataset on each."""
    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    p.add_argument("--epochs", type=int, default=8, help="epochs timed per rate (after one warm-up)")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        stores = [("generated world", generated_store(work))]
        real = real_store(work)
        if real is not None:
            stores.append(("real nuScenes excerpts", real))
        else:
            print(f"({SHARED} absent: the real excerpts are not measured)")
        print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores)")
        for name, store in stores:
            run(name, store, a.epochs)
        print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
