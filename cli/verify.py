"""``sdprep verify``: is this store fit to train on? Checks, metrics, pictures."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import handle_errors


@click.command()
@click.option("--store", type=click.Path(path_type=Path), required=True, help="The store (PATH.zarr).")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Writes verify.json, samples/*.png, contact_sheet.png, overview_<city>.png.",
)
@click.option("--samples", type=int, default=8, show_default=True, help="Samples to draw.")
@click.option(
    "--metric-samples",
    type=int,
    default=500,
    show_default=True,
    help="Samples (seeded random) the metrics are computed on.",
)
@click.option(
    "--max-centre-offset",
    type=float,
    default=1.5,
    show_default=True,
    help="Fail above this median distance (m) of SD centrelines to the GT road centre.",
)
@click.option(
    "--max-centre-offset-p90",
    type=float,
    default=3.0,
    show_default=True,
    help="Fail above this p90 distance (m): an offset across some roads (others run along it) shows here.",
)
@click.option(
    "--min-centre-covered",
    type=float,
    default=0.6,
    show_default=True,
    help="Fail below this fraction of GT road-centre pixels within 3 m of an SD road.",
)
@click.option(
    "--min-on-road",
    type=float,
    default=0.6,
    show_default=True,
    help="Fail below this fraction of SD road pixels on GT road.",
)
@click.option(
    "--max-residual",
    type=float,
    default=1.0,
    show_default=True,
    help="Fail above this alignment residual median (m), from the manifest.",
)
@click.option(
    "--max-empty",
    type=float,
    default=0.2,
    show_default=True,
    help="Fail above this fraction of samples with an empty GT tile.",
)
@click.option("--no-figures", is_flag=True, help="Metrics and checks only.")
@handle_errors
def verify(
    store: Path,
    out_dir: Path,
    samples: int,
    metric_samples: int,
    max_centre_offset: float,
    max_centre_offset_p90: float,
    min_centre_covered: float,
    min_on_road: float,
    max_residual: float,
    max_empty: float,
    no_figures: bool,
) -> None:
    """Check a store: integrity, OSM-to-HD alignment per distance band, overlay PNGs.

    Exit status 0 when every check passes, 1 when one fails (each failing check is printed with its
    measured value and threshold), 2 when the store cannot be used.
    """
    from sdprep.verify import Thresholds, verify_store

    th = Thresholds(
        max_centre_offset, max_centre_offset_p90, min_centre_covered, min_on_road, max_residual, max_empty
    )
    report = verify_store(
        store, out_dir, samples=samples, metric_samples=metric_samples, thresholds=th, draw=not no_figures
    )
    for check in report.checks:
        click.echo(check.line())
    click.echo(
        f"wrote {out_dir / 'verify.json'}" + (f" and {len(report.figures)} PNGs" if report.figures else "")
    )
    if not report.passed:
        failed = sum(1 for c in report.checks if not c.passed)
        click.echo(f"{failed} check(s) failed", err=True)
        raise SystemExit(1)
