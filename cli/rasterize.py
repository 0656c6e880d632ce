"""``sdprep rasterize``: ego-centred SD tiles and GT masks into a zarr v3 store.

Each option's parameter is named after the :class:`~sdprep.raster.config.RasterConfig` field it sets
and takes that field's default; :meth:`RasterConfig.from_options` builds the run from them (the tile
from ``--range`` and ``--resolution``), so the mapping lives in the library.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
from sdprep_cli.options import config_option, dataset_option, default_of, handle_errors

from sdprep.raster.config import CAMERA_DECODES, CAMERA_STORAGES, SD_CLASS_CHANNELS, RasterConfig

Decorator = Callable[[Any], Any]
_DEFAULT_TILE = default_of(RasterConfig, "tile")  # the default tile grid


def _channel_list(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    """``--sd-channels a,b``: the names, in order; RasterConfig checks them against the known channels."""
    return tuple(c.strip() for c in value.split(","))


def _options(options: list[Decorator]) -> Decorator:
    """One decorator applying ``options`` (shown in ``--help`` in list order)."""

    def apply(fn: Any) -> Any:
        for option in reversed(options):
            fn = option(fn)
        return fn

    return apply


# What to read and where to write.
_SOURCE_OPTIONS: list[Decorator] = [
    click.option(
        "--dataroot",
        type=click.Path(path_type=Path),
        required=True,
        help="nuScenes dataroot (tables + maps/expansion) or av2 root holding <split>/<log_id>/.",
    ),
    click.option(
        "--version",
        "version",
        default=default_of(RasterConfig, "version"),
        show_default=True,
        help="nuScenes table version (v1.0-mini, v1.0-trainval, v1.0-test).",
    ),
    click.option(
        "--split",
        default=default_of(RasterConfig, "split"),
        show_default=True,
        help="nuScenes: a devkit split of that version (mini_train, mini_val, train, val, test ...); "
        "av2: the dataroot's split folder (train, val, test).",
    ),
    click.option(
        "--split-file",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        help="Your own split: a file `sdprep split` wrote (nuScenes scenes or sample tokens, av2 log ids; "
        "docs/splits.md), or for nuScenes JSON {split: [scene names]} or one scene name a line.",
    ),
    click.option(
        "--align",
        "align_dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=None,
        help="The folder `sdprep align --out` wrote (alignment/<city>.json, skeleton/<city>.parquet).",
    ),
    click.option(
        "--allow-missing-sd",
        is_flag=True,
        default=default_of(RasterConfig, "allow_missing_sd"),
        help="Write empty SD tiles for cities without an alignment instead of failing (recorded in the "
        "manifest and printed).",
    ),
    click.option(
        "--store",
        "store",
        metavar="PATH|URL",
        required=True,
        help="The store: a folder PATH.zarr, or an object-store URL such as s3://bucket/prefix/train.zarr "
        "(endpoint and credentials from the environment / ~/.aws, never options; docs/scale.md).",
    ),
]
# The tile grid and the channels burnt into it.
_TILE_OPTIONS: list[Decorator] = [
    click.option(
        "--range",
        "tile_range",
        nargs=4,
        type=float,
        default=(_DEFAULT_TILE.x_min_m, _DEFAULT_TILE.x_max_m, _DEFAULT_TILE.y_min_m, _DEFAULT_TILE.y_max_m),
        show_default=True,
        metavar="XMIN XMAX YMIN YMAX",
        help="Tile range in the ego frame, metres.",
    ),
    click.option(
        "--resolution",
        type=float,
        default=_DEFAULT_TILE.res_m_per_px,
        show_default=True,
        help="Metres per pixel.",
    ),
    click.option(
        "--sd-channels",
        default=",".join(default_of(RasterConfig, "sd_channels")),
        show_default=True,
        callback=_channel_list,
        help=f"Comma-separated: 'road' (every way) and/or road classes ({', '.join(SD_CLASS_CHANNELS)}).",
    ),
    config_option(
        "--sd-width",
        "sd_width_m",
        config=RasterConfig,
        field="sd_width_m",
        type=float,
        help="SD road line width, metres.",
    ),
    config_option(
        "--divider-width",
        "divider_width_m",
        config=RasterConfig,
        field="divider_width_m",
        type=float,
        help="GT line width (dividers, boundaries), metres (2 m = the devkit's 2 px at 1 m/px).",
    ),
    config_option(
        "--sd-margin",
        "sd_margin_px",
        config=RasterConfig,
        field="sd_margin_px",
        type=int,
        help="Extra SD pixels on every side, for shift / rotation noise augmentation.",
    ),
]
# How the shards are rendered.
_RUN_OPTIONS: list[Decorator] = [
    config_option(
        "--shard-size",
        config=RasterConfig,
        field="shard_size",
        type=int,
        help="Samples per shard file.",
    ),
    config_option(
        "--stride",
        "frame_stride",
        config=RasterConfig,
        field="frame_stride",
        type=int,
        help="av2: keep every N-th pose (10 Hz logs).",
    ),
    config_option(
        "--workers",
        config=RasterConfig,
        field="workers",
        type=int,
        help="Local worker processes.",
    ),
    click.option(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="A dask.distributed scheduler (tcp://host:8786). Each worker opens the store itself: an "
        "object-store URL (s3://...) needs no shared disk, only the same endpoint and credentials on "
        "every worker; the HD-map and OSM layers are sent to each worker once.",
    ),
    click.option(
        "--resume",
        is_flag=True,
        default=default_of(RasterConfig, "resume"),
        help="Complete an interrupted store of the same configuration.",
    ),
    click.option(
        "--camera-cache/--no-camera-cache",
        default=default_of(RasterConfig, "camera_cache"),
        help="Store each camera image resized to the model's 128 x 352 input, so the Dataset decodes "
        "no JPEG. Default: when the samples have cameras and their images exist.",
    ),
    click.option(
        "--sd-vectors/--no-sd-vectors",
        default=default_of(RasterConfig, "sd_vectors"),
        show_default=True,
        help="Store each sample's SD polylines (the skeleton's ways clipped to the SD tile, ego frame, "
        "with road class, osm_id, oneway, lanes) beside the tiles (docs/rasterize.md).",
    ),
    click.option(
        "--camera-decode",
        type=click.Choice(CAMERA_DECODES),
        default=default_of(RasterConfig, "camera_decode"),
        show_default=True,
        help="How the camera cache decodes each JPEG: full (the reference: full decode, INTER_AREA), "
        "reduced_2/4/8 (libjpeg's scaled decode at 1/2, 1/4, 1/8 where that still covers the input, "
        "then INTER_AREA), or scaled (the smallest scale still covering twice the input, then "
        "INTER_LINEAR to twice the input and a 2 x 2 INTER_AREA: within 1 grey level of the "
        "reference and 2.8x faster on real nuScenes JPEGs, docs/model.md).",
    ),
    click.option(
        "--camera-storage",
        type=click.Choice(CAMERA_STORAGES),
        default=default_of(RasterConfig, "camera_storage"),
        show_default=True,
        help="How the camera cache stores each resized image: zstd (raw pixels, lossless) or jpeg95 "
        "(a JPEG of quality 95: several times fewer bytes; the comparison is in docs/model.md).",
    ),
]


@click.command()
@dataset_option
@_options(_SOURCE_OPTIONS)
@_options(_TILE_OPTIONS)
@_options(_RUN_OPTIONS)
@handle_errors
def rasterize(**options: Any) -> None:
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

    from sdprep.raster import rasterize as run

    cfg = RasterConfig.from_options(**options)
    with tqdm(unit="sample", desc="rasterize", disable=not sys.stderr.isatty(), file=sys.stderr) as bar:

        def _progress(n: int) -> None:
            bar.update(n)

        summary = run(cfg, progress=_progress)
    for line in summary.lines():
        click.echo(line)
