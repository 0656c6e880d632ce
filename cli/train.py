"""``sdprep train``: BLOS-BEV from a store.

Model names, choices and defaults, the recipes and the SD noise's bounds come from
:mod:`sdprep.bev.config` (importable without torch, so ``--help`` loads no torch); nothing here keeps
its own copy. The run itself, its warnings and its ranks are :func:`sdprep.bev.train.train`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import click
from sdprep_cli.options import NOISE_BOUNDS, handle_errors, sd_corruption_option

from sdprep.bev.config import (
    B0_IMAGENET_FILE,
    DEVICES,
    FINAL_LR_FRACTION,
    IMAGE_TRUNKS,
    OPTIMIZERS,
    RECIPE_FIELDS,
    RECIPE_NAMES,
    RECIPES,
    SCHEDULES,
    VARIANTS,
    Recipe,
    TrainConfig,
)

_D = TrainConfig.default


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
    help=f"SD-position augmentation ({NOISE_BOUNDS}, new draw each epoch).",
)
@click.option("--seed", type=int, default=_D("seed"), show_default=True)
@sd_corruption_option(
    "Corrupt the SD prior as augmentation, new draws each epoch; e.g. suite:3,mix (M3TR-style: one"
    " corruption per sample at a level drawn in [0, 3]). Seeded by --seed unless SPEC has seed=."
)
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
    help=f"efficientnet-pytorch's ImageNet B0 file ({B0_IMAGENET_FILE}, fetched by you: sdprep never"
    " downloads; docs/model.md says where) into the efficientnet-b0 trunk; every trunk tensor must be in it.",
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
    # deferred: torch is an optional extra (the data-prep commands and every --help run without it)
    from sdprep.bev.train import train as run

    ctx = click.get_current_context()
    explicit = {
        name: value
        for name, value in options.items()
        if name not in RECIPE_FIELDS or ctx.get_parameter_source(name) != click.core.ParameterSource.DEFAULT
    }
    cfg = TrainConfig.from_recipe(cast(Recipe, recipe), store, out_dir, val_store=val_store, **explicit)
    run(cfg, log=click.echo)
