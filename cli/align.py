"""``sdprep align``: OSM extract -> the dataset's map frame, with residuals against the HD map."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import city_option, config_option, dataset_option, handle_errors

from sdprep.align.config import CORRECTIONS, AlignConfig, Bounds
from sdprep.frames.projection import METHODS


@click.command()
@dataset_option
@city_option
@click.option(
    "--dataroot",
    type=click.Path(path_type=Path),
    required=True,
    help="nuScenes dataroot (with maps/expansion/<map>.json) or av2 root holding <split>/<log_id>/map/.",
)
@click.option(
    "--osm",
    "osm_path",
    type=click.Path(path_type=Path),
    required=True,
    help="OSM extract: .osm, .osm.pbf, .osm.gz or .osm.bz2; a regional file is fine (only the city "
    "is kept). `sdprep osm-bbox` says which bbox to export.",
)
@config_option(
    "--method",
    config=AlignConfig,
    field="method",
    type=click.Choice(METHODS),
    help="nuScenes projection: mercator = EPSG:3857 / (1/cos lat0) (exact k); paper = the BLOS-BEV "
    "paper's constants (1.35 Boston, 1.0 Singapore); local = true metres on the WGS84 ellipsoid; "
    "naive = 3857 metres as map metres (k = 1, a baseline to compare against). "
    "av2 always uses UTM.",
)
@config_option(
    "--refine/--no-refine",
    config=AlignConfig,
    field="refine",
    help="Estimate the residual offset / rotation / scale of OSM against the HD road surface and apply "
    "it when it is within bounds and improves the residual.",
)
@config_option(
    "--correction",
    config=AlignConfig,
    field="correction",
    type=click.Choice(CORRECTIONS),
    help="What --refine fits: similarity = one offset / rotation / scale per city; local = that, then a "
    "smooth displacement field on top, applied where it lowers the residual of held-out OSM points "
    "(docs/align.md).",
)
@config_option(
    "--max-shift", config=Bounds, field="max_shift_m", type=float, help="Refinement bound on |t|, metres."
)
@config_option(
    "--max-yaw", config=Bounds, field="max_yaw_deg", type=float, help="Refinement bound on |yaw|, degrees."
)
@config_option(
    "--max-scale", config=Bounds, field="max_scale_dev", type=float, help="Refinement bound on |scale - 1|."
)
@config_option(
    "--margin",
    "margin_m",
    config=AlignConfig,
    field="margin_m",
    type=click.FloatRange(min=0),
    help="Metres beyond the HD map within which OSM ways are kept.",
)
@config_option(
    "--spacing",
    "spacing_m",
    config=AlignConfig,
    field="spacing_m",
    type=click.FloatRange(min=0, min_open=True),
    help="Metres between the OSM centreline points the residual is measured at.",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Align folder: writes alignment/<city>.json and skeleton/<city>.parquet (rasterize reads it).",
)
@handle_errors
def align(
    dataset: str,
    city: str,
    dataroot: Path,
    osm_path: Path,
    method: str,
    refine: bool,
    correction: str,
    max_shift: float,
    max_yaw: float,
    max_scale: float,
    margin_m: float,
    spacing_m: float,
    out_dir: Path,
) -> None:
    """Import an OSM extract, place it in a city's map frame and measure how well it fits.

    The residual is the distance of OSM centreline points (every --spacing m, junctions excluded) to the
    centre of the HD road surface across them: about 0 for a well aligned multi-lane road. It is
    reported before and after --refine; a large one prints a warning.

    \b
    Example:
      sdprep align --dataset nuscenes --city boston --dataroot /data/nuscenes \\
                   --osm massachusetts-latest.osm.pbf --refine --out align/
    """
    from sdprep.align import align_city

    cfg = AlignConfig(
        dataset=dataset,
        city=city,
        dataroot=dataroot,
        osm=osm_path,
        out=out_dir,
        method=method,  # type: ignore[arg-type]
        refine=refine,
        correction=correction,  # type: ignore[arg-type]
        bounds=Bounds(max_shift, max_yaw, max_scale),
        margin_m=margin_m,
        spacing_m=spacing_m,
    )
    result = align_city(cfg)
    for line in result.summary_lines():
        click.echo(line)
