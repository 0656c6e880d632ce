"""The miniature of the paper's claim on a generated world (issue 6 acceptance), CPU.

Builds a 10-scene world (8 train / 2 val scenes, cameras rendered at 352 px), aligns, rasterizes,
trains each variant for ``--minutes`` of CPU and prints the IoU tables on the held-out scenes.
Usage: python bench/experiment_miniature.py --minutes 3 --variants sd_only concat lss
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path


def main() -> None:
    """Run the experiment."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--variants", nargs="+", default=["sd_only", "concat", "lss"])
    parser.add_argument("--keyframes", type=int, default=40)
    args = parser.parse_args()

    from sdprep.align import AlignConfig, align_city
    from sdprep.bev.metrics import format_table
    from sdprep.bev.train import TrainConfig, evaluate, train
    from sdprep.raster.job import RasterConfig, rasterize
    from sdprep.synthetic import Misalignment, WorldConfig, build_world

    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        world = build_world(
            WorldConfig(
                seed=9,
                n_scenes=10,
                keyframes_per_scene=args.keyframes,
                image_width_px=352,
                misalignment=Misalignment(4.0, -3.0, 0.3),
            ),
            t / "w",
        )
        align_city(
            AlignConfig(
                dataset="nuscenes",
                city="boston",
                dataroot=world.dataroot,
                osm=world.osm_paths[-1],
                out=t / "a",
                refine=True,
            )
        )
        stores = {}
        for split in ("mini_train", "mini_val"):
            stores[split] = t / f"{split}.zarr"
            rasterize(
                RasterConfig(
                    dataset="nuscenes",
                    dataroot=world.dataroot,
                    align_dir=t / "a",
                    store=stores[split],
                    split=split,
                    workers=2,
                )
            )
        for variant in args.variants:
            train(
                TrainConfig(
                    store=stores["mini_train"],
                    out=t / variant,
                    variant=variant,
                    epochs=1000,
                    batch_size=4,
                    workers=2,
                    max_minutes=args.minutes,
                ),
                log=lambda s: None,
            )
            result = evaluate(stores["mini_val"], t / variant / "checkpoint.pt")
            print(f"\n{variant} ({args.minutes:g} min of CPU training), held-out scenes:")
            print(format_table(result["iou"]))


if __name__ == "__main__":
    main()
