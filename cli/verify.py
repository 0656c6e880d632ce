"""``sdprep verify``: is this store fit to train on? Checks, metrics, pictures."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import click
from sdprep_cli.options import F, default_of, handle_errors

from sdprep.errors import ConfigError
from sdprep.verify.checks import DRAWN_SAMPLES, METRIC_SAMPLES, Thresholds, check_threshold

# option -> (the Thresholds field it sets, help); the defaults are the fields' defaults.
THRESHOLD_OPTIONS: Final[tuple[tuple[str, str, str], ...]] = (
    (
        "--max-shift",
        "max_sd_shift_m",
        "Fail above this consistent shift (m) of the SD roads against the GT road centres.",
    ),
    (
        "--max-centre-offset",
        "max_centre_offset_m",
        "Fail above this median distance (m) of SD centrelines to the GT road centre.",
    ),
    (
        "--max-centre-offset-p90",
        "max_centre_offset_p90_m",
        "Fail above this p90 distance (m): an offset across some roads (others run along it) shows here.",
    ),
    (
        "--min-centre-covered",
        "min_gt_centre_covered",
        "Fail below this fraction of GT road-centre pixels within 3 m of an SD road.",
    ),
    ("--min-on-road", "min_sd_on_road", "Fail below this fraction of SD road pixels on GT road."),
    ("--max-residual", "max_residual_m", "Fail above this alignment residual median (m), from the manifest."),
    ("--max-empty", "max_empty_fraction", "Fail above this fraction of samples with an empty GT tile."),
)


def _valid_threshold(ctx: click.Context, param: click.Parameter, value: float) -> float:
    try:
        check_threshold(str(param.name), value)
    except ConfigError as exc:
        raise click.BadParameter(str(exc)) from None
    return value


def threshold_options(fn: F) -> F:
    """One float option per :class:`Thresholds` field of :data:`THRESHOLD_OPTIONS`, in that order."""
    for flag, name, help_text in reversed(THRESHOLD_OPTIONS):
        fn = click.option(
            flag,
            name,
            type=float,
            default=default_of(Thresholds, name),
            show_default=True,
            callback=_valid_threshold,
            help=help_text,
        )(fn)
    return fn


@click.command()
@click.option(
    "--store",
    metavar="PATH|URL",
    required=True,
    help="The store (PATH.zarr, or a URL such as s3://bucket/train.zarr).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Writes verify.json, samples/*.png, contact_sheet.png, overview_<city>.png.",
)
@click.option("--samples", type=int, default=DRAWN_SAMPLES, show_default=True, help="Samples to draw.")
@click.option(
    "--metric-samples",
    type=int,
    default=METRIC_SAMPLES,
    show_default=True,
    help="Samples (seeded random) the metrics are computed on.",
)
@threshold_options
@click.option("--no-figures", is_flag=True, help="Metrics and checks only.")
@handle_errors
def verify(
    store: str, out_dir: Path, samples: int, metric_samples: int, no_figures: bool, **thresholds: Any
) -> None:
    """Check a store: integrity, OSM-to-HD alignment per distance band, overlay PNGs.

    Exit status 0 when every check passes, 1 when one fails (each failing check is printed with its
    measured value and threshold), 2 when the store cannot be used.
    """
    from sdprep.verify import verify_store

    report = verify_store(
        store,
        out_dir,
        samples=samples,
        metric_samples=metric_samples,
        thresholds=Thresholds(**thresholds),
        draw=not no_figures,
    )
    for check in report.checks:
        click.echo(check.line())
    for line in report.info_lines():
        click.echo(line)
    click.echo(
        f"wrote {out_dir / 'verify.json'}" + (f" and {len(report.figures)} PNGs" if report.figures else "")
    )
    if not report.passed:
        failed = sum(1 for c in report.checks if not c.passed)
        click.echo(f"{failed} check(s) failed", err=True)
        raise SystemExit(1)
