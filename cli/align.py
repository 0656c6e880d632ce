"""``sdprep align``: OSM extract -> the dataset's map frame, with residuals against the HD map."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import city_option, dataset_option, handle_errors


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
@click.option(
    "--method",
    type=click.Choice(["mercator", "paper", "local", "naive"]),
    default="mercator",
    show_default=True,
    help="nuScenes projection: mercator = EPSG:3857 / (1/cos lat0) (exact k); paper = the BLOS-BEV "
    "paper's constants (1.35 Boston, 1.0 Singapore); local = true metres on the WGS84 ellipsoid; "
    "naive = 3857 metres as map metres (k = 1, a baseline to compare against). "
    "av2 always uses UTM.",
)
@click.option(
    "--refine/--no-refine",
    default=False,
    show_default=True,
    help="Estimate the residual offset / rotation / scale of OSM against the HD road surface and apply "
    "it when it is within bounds and improves the residual.",
)
@click.option(
    "--max-shift", type=float, default=30.0, show_default=True, help="Refinement bound on |t|, metres."
)
@click.option(
    "--max-yaw", type=float, default=2.0, show_default=True, help="Refinement bound on |yaw|, degrees."
)
@click.option(
    "--max-scale", type=float, default=0.01, show_default=True, help="Refinement bound on |scale - 1|."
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
    max_shift: float,
    max_yaw: float,
    max_scale: float,
    out_dir: Path,
) -> None:
    """Import an OSM extract, place it in a city's map frame and measure how well it fits.

    The residual is the distance of OSM centreline points (every 2 m, junctions excluded) to the
    centre of the HD road surface across them: about 0 for a well aligned multi-lane road. It is
    reported before and after --refine; a large one prints a warning.

    \b
    Example:
      sdprep align --dataset nuscenes --city boston --dataroot /data/nuscenes \\
                   --osm massachusetts-latest.osm.pbf --refine --out align/
    """
    from sdprep.align import AlignConfig, Bounds, align_city

    cfg = AlignConfig(
        dataset=dataset,
        city=city,
        dataroot=dataroot,
        osm=osm_path,
        out=out_dir,
        method=method,  # type: ignore[arg-type]
        refine=refine,
        bounds=Bounds(max_shift, max_yaw, max_scale),
    )
    result = align_city(cfg)
    for line in result.summary_lines():
        click.echo(line)
