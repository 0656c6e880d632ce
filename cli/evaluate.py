"""``sdprep evaluate``: the paper's IoU tables of a checkpoint on a store, or the merge of parts.

Choices and defaults come from :mod:`sdprep.bev.config` (importable without torch), which also checks
the two modes (:func:`~sdprep.bev.config.check_evaluate_mode`); the run and what rank 0 prints are
:func:`sdprep.bev.evaluate.evaluate`'s.
"""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import NOISE_BOUNDS, handle_errors, sd_corruption_option

from sdprep.bev.config import DEVICES, SD_NOISE_SEED, EvalOptions, check_evaluate_mode
from sdprep.frames.tile import DISTANCE_BANDS_M

_BANDS = ", ".join(f"{lo:g}-{hi:g}" for lo, hi in DISTANCE_BANDS_M) + " m"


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
    help=f"Fixed, seeded per-sample SD shifts ({NOISE_BOUNDS}; the paper's robustness test).",
)
@click.option(
    "--seed",
    type=int,
    default=SD_NOISE_SEED,
    show_default=True,
    help="Seed of the SD noise and of the SD corruptions (unless SPEC has seed=).",
)
@sd_corruption_option("Evaluate under a corrupted SD prior (the same draws for every model); e.g. delete:2.")
@click.option(
    "--robustness",
    is_flag=True,
    help="Also evaluate every corruption at levels 1, 2, 3 and print the robustness table: mean IoU per"
    " level and the score (corrupted / clean mean IoU, averaged over the levels; MapBench's form); the JSON"
    " holds each table's pixel counts under `robustness` (they --merge like the clean ones).",
)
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
    sd_corruption: str | None,
    robustness: bool,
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
      sdprep evaluate --store val.zarr --checkpoint C.pt --robustness --out robustness.json
    """
    # deferred: torch is an optional extra (the data-prep commands and every --help run without it)
    from sdprep.bev.evaluate import SampleRange
    from sdprep.bev.evaluate import evaluate as run
    from sdprep.bev.evaluate import merge_files as merge_json
    from sdprep.bev.metrics import format_table

    check_evaluate_mode(merge, merge_files, store, checkpoint, samples)
    if merge:
        result = merge_json(list(merge_files), out_file)
        click.echo(
            f"{result['variant']}: {len(merge_files)} evaluations merged, {result['n_samples']} samples"
        )
        click.echo(format_table(result["iou"]))
        return
    assert store is not None and checkpoint is not None  # check_evaluate_mode
    part = SampleRange.parse(samples) if samples is not None else None
    run(
        store,
        checkpoint,
        out_file,
        noise=noise,
        seed=seed,
        batch_size=batch_size,
        workers=workers,
        device=device,
        samples=part,
        log=click.echo,
        sd_corruption=sd_corruption,
        robustness=robustness,
    )
