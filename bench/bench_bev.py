"""Benchmark: Dataset samples/s (shard reads vs one zarr read per sample) and the model variants (make bench).

Model figures at the paper's settings (6 images of 128 x 352, 400 x 96 m BEV at 1 m, 4 classes),
for both image trunks (efficientnet-b0, small): parameters (and those of the image trunk), forward
FLOPs (torch.utils.flop_counter) and CPU forward latency as a ratio to ``lss`` of the same trunk.
``python bench/bench_bev.py --model-only`` skips the Dataset part.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader


def dataset_rates(store: Path) -> None:
    """SD + GT samples/s, 2 workers, batches of 32, three ways.

    Naive per-sample zarr reads; per-sample items from decoded shards + default_collate; make_loader
    (whole batches into shared memory).
    """
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.loader import ShardBatchSampler, make_loader
    from sdprep.store import open_store

    class Naive(torch.utils.data.Dataset):  # type: ignore[type-arg]
        def __init__(self, path: Path) -> None:
            self.path = path
            # the root group as open_store types it; opened on first use, in each loader worker
            self.root: Any | None = None
            self.n = open_store(path).manifest.n_samples

        def __len__(self) -> int:
            return int(self.n)

        def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
            if self.root is None:
                self.root = open_store(self.path).root
            return {"sd": torch.from_numpy(self.root["sd"][i]), "gt": torch.from_numpy(self.root["gt"][i])}

    ds = StoreDataset(store)
    print(f"  (tile arrays decoded shard-wise directly: {ds.direct_reads})")
    for name, loader in (
        (
            "naive: one zarr read per sample",
            DataLoader(Naive(store), batch_size=32, num_workers=2, shuffle=True, persistent_workers=True),
        ),
        (
            "per-sample items + default_collate",
            DataLoader(
                ds,
                batch_sampler=ShardBatchSampler(ds, 32, num_workers=2),
                num_workers=2,
                persistent_workers=True,
            ),
        ),
        ("make_loader (the training path)", make_loader(ds, 32, num_workers=2)),
    ):
        sum(len(b["gt"]) for b in loader)  # epoch 0 starts the workers
        t = time.perf_counter()
        n = sum(len(b["gt"]) for _ in range(3) for b in loader)
        dt = time.perf_counter() - t
        print(
            f"  {name:<36} {n / dt:>8.0f} samples/s ({n} samples over 3 epochs, num_workers=2, workers warm)"
        )


def model_figures(width: int = 64, trunk: str = "efficientnet-b0", reps: int = 3) -> None:
    """Params, FLOPs and latency ratio to lss per variant (``width`` 64: the paper's C)."""
    from torch.utils.flop_counter import FlopCounterMode

    from sdprep.bev.model import VARIANTS, BlosBev, ModelConfig

    batch = {
        "images": torch.randn(1, 6, 3, 128, 352),
        "intrinsics": torch.tensor([[[320.0, 0, 176], [0, 320, 64], [0, 0, 1]]]).repeat(1, 6, 1, 1),
        "sensor_to_ego": torch.eye(4).repeat(1, 6, 1, 1),
        "sd": torch.zeros(1, 1, 96, 400),
    }
    torch.set_num_threads(2)
    rows = []
    for v in VARIANTS:
        model = BlosBev(ModelConfig(variant=v, width=width, image_trunk=trunk)).eval()  # type: ignore[arg-type]
        params = sum(p.numel() for p in model.parameters())
        in_trunk = sum(p.numel() for p in model.lift.trunk.parameters()) if model.lift is not None else 0
        with torch.no_grad():
            counter = FlopCounterMode(display=False)
            with counter:
                model(batch)
            flops = counter.get_total_flops()
            model(batch)
            t = time.perf_counter()
            for _ in range(reps):
                model(batch)
            ms = (time.perf_counter() - t) / reps * 1000
        rows.append((v, params, in_trunk, flops, ms))
    base = next(r[4] for r in rows if r[0] == "lss")
    print(f"  {'variant':<12}{'params':>10}{'trunk':>9}{'GFLOPs':>9}{'CPU ms':>9}{'vs lss':>8}")
    for v, p, tp, f, ms in rows:
        print(f"  {v:<12}{p / 1e6:>9.2f}M{tp / 1e6:>8.2f}M{f / 1e9:>9.1f}{ms:>9.0f}{ms / base:>8.2f}")


def main() -> None:
    """Build a store, then time the Dataset and the model."""
    import sys

    from sdprep.synthetic import WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare

    if "--model-only" not in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            world = WorldConfig(seed=2, n_scenes=10, keyframes_per_scene=120, image_width_px=64)
            _, prepared = build_and_prepare(world, Path(tmp), ["mini_train"], refine=False)
            print("Dataset (default tile, SD + GT):")
            dataset_rates(prepared.stores["mini_train"])
    for trunk in ("efficientnet-b0", "small"):
        print(f"Model at the paper's settings (batch 1, 2 CPU threads), C 64, {trunk} trunk:")
        model_figures(64, trunk)
    print("The small trunk at C 16 (the CPU experiments of bench/experiment_miniature.py):")
    model_figures(16, "small")


if __name__ == "__main__":
    main()
