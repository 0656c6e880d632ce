"""Benchmark: Dataset samples/s with an SD corruption against the clean Dataset (make_loader, 2 workers).

Each member of the suite at level 2 and the training mix (``suite:3,mix``), SD + GT batches of 32,
on two stores: a generated world (480 samples, 16 px SD margin; always) and, where ../shared/data
is beside the repository, the real nuScenes excerpts with their real OSM aligned (202 samples; real
OSM density: ~40 polylines and ~280 vertices a sample, ~15x the generated world's). The corrupted
Dataset redraws every changed tile with OpenCV (the clean one reads stored tiles), so its cost
grows with the polylines drawn; the report prints each store's density beside its rates. The
machine is shared and its load moves during a run, so clean and corrupted epochs alternate, each
corrupted epoch is compared with the mean of the clean epochs beside it, and the median of those
ratios is reported (:func:`ratio`); an epoch is at least 2,000 samples (:func:`repeats`).
python bench/bench_corrupt.py [--workdir W] [--rounds N]   (W reused when it holds the stores)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


#: Samples an epoch of a timed rate at least: a store of fewer is repeated in its epoch (below).
EPOCH_SAMPLES = 2000


def repeats(n_samples: int) -> int:
    """How many times a store's ``n_samples`` are listed in a timed epoch (>= :data:`EPOCH_SAMPLES`).

    An epoch of the real excerpts' 202 samples is 7 batches: two workers spend much of it starting
    and draining (the last worker's batch alone), more so for a corruption's longer batches, which
    is not the rate of a real-size epoch; listed 10 times, the epoch runs in the steady state.
    """
    return -(-EPOCH_SAMPLES // n_samples)


def loader(indices: list[int], store: Path, spec: str | None) -> Any:
    """make_loader (2 workers, batches of 32) of ``store``'s ``indices`` under ``spec``, workers started."""
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.loader import make_loader

    ds = StoreDataset(store, indices=indices, sd_corruption=spec)
    out = make_loader(ds, 32, num_workers=2)
    sum(len(b["gt"]) for b in out)  # epoch 0 starts the workers (persistent)
    return out


def epoch_rate(loader: Any, epoch: int) -> float:
    """SD + GT samples/s of one epoch of ``loader``."""
    loader.set_epoch(epoch)
    t = time.perf_counter()
    n = sum(len(b["gt"]) for b in loader)
    return n / (time.perf_counter() - t)


def ratio(store: Path, indices: list[int], spec: str, rounds: int) -> tuple[float, float, float]:
    """(corrupted rate, clean rate, their ratio) of ``spec``: medians over ``rounds`` alternations.

    The clean and the corrupted loaders are both kept warm and run one epoch in turn (clean,
    corrupted, clean, ...); each corrupted epoch is compared with the mean of the clean epochs
    before and after it, and the median of those ratios is reported: the machine's load moves on
    the scale of seconds, an epoch here takes a fraction of one.
    """
    clean, bad = loader(indices, store, None), loader(indices, store, spec)
    cr, br = [epoch_rate(clean, 1)], []
    for r in range(1, rounds + 1):
        br.append(epoch_rate(bad, r))
        cr.append(epoch_rate(clean, r + 1))
    ratios = [b / ((cr[k] + cr[k + 1]) / 2) for k, b in enumerate(br)]
    return statistics.median(br), statistics.median(cr), statistics.median(ratios)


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


def run(name: str, store: Path, rounds: int) -> list[float]:
    """Print the clean and corrupted rates of ``store``; returns the corrupted ratios."""
    from sdprep.sdprior import NAMES
    from sdprep.store import open_store

    n = open_store(store).manifest.n_samples
    indices = list(range(n)) * repeats(n)  # one timed epoch: the store's samples, repeats(n) times
    print(f"{name}: {density(store)}; an epoch lists them {repeats(n)} times")
    specs = [*(f"{member}:2" for member in NAMES), "suite:3,mix"]
    ratios = []
    for spec in specs:
        bad, clean, r = ratio(store, indices, spec, rounds)
        ratios.append(r)
        print(f"  {spec:<14} {bad:>7.0f} samples/s  {100 * r:>5.0f} % of clean ({clean:.0f} beside it)")
    print(f"  lowest ratio {100 * min(ratios):.0f} % (median of {rounds} alternations each)")
    return ratios


def main() -> None:
    """Build (or reuse) the stores, then time the clean and corrupted Dataset on each."""
    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    p.add_argument("--rounds", type=int, default=5, help="clean / corrupted epochs alternated per member")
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
            run(name, store, a.rounds)
        print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
