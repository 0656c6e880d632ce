"""The SD corruption suite's robustness table in miniature on a generated world, CPU (docs/model.md).

Builds a 10-scene world (8 train / 2 val scenes) of ``--blocks`` x ``--blocks`` districts, aligns,
rasterizes (a 200 x 48 m tile with SD polylines and a 16 px SD margin), trains sd_only and concat
twice each, on the clean SD prior and with the suite as augmentation (``--sd-corruption
suite:3,mix``), for ``--epochs`` / ``--camera-epochs`` (or ``--minutes`` of CPU) each, and
evaluates every run with ``evaluate --robustness`` on the held-out scenes, under ``--eval-seeds``
seeds whose counts are pooled (the held-out scenes see a handful of ways: one draw of a city-level
member is a few coin flips). Prints the table of docs/model.md and writes every
evaluation JSON under the workdir.
Usage (the table of docs/model.md):
    python bench/experiment_robustness.py --blocks 3 --keyframes 24 --epochs 6 --camera-epochs 3 \
        --eval-seeds 4 --workdir W
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
import time
from pathlib import Path
from typing import Any

SUITE_MIX = "suite:3,mix"


def main() -> None:
    """Run the experiment."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=2.0, help="CPU training minutes per run")
    parser.add_argument(
        "--epochs", type=int, default=None, help="train sd_only this many epochs instead (load-independent)"
    )
    parser.add_argument("--camera-epochs", type=int, default=None, help="epochs of concat (default --epochs)")
    parser.add_argument("--variants", nargs="*", default=["sd_only", "concat"])
    parser.add_argument("--keyframes", type=int, default=12, help="keyframes per scene")
    parser.add_argument("--blocks", type=int, default=2, help="districts a side of the world")
    parser.add_argument("--image-width", type=int, default=176, help="rendered camera width (px)")
    parser.add_argument(
        "--tile", type=float, nargs=2, default=(200.0, 48.0), help="tile length and width (m, 1 m/px)"
    )
    parser.add_argument("--width", type=int, default=16)
    parser.add_argument(
        "--eval-seeds",
        type=int,
        default=1,
        help="evaluate under this many seeds of the suite and pool their counts (few ways: many draws)",
    )
    parser.add_argument("--workdir", type=Path, default=None)
    args = parser.parse_args()
    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        run(args, args.workdir)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            run(args, Path(tmp))


def build(args: argparse.Namespace, t: Path) -> None:
    """The world, aligned and rasterized into ``t`` (reused when already there: the world, or all)."""
    from sdprep.frames.tile import TileSpec
    from sdprep.synthetic import Misalignment, WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare, prepare_world
    from sdprep.synthetic.world import World

    if (t / "stores.done").exists():
        return
    length, width = args.tile
    tile = TileSpec(-length / 2, length / 2, -width / 2, width / 2, 1.0)
    options: dict[str, Any] = {"sd_margin_px": 16, "workers": 2, "tile": tile}
    if (t / "world" / "world.json").exists():
        prepare_world(World.load(t / "world"), t, ("mini_train", "mini_val"), **options)
        (t / "stores.done").write_text("ok\n")
        return
    world = WorldConfig(
        seed=9,
        n_scenes=10,
        blocks=(args.blocks, args.blocks),
        keyframes_per_scene=args.keyframes,
        image_width_px=args.image_width,
        misalignment=Misalignment(4.0, -3.0, 0.3),
    )
    build_and_prepare(world, t, ("mini_train", "mini_val"), **options)
    (t / "stores.done").write_text("ok\n")


def run(args: argparse.Namespace, t: Path) -> None:
    """Train each (variant, prior) pair and evaluate it with --robustness."""
    from sdprep.bev.config import TrainConfig
    from sdprep.bev.evaluate import evaluate, format_robustness
    from sdprep.bev.train import train

    t0 = time.perf_counter()
    build(args, t)
    print(f"world and stores: {time.perf_counter() - t0:.0f} s", flush=True)
    results = {}
    for variant in args.variants:
        for prior in ("clean", "suite"):
            epochs = args.epochs if variant == "sd_only" else (args.camera_epochs or args.epochs)
            budget = f"{args.minutes:g}min" if epochs is None else f"{epochs}ep"
            out = t / f"{variant}-{prior}-w{args.width}-{budget}"
            if not (out / "checkpoint.pt").exists():
                train(
                    TrainConfig.from_recipe(
                        "cpu-miniature",
                        t / "mini_train.zarr",
                        out,
                        variant=variant,
                        epochs=1000 if epochs is None else epochs,
                        width=args.width,
                        workers=2,
                        max_minutes=args.minutes if epochs is None else None,
                        sd_corruption=SUITE_MIX if prior == "suite" else None,
                    ),
                    log=functools.partial(print, f"  {variant}/{prior}:"),
                )
            docs = [
                evaluate(
                    t / "mini_val.zarr",
                    out / "checkpoint.pt",
                    out=out / ("robustness.json" if seed == 0 else f"robustness-seed{seed}.json"),
                    robustness=True,
                    seed=seed,
                )
                for seed in range(args.eval_seeds)
            ]
            doc = pooled(docs)
            results[f"{variant}/{prior}"] = doc
            print(
                f"\n{variant} trained on the {prior} prior, held-out scenes:\n{format_robustness(doc)}",
                flush=True,
            )
    (t / "robustness.json").write_text(
        json.dumps({k: v["robustness_score"] for k, v in results.items()}, indent=1)
    )
    print(markdown(results))
    print(f"total {time.perf_counter() - t0:.0f} s")


def pooled(docs: list[dict[str, Any]]) -> dict[str, Any]:
    """The evaluations of one checkpoint on one store under several seeds, their counts added.

    Not ``evaluate --merge`` (which joins disjoint parts under one seed): here every seed sees the
    same samples, and the counts of each (member, level) are pooled over the seeds' draws, as one
    evaluation of the store repeated once per seed. The clean counts are the same under every seed.
    """
    from sdprep.bev.evaluate import robustness_scores, sum_robustness

    if len(docs) == 1:
        return docs[0]
    robust = sum_robustness([d["robustness"] for d in docs])
    out = {**docs[0], "robustness": robust, "seeds": len(docs)}
    out["robustness_score"] = robustness_scores(out["iou"], robust)
    return out


def markdown(results: dict[str, dict]) -> str:  # type: ignore[type-arg]
    """The docs/model.md table: mean IoU clean, then per member the score (levels 1/2/3 mean IoU)."""
    from sdprep.sdprior import NAMES

    head = "| run | clean mIoU | " + " | ".join(NAMES) + " |"
    rows = [head, "|" + " --- |" * (len(NAMES) + 2)]
    for name, doc in results.items():
        clean = doc["iou"]["mean"]["all"]
        cells = []
        for member in NAMES:
            levels = doc["robustness"][member]
            mean = "/".join(f"{100 * (levels[lv]['iou']['mean']['all'] or 0):.0f}" for lv in ("1", "2", "3"))
            score = doc["robustness_score"][member]
            cells.append(f"{'-' if score is None else f'{score:.2f}'} ({mean})")
        rows.append(f"| {name} | {100 * (clean or 0):.1f} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    main()
