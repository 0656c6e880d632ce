"""``sdprep rasterize``: ego-centred SD tiles and GT masks into a zarr v3 store."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from sdprep_cli.options import dataset_option, handle_errors


@click.command()
@dataset_option
@click.option(
    "--dataroot",
    type=click.Path(path_type=Path),
    required=True,
    help="nuScenes dataroot (tables + maps/expansion) or av2 root holding <split>/<log_id>/.",
)
@click.option(
    "--version",
    "version",
    default="v1.0-mini",
    show_default=True,
    help="nuScenes table version (v1.0-mini, v1.0-trainval, v1.0-test).",
)
@click.option(
    "--split",
    default="mini_train",
    show_default=True,
    help="nuScenes: a devkit split of that version (mini_train, mini_val, train, val, test ...); "
    "av2: the dataroot's split folder (train, val, test).",
)
@click.option(
    "--split-file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="nuScenes: your own split, JSON {split: [scene names]} or one scene name a line.",
)
@click.option(
    "--align",
    "align_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="The folder `sdprep align --out` wrote (alignment/<city>.json, skeleton/<city>.parquet).",
)
@click.option(
    "--allow-missing-sd",
    is_flag=True,
    help="Write empty SD tiles for cities without an alignment instead of failing (recorded in the "
    "manifest and printed).",
)
@click.option(
    "--store", "store", type=click.Path(path_type=Path), required=True, help="The store, PATH.zarr."
)
@click.option(
    "--range",
    "tile_range",
    nargs=4,
    type=float,
    default=(-200.0, 200.0, -48.0, 48.0),
    show_default=True,
    metavar="XMIN XMAX YMIN YMAX",
    help="Tile range in the ego frame, metres.",
)
@click.option("--resolution", type=float, default=1.0, show_default=True, help="Metres per pixel.")
@click.option(
    "--sd-channels",
    default="road",
    show_default=True,
    help="Comma-separated: 'road' (every way) and/or road classes (motorway,trunk,primary,secondary,"
    "tertiary,minor,service).",
)
@click.option("--sd-width", type=float, default=2.0, show_default=True, help="SD road line width, metres.")
@click.option(
    "--divider-width",
    type=float,
    default=2.0,
    show_default=True,
    help="GT line width (dividers, boundaries), metres (2 m = the devkit's 2 px at 1 m/px).",
)
@click.option(
    "--sd-margin",
    type=int,
    default=0,
    show_default=True,
    help="Extra SD pixels on every side, for shift / rotation noise augmentation.",
)
@click.option("--shard-size", type=int, default=64, show_default=True, help="Samples per shard file.")
@click.option(
    "--stride", type=int, default=1, show_default=True, help="av2: keep every N-th pose (10 Hz logs)."
)
@click.option("--workers", type=int, default=1, show_default=True, help="Local worker processes.")
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="A dask.distributed scheduler (tcp://host:8786); the store must be on a shared file system.",
)
@click.option("--resume", is_flag=True, help="Complete an interrupted store of the same configuration.")
@handle_errors
def rasterize(
    dataset: str,
    dataroot: Path,
    version: str,
    split: str,
    split_file: Path | None,
    align_dir: Path | None,
    allow_missing_sd: bool,
    store: Path,
    tile_range: tuple[float, float, float, float],
    resolution: float,
    sd_channels: str,
    sd_width: float,
    divider_width: float,
    sd_margin: int,
    shard_size: int,
    stride: int,
    workers: int,
    scheduler: str | None,
    resume: bool,
) -> None:
    """Rasterize ego-centred SD tiles (OSM) and GT masks (HD map) of a split into a zarr v3 store.

    \b
    GT channels: nuScenes lane, road_segment, lane_divider, road_divider;
                 av2 drivable_area, road_boundary, lane, lane_divider.
    Output bytes do not depend on --workers / --scheduler; an interrupted run (even kill -9)
    completes with --resume without redoing finished shards.

    \b
    Example:
      sdprep rasterize --dataset nuscenes --dataroot /data/nuscenes --version v1.0-trainval \\
                       --split train --align align/ --store train.zarr --workers 8
    """
    from tqdm import tqdm

    from sdprep.frames import TileSpec
    from sdprep.raster.job import RasterConfig
    from sdprep.raster.job import rasterize as run

    tile = TileSpec(tile_range[0], tile_range[1], tile_range[2], tile_range[3], resolution)
    cfg = RasterConfig(
        dataset=dataset,  # type: ignore[arg-type]
        dataroot=dataroot,
        align_dir=align_dir,
        store=store,
        version=version,
        split=split,
        split_file=split_file,
        tile=tile,
        sd_channels=tuple(c.strip() for c in sd_channels.split(",")),
        sd_width_m=sd_width,
        divider_width_m=divider_width,
        sd_margin_px=sd_margin,
        shard_size=shard_size,
        frame_stride=stride,
        workers=workers,
        scheduler=scheduler,
        resume=resume,
        allow_missing_sd=allow_missing_sd,
    )
    bar = tqdm(unit="sample", desc="rasterize", disable=not sys.stderr.isatty(), file=sys.stderr)
    summary = run(cfg, progress=bar.update)
    bar.close()
    for line in summary.lines():
        click.echo(line)
