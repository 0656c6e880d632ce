"""The miniature of the paper's claim on a generated world, CPU (the tables of docs/model.md).

Builds a 10-scene world (8 train / 2 val scenes, cameras rendered at 352 px), aligns, rasterizes,
trains each variant for ``--minutes`` of CPU and prints the IoU tables on the held-out scenes.
Usage: python bench/experiment_miniature.py --minutes 3 --variants sd_only concat lss
(``--workdir DIR`` keeps the world and stores there and reuses them on the next run;
``--variants --unseen-seed 10`` evaluates every run in DIR on a world of another seed; the runs
and tables of docs/model.md are listed there).
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
from pathlib import Path


def main() -> None:
    """Run the experiment."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=3.0, help="CPU training minutes of sd_only")
    parser.add_argument(
        "--camera-minutes", type=float, default=None, help="minutes of camera variants (default: --minutes)"
    )
    parser.add_argument("--variants", nargs="*", default=["sd_only", "concat", "lss"])
    parser.add_argument(
        "--unseen-seed",
        type=int,
        default=None,
        help="also evaluate every run in the workdir on both splits of a world of this seed",
    )
    parser.add_argument(
        "--epochs",
        type=int,
        default=None,
        help="train each variant this many epochs instead of --minutes (results independent of machine load)",
    )
    parser.add_argument("--keyframes", type=int, default=40)
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument(
        "--osm-jitter", type=float, default=0.0, help="OSM node tracing error, metres (Gaussian sigma)"
    )
    parser.add_argument("--noise", action="store_true", help="train with SD-position augmentation")
    parser.add_argument(
        "--init-branches",
        action="store_true",
        help="start fused variants from the workdir's newest lss and sd_only runs (camera and SD branch)",
    )
    parser.add_argument("--blocks", type=int, nargs=2, default=(2, 2), help="districts of the world")
    parser.add_argument(
        "--sd-channels", nargs="+", default=["primary", "secondary", "tertiary", "minor", "service"]
    )
    args = parser.parse_args()
    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        run(args, args.workdir)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            run(args, Path(tmp))


def _log(variant: str, line: str) -> None:
    print(f"  {variant}: {line}", flush=True)


def run(args: argparse.Namespace, t: Path) -> None:
    """Build (or reuse) the world and stores under ``t``, train and evaluate each variant."""
    from sdprep.bev.config import TrainConfig
    from sdprep.bev.metrics import format_table
    from sdprep.bev.train import evaluate, train

    build(args, t, seed=9)
    results = {}
    for variant in args.variants:
        minutes = args.minutes if variant == "sd_only" else (args.camera_minutes or args.minutes)
        init: tuple[Path, ...] = ()
        if args.init_branches and variant in ("add", "concat", "cross_attn"):
            init = tuple(newest(t, v) for v in ("lss", "sd_only"))
        budget = f"{minutes:g}min" if args.epochs is None else f"{args.epochs}ep"
        tag = f"{variant}-w{args.width}-b{args.batch_size}-lr{args.lr:g}-{budget}" + (
            "-from-branches" if init else ""
        )
        out = t / (tag + ("-noise" if args.noise else ""))
        train(
            TrainConfig.from_recipe(
                "cpu-miniature",  # AdamW, cosine decay, the small trunk; the flags below override it
                t / "mini_train.zarr",
                out,
                variant=variant,
                epochs=1000 if args.epochs is None else args.epochs,
                batch_size=args.batch_size,
                lr=args.lr,
                width=args.width,
                noise=args.noise,
                init_weights=init,
                workers=2,
                max_minutes=minutes if args.epochs is None else None,
            ),
            log=functools.partial(_log, variant),
        )
        result = evaluate(t / "mini_val.zarr", out / "checkpoint.pt", out=out / "eval.json")
        noisy = evaluate(t / "mini_val.zarr", out / "checkpoint.pt", out=out / "eval-noise.json", noise=True)
        results[variant] = {"clean": result["iou"], "noise": noisy["iou"]}
        print(f"\n{variant} ({budget} of CPU training), held-out scenes:", flush=True)
        print(format_table(result["iou"]), flush=True)
        print(f"{variant}, same scenes, SD shifted <= 10 m / rotated <= 10 deg (seed 0):", flush=True)
        print(format_table(noisy["iou"]), flush=True)
    claims(results)
    if results:
        (t / "results.json").write_text(json.dumps(results, indent=1))
        print(f"tables: {t / 'results.json'}")
    if args.unseen_seed is not None:
        unseen(args, t)


