"""``sdprep train`` and ``sdprep evaluate``: BLOS-BEV from stores, the paper's IoU tables."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import handle_errors

VARIANT_CHOICE = click.Choice(["lss", "sd_only", "add", "concat", "cross_attn"])


@click.command()
@click.option("--store", type=click.Path(path_type=Path), required=True, help="Training store (PATH.zarr).")
@click.option(
    "--val-store", type=click.Path(path_type=Path), default=None, help="Held-out store, evaluated each epoch."
)
@click.option(
    "--model",
    "variant",
    type=VARIANT_CHOICE,
    default="concat",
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
@click.option("--epochs", type=int, default=10, show_default=True)
@click.option("--batch-size", type=int, default=4, show_default=True)
@click.option("--lr", type=float, default=1e-3, show_default=True, help="Peak learning rate (AdamW).")
@click.option(
    "--schedule",
    type=click.Choice(["cosine", "constant"]),
    default="cosine",
    show_default=True,
    help="cosine: decay to 2 % of --lr over --epochs (or over --max-minutes, whichever ends first).",
)
@click.option(
    "--device",
    type=click.Choice(["cpu", "cuda"]),
    default="cpu",
    show_default=True,
    help="cuda trains with mixed precision; under torchrun each rank takes its share of the shards.",
)
@click.option("--workers", type=int, default=2, show_default=True, help="DataLoader workers.")
@click.option(
    "--noise/--no-noise",
    default=False,
    show_default=True,
    help="SD-position augmentation (shift <= 10 m, yaw <= 10 deg, new draw each epoch).",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--resume", is_flag=True, help="Continue from OUT/checkpoint.pt.")
@click.option("--max-minutes", type=float, default=None, help="Stop after this much training time.")
@click.option(
    "--width",
    type=int,
    default=64,
    show_default=True,
    help="Channels of the BEV and SD encoders (64: the paper's model; 16 trains ~10x faster on a CPU).",
)
@click.option(
    "--init-weights",
    type=click.Path(dir_okay=False, path_type=Path),
    multiple=True,
    help="Start from local weights (checkpoint.pt or a state dict): every tensor whose name and shape"
    " fit is copied; repeat to combine, e.g. an lss run's camera branch and an sd_only run's SD"
    " branch. Nothing is downloaded.",
)
@handle_errors
def train(
    store: Path,
    val_store: Path | None,
    variant: str,
    out_dir: Path,
    epochs: int,
    batch_size: int,
    lr: float,
    schedule: str,
    device: str,
    workers: int,
    noise: bool,
    seed: int,
    resume: bool,
    max_minutes: float | None,
    width: int,
    init_weights: tuple[Path, ...],
) -> None:
    """Train a BLOS-BEV variant on a store (checkpoint and log every epoch).

    \b
    Example (CPU, a few minutes, on the stores `sdprep demo` writes):
      sdprep train --store sdprep-demo/mini_train.zarr --val-store sdprep-demo/mini_val.zarr \\
        --model concat --width 16 --batch-size 8 --lr 2e-3 --max-minutes 5 --out runs/concat
    """
    from sdprep.bev.train import TrainConfig
    from sdprep.bev.train import train as run

    cfg = TrainConfig(
        store=store,
        out=out_dir,
        variant=variant,  # type: ignore[arg-type]
        val_store=val_store,
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        schedule=schedule,
        device=device,
        workers=workers,
        noise=noise,
        seed=seed,
        resume=resume,
        max_minutes=max_minutes,
        width=width,
        init_weights=init_weights,
    )
    import os

    run(cfg, log=click.echo)
    if int(os.environ.get("RANK", "0")) == 0:  # under torchrun only rank 0 writes
        click.echo(f"wrote {out_dir / 'checkpoint.pt'} and {out_dir / 'log.jsonl'}")


@click.command()
@click.option("--store", type=click.Path(path_type=Path), required=True, help="Store to evaluate on.")
@click.option("--checkpoint", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option(
    "--noise", is_flag=True, help="Fixed, seeded per-sample SD shifts (the paper's robustness test)."
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--out",
    "out_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table as JSON.",
)
@handle_errors
def evaluate(store: Path, checkpoint: Path, noise: bool, seed: int, out_file: Path | None) -> None:
    """IoU per class and distance band (0-50, 50-100, 100-150, 150-200 m) and the mean."""
    from sdprep.bev.metrics import format_table
    from sdprep.bev.train import evaluate as run

    result = run(store, checkpoint, out_file, noise=noise, seed=seed)
    click.echo(f"{result['variant']} on {store}" + (f" with SD noise (seed {seed})" if noise else ""))
    click.echo(format_table(result["iou"]))
