"""``sdprep train`` and ``sdprep evaluate``: BLOS-BEV from stores, the paper's IoU tables.

Model names, choices and defaults come from :mod:`sdprep.bev.config` (importable without torch) and
the SD noise's bounds from :class:`sdprep.bev.noise.SdNoise`; nothing here keeps its own copy.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, cast

import click
from sdprep_cli.options import handle_errors

from sdprep.bev.config import (
    DEVICES,
    FINAL_LR_FRACTION,
    IMAGE_TRUNKS,
    OPTIMIZERS,
    RECIPE_FIELDS,
    RECIPE_NAMES,
    RECIPES,
    SCHEDULES,
    VARIANTS,
    EvalOptions,
    Recipe,
    TrainConfig,
)
from sdprep.bev.noise import SdNoise, sd_margin_warning
from sdprep.errors import ConfigError
from sdprep.frames.tile import DISTANCE_BANDS_M

_NOISE = SdNoise()
_NOISE_HELP = f"shift <= {_NOISE.max_shift_m:g} m, yaw <= {_NOISE.max_yaw_deg:g} deg"
_BANDS = ", ".join(f"{lo:g}-{hi:g}" for lo, hi in DISTANCE_BANDS_M) + " m"
_D = TrainConfig.default
_B0_FILE = "efficientnet-b0-355c32eb.pth"  # efficientnet-pytorch's ImageNet B0 (docs/model.md)


def _by_recipe(name: str, text: str = "") -> str:
    """Help of an option a recipe sets: ``text`` and each recipe's value (the default: the recipe's)."""

    def show(v: Any) -> str:
        return "none" if v is None else f"{v:g}" if isinstance(v, float) else str(v)

    values = "; ".join(f"{r}: {show(RECIPES[r][name])}" for r in RECIPE_NAMES)
    return f"{text} [default: the recipe's; {values}]".strip()


@click.command()
@click.option(
    "--store",
    metavar="PATH|URL",
    required=True,
    help="Training store (PATH.zarr or a URL, e.g. s3://bucket/train.zarr).",
)
@click.option(
    "--val-store",
    metavar="PATH|URL",
    default=None,
    help="Held-out store (path or URL), evaluated each epoch.",
)
@click.option(
    "--model",
    "variant",
    type=click.Choice(VARIANTS),
    default=_D("variant"),
    show_default=True,
    help="lss (cameras only), sd_only, or a fusion: add, concat, cross_attn.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Writes checkpoint.pt (each epoch) and log.jsonl.",
)
@click.option(
    "--recipe",
    type=click.Choice(RECIPE_NAMES),
    default=_D("recipe"),
    show_default=True,
    help="paper: the paper's model and recipe (Adam, weight decay 1e-7, lr 1e-3, 200k steps, batch 4,"
    " EfficientNet-B0 trunk, C 64: days on a CPU, meant for a GPU); cpu-miniature: the CPU settings of"
    " docs/model.md's miniature experiments. Options given explicitly override the recipe.",
)
@click.option("--epochs", type=int, default=None, help=_by_recipe("epochs", "Epoch budget."))
@click.option(
    "--steps",
    type=int,
    default=None,
    help=_by_recipe("steps", "Step budget (optimizer steps; per rank under torchrun)."),
)
@click.option(
    "--batch-size",
    type=int,
    default=None,
    help=_by_recipe(
        "batch_size", "Samples per step per rank: under torchrun the global batch is WORLD_SIZE x this."
    ),
)
@click.option(
    "--lr",
    type=float,
    default=None,
    help=_by_recipe("lr", "Peak learning rate; not scaled with the world size under torchrun."),
)
@click.option("--optimizer", type=click.Choice(OPTIMIZERS), default=None, help=_by_recipe("optimizer"))
@click.option("--weight-decay", type=float, default=None, help=_by_recipe("weight_decay"))
@click.option(
    "--schedule",
    type=click.Choice(SCHEDULES),
    default=None,
    help=_by_recipe(
        "schedule",
        f"cosine: decay to {100 * FINAL_LR_FRACTION:g} % of --lr over the step budget (or over --max-minutes,"
        " whichever ends first).",
    ),
)
@click.option(
    "--device",
    type=click.Choice(DEVICES),
    default=_D("device"),
    show_default=True,
    help="cuda trains with mixed precision; under torchrun each rank takes its share of the shards.",
)
@click.option(
    "--workers", type=int, default=_D("workers"), show_default=True, help="DataLoader workers (per rank)."
)
@click.option(
    "--noise/--no-noise",
    default=_D("noise"),
    show_default=True,
    help=f"SD-position augmentation ({_NOISE_HELP}, new draw each epoch).",
)
@click.option("--seed", type=int, default=_D("seed"), show_default=True)
@click.option("--resume", is_flag=True, default=_D("resume"), help="Continue from OUT/checkpoint.pt.")
@click.option(
    "--max-minutes", type=float, default=_D("max_minutes"), help="Stop after this much training time."
)
@click.option(
    "--width",
    type=int,
    default=None,
    help=_by_recipe(
        "width",
        "C of the paper's channel plan: the BEV and SD encoders give (H/2, 2C) and (H/8, 8C) features.",
    ),
)
@click.option(
    "--image-trunk",
    type=click.Choice(IMAGE_TRUNKS),
    default=None,
    help=_by_recipe(
        "image_trunk",
        "efficientnet-b0: LSS's trunk (efficientnet-pytorch) and camera head; small: an 8-conv stack for"
        " CPU tests and miniatures.",
    ),
)
@click.option(
    "--image-weights",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help=f"efficientnet-pytorch's ImageNet B0 file ({_B0_FILE}, fetched by you: sdprep never downloads;"
    " docs/model.md says where) into the efficientnet-b0 trunk; every trunk tensor must be in it.",
)
@click.option(
    "--init-weights",
    type=click.Path(dir_okay=False, path_type=Path),
    multiple=True,
    help="Start from local weights (checkpoint.pt or a state dict): every tensor whose name and shape"
    " fit is copied (the count is printed; a file of which nothing fits is an error); repeat to combine,"
    " e.g. an lss run's camera branch and an sd_only run's SD branch. Nothing is downloaded; files are"
    " read as data only (a file holding code is refused).",
)
@handle_errors
def train(store: str, val_store: str | None, out_dir: Path, recipe: str, **options: Any) -> None:
    """Train a BLOS-BEV variant on a store (checkpoint and log every epoch).

    The recipe sets the model and the optimizer; every option given explicitly overrides it, and the
    first log line records the resolved settings.

    \b
    Example, the paper's model (the default, --recipe paper) on a GPU:
      sdprep train --store train.zarr --val-store val.zarr --model concat \\
        --device cuda --image-weights efficientnet-b0-355c32eb.pth --out runs/concat
    A few minutes of CPU, on the stores `sdprep demo` writes:
      sdprep train --store sdprep-demo/mini_train.zarr --val-store sdprep-demo/mini_val.zarr \\
        --recipe cpu-miniature --model concat --max-minutes 5 --out runs/concat
    """
    from sdprep.bev.checkpoint import CHECKPOINT_NAME
    from sdprep.bev.train import LOG_NAME
    from sdprep.bev.train import train as run
    from sdprep.store import open_store

    ctx = click.get_current_context()
    explicit = {
        name: value
        for name, value in options.items()
        if name not in RECIPE_FIELDS or ctx.get_parameter_source(name) != click.core.ParameterSource.DEFAULT
    }
    cfg = TrainConfig.from_recipe(cast(Recipe, recipe), store, out_dir, val_store=val_store, **explicit)
    if cfg.noise and (margin_warning := sd_margin_warning(open_store(store).manifest, store)) is not None:
        click.echo(margin_warning, err=True)
    run(cfg, log=click.echo)
    if int(os.environ.get("RANK", "0")) == 0:  # under torchrun only rank 0 writes
        click.echo(f"wrote {out_dir / CHECKPOINT_NAME} and {out_dir / LOG_NAME}")


@click.command(
    help=f"IoU per class and distance band ({_BANDS}) and the mean, with the pixel counts behind them."
)
@click.argument(
    "merge_files", metavar="[EVAL.json ...]", nargs=-1, type=click.Path(dir_okay=False, path_type=Path)
)
@click.option("--store", metavar="PATH|URL", default=None, help="Store to evaluate on (path or URL).")
@click.option(
    "--checkpoint",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="checkpoint.pt of `sdprep train` (read as data only: a file holding code is refused).",
)
@click.option(
    "--samples",
    metavar="START:STOP",
    default=None,
    help="Evaluate samples START..STOP-1 of the store only (START: or :STOP for open ends), e.g. to "
    "split a store over machines and --merge the parts. Default: every sample.",
)
@click.option(
    "--noise",
    is_flag=True,
    help=f"Fixed, seeded per-sample SD shifts ({_NOISE_HELP}; the paper's robustness test).",
)
@click.option("--seed", type=int, default=_NOISE.seed, show_default=True, help="Seed of the SD noise.")
@click.option(
    "--device",
    type=click.Choice(DEVICES),
    default=EvalOptions.device,
    show_default=True,
    help="Under torchrun each rank evaluates its shards on its GPU; the counts are summed over ranks.",
)
@click.option(
    "--batch-size",
    type=int,
    default=EvalOptions.batch_size,
    show_default=True,
    help="Samples per forward pass (per rank).",
)
@click.option(
    "--workers",
    type=int,
    default=EvalOptions.workers,
    show_default=True,
    help="DataLoader workers (per rank).",
)
@click.option(
    "--merge",
    is_flag=True,
    help="Merge the evaluation JSONs given as arguments (of disjoint parts, one checkpoint): their pixel "
    "counts are added and the IoU recomputed; no --store or --checkpoint.",
)
@click.option(
    "--out",
    "out_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table and counts as JSON (schema evaluate.schema.json).",
)
@handle_errors
def evaluate(
    merge_files: tuple[Path, ...],
    store: str | None,
    checkpoint: Path | None,
    samples: str | None,
    noise: bool,
    seed: int,
    device: str,
    batch_size: int,
    workers: int,
    merge: bool,
    out_file: Path | None,
) -> None:
    """IoU per class and distance band and the mean (the help text, with the bands, is set above).

    \b
    Examples:
      sdprep evaluate --store val.zarr --checkpoint runs/concat/checkpoint.pt --out eval.json
      sdprep evaluate --store val.zarr --checkpoint C.pt --samples :3000 --out a.json   # machine 1
      sdprep evaluate --store val.zarr --checkpoint C.pt --samples 3000: --out b.json   # machine 2
      sdprep evaluate --merge a.json b.json --out eval.json
    """
    from sdprep.bev.evaluate import SampleRange
    from sdprep.bev.evaluate import evaluate as run
    from sdprep.bev.evaluate import merge_files as merge_json
    from sdprep.bev.metrics import format_table

    if merge:
        if store is not None or checkpoint is not None or samples is not None:
            raise ConfigError(
                "evaluate --merge takes evaluation JSONs only, no --store / --checkpoint / --samples"
            )
        result = merge_json(list(merge_files), out_file)
        click.echo(
            f"{result['variant']}: {len(merge_files)} evaluations merged, {result['n_samples']} samples"
        )
        click.echo(format_table(result["iou"]))
        return
    if merge_files:
        raise ConfigError(
            f"evaluate: unexpected arguments {' '.join(map(str, merge_files))} (they need --merge)"
        )
    if store is None or checkpoint is None:
        raise ConfigError("evaluate needs --store and --checkpoint (or --merge EVAL.json ...)")
    part = SampleRange.parse(samples) if samples is not None else None
    result = run(
        store,
        checkpoint,
        out_file,
        noise=noise,
        seed=seed,
        batch_size=batch_size,
        workers=workers,
        device=device,
        samples=part,
    )
    if int(os.environ.get("RANK", "0")) != 0:  # under torchrun rank 0 alone prints
        return
    lo, hi = result["parts"][0]["samples"]
    where = f"{store} samples {lo}:{hi}" + (
        f" on {result['world_size']} ranks" if result["world_size"] > 1 else ""
    )
    click.echo(f"{result['variant']} on {where}" + (f" with SD noise (seed {seed})" if noise else ""))
    click.echo(format_table(result["iou"]))