def build(args: argparse.Namespace, t: Path, seed: int) -> None:
    """The world of ``seed``, aligned (``--refine``) and rasterized into ``t`` (reused when already there)."""
    from sdprep.synthetic import Misalignment, WorldConfig
    from sdprep.synthetic.prepare import build_and_prepare

    if (t / "stores.done").exists():
        return
    world = WorldConfig(
        seed=seed,
        n_scenes=10,
        blocks=tuple(args.blocks),
        osm_jitter_m=args.osm_jitter,
        keyframes_per_scene=args.keyframes,
        image_width_px=352,
        misalignment=Misalignment(4.0, -3.0, 0.3),
    )
    splits = ("mini_train", "mini_val")
    build_and_prepare(world, t, splits, sd_channels=tuple(args.sd_channels), sd_margin_px=16, workers=2)
    (t / "stores.done").write_text("ok\n")


def unseen(args: argparse.Namespace, t: Path) -> None:
    """Every run under ``t`` evaluated on both splits of the world of ``--unseen-seed``."""
    from sdprep.bev.train import evaluate

    u = t / f"unseen-{args.unseen_seed}"
    build(args, u, seed=args.unseen_seed)
    print(f"\nruns on the unseen world of seed {args.unseen_seed} (clean SD):")
    for ckpt in sorted(t.glob("*/checkpoint.pt")):
        for split in ("mini_train", "mini_val"):
            r = evaluate(u / f"{split}.zarr", ckpt, out=u / f"{ckpt.parent.name}-{split}.json")["iou"]

            def g(cls: str, band: str, r: dict[str, dict[str, float | None]] = r) -> str:
                return f"{100 * (r[cls][band] or 0.0):5.1f}"

            print(
                f"  {ckpt.parent.name:<44} {split:<10} road_segment {g('road_segment', 'all')}"
                f"  lane_div 0-50 {g('lane_divider', '0-50m')}  road_div 0-50 {g('road_divider', '0-50m')}"
                f"  mean 100-150 {g('mean', '100-150m')}  150-200 {g('mean', '150-200m')}",
                flush=True,
            )


def newest(t: Path, variant: str) -> Path:
    """The most recent checkpoint of ``variant`` under ``t``."""
    runs = sorted(t.glob(f"{variant}-w*/checkpoint.pt"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise SystemExit(f"--init-branches: no {variant} run in {t}; train it first")
    return runs[-1]


def claims(results: dict[str, dict[str, dict[str, dict[str, float | None]]]]) -> None:
    """The paper's claims, checked on the clean held-out tables."""

    def iou(variant: str, cls: str, band: str) -> float:
        return float(results[variant]["clean"][cls][band] or 0.0)

    print("\nclaims (clean held-out tables):")
    if "sd_only" in results:
        v = iou("sd_only", "road_segment", "all")
        print(f"  sd_only road_segment IoU {100 * v:.1f} >= 80: {'yes' if v >= 0.8 else 'NO'}")
    for fused in ("add", "concat", "cross_attn"):
        if fused not in results:
            continue
        if "lss" in results:
            for band in ("100-150m", "150-200m"):
                a, b = iou(fused, "mean", band), iou("lss", "mean", band)
                verdict = "yes" if a > b else "NO"
                print(f"  {fused} > lss, mean IoU {band}: {100 * a:.1f} vs {100 * b:.1f}: {verdict}")
        if "sd_only" in results:
            for cls in ("lane_divider", "road_divider"):
                a, b = iou(fused, cls, "0-50m"), iou("sd_only", cls, "0-50m")
                verdict = "yes" if a > b else "NO"
                print(f"  {fused} > sd_only, {cls} 0-50m: {100 * a:.1f} vs {100 * b:.1f}: {verdict}")


if __name__ == "__main__":
    main()
