"""``sdprep export``: files for other projects' loaders; ``export maptrv2``: MapTRv2's info files."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from sdprep_cli.options import dataset_option, default_of, handle_errors

from sdprep.export.config import SD_MARGIN_M, MaptrExportConfig


@click.group()
def export() -> None:
    """Export the dataset's GT and the aligned SD prior in the files other projects' loaders read.

    \b
    Formats:
      maptrv2   MapTRv2's info .pkl (MapTR / MapTRv2 / M3TR and the SD-prior models built on them):
                its GT vectors (divider, ped_crossing, boundary, centerline) plus `sd_map`, the
                aligned OSM ways in the same frame with class, osm_id, oneway, lanes and the
                city's alignment residual (docs/maptrv2.md)

    \b
    Example:
      sdprep align --dataset nuscenes --city boston --dataroot data/nuscenes --osm boston.osm.pbf --out align/
      sdprep export maptrv2 --dataset nuscenes --dataroot data/nuscenes --version v1.0-trainval \\
                            --split val --align align/ --out data/nuscenes/nuscenes_map_infos_temporal_val.pkl
    """


@export.command("maptrv2")
@dataset_option
@click.option(
    "--dataroot",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="nuScenes dataroot (tables + maps/expansion) or av2 root holding <split>/<log_id>/. Paths in "
    "the file are this folder as given joined with each file's name (MapTRv2 runs from the folder "
    "above data/: give data/nuscenes).",
)
@click.option(
    "--version",
    default=default_of(MaptrExportConfig, "version"),
    show_default=True,
    help="nuScenes table version (v1.0-mini, v1.0-trainval, v1.0-test); ignored for av2.",
)
@click.option(
    "--split",
    default=default_of(MaptrExportConfig, "split"),
    show_default=True,
    help="nuScenes: a devkit split of that version (train, val, mini_train ...); av2: the split folder. "
    "One command (one file) per split.",
)
@click.option(
    "--split-file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Your own split: a file `sdprep split` wrote, or JSON {split: [scene names]} (docs/splits.md).",
)
@click.option(
    "--align",
    "align_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="The folder `sdprep align --out` wrote (alignment/<city>.json, the skeletons): the SD prior.",
)
@click.option(
    "--out",
    type=click.Path(dir_okay=True, path_type=Path),
    required=True,
    help="The info file to write (.pkl), atomically; MapTRv2's configs name it in ann_file.",
)
@click.option(
    "--pc-range",
    nargs=6,
    type=float,
    default=None,
    metavar="X0 Y0 Z0 X1 Y1 Z1",
    help="Point-cloud range, the GT patch, metres in the annotation frame. Default: MapTRv2's, "
    "nuScenes -15 -30 -2 15 30 2 (LiDAR frame, x right), av2 -30 -15 -5 30 15 3 (ego frame, x forward).",
)
@click.option(
    "--sd-range",
    nargs=4,
    type=float,
    default=None,
    metavar="X0 Y0 X1 Y1",
    help=f"Range the SD polylines are clipped to, same frame (multiples of 0.1 m). Default: the patch "
    f"grown by {SD_MARGIN_M:g} m on every side (nuScenes -25 -40 25 40).",
)
@click.option(
    "--sd-corruption",
    default=None,
    metavar="SPEC",
    help="Corrupt each sample's SD polylines before export: NAME:LEVEL[,NAME:LEVEL...][,seed=N][,mix], "
    "LEVEL 0-3, NAME one of the names `sdprep evaluate --help` lists (docs/contract.md section 5; "
    "docs/model.md, SD corruptions). Seeded: the same file every run.",
)
@click.option(
    "--seed",
    type=int,
    default=None,
    help="Seed of --sd-corruption where its SPEC has no seed= (default 0).",
)
@click.option("--json", "write_json", is_flag=True, help="Also write the file as JSON beside it (FILE.json).")
@click.option(
    "--stride",
    default=default_of(MaptrExportConfig, "frame_stride"),
    show_default=True,
    type=int,
    help="av2: keep every N-th pose (MapTRv2 takes every 10 Hz sweep).",
)
@click.option(
    "--max-sweeps",
    default=default_of(MaptrExportConfig, "max_sweeps"),
    show_default=True,
    type=int,
    help="nuScenes: LIDAR_TOP sweeps per info (MapTRv2's converter: 10).",
)
@click.option(
    "--can-bus",
    "can_bus_root",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="nuScenes: the folder holding can_bus/ (the CAN bus expansion). Default: the dataroot; "
    "without it can_bus is 18 zeros, and the metadata and the log say so.",
)
@click.option(
    "--figures",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Also write check figures here: GT vectors by class and the SD prior over its BEV raster.",
)
@click.option(
    "--figure-samples",
    default=default_of(MaptrExportConfig, "figure_samples"),
    show_default=True,
    type=int,
    help="How many samples --figures draws, spread over the split.",
)
@handle_errors
def maptrv2(
    dataset: str,
    dataroot: Path,
    version: str,
    split: str,
    split_file: Path | None,
    align_dir: Path,
    out: Path,
    pc_range: tuple[float, ...] | None,
    sd_range: tuple[float, float, float, float] | None,
    sd_corruption: str | None,
    seed: int | None,
    write_json: bool,
    stride: int,
    max_sweeps: int,
    can_bus_root: Path | None,
    figures: Path | None,
    figure_samples: int,
) -> None:
    """Write MapTRv2's info file of one split, with the aligned SD prior (`sd_map`) in each info.

    \b
    Each info holds MapTRv2's converter keys (token, prev, next, scene_token, frame_idx, timestamp,
    map_location, lidar_path, lidar2ego_*, ego2global_*, cams, sweeps, can_bus; av2: its av2
    converter's keys), `annotation` {divider, ped_crossing, boundary, centerline} in MapTRv2's frame
    (nuScenes: the LiDAR patch frame, x right, y forward; av2: the ego frame, x forward), and
    `sd_map` in the same frame. The .pkl holds only dicts, lists, strings, numbers and numpy arrays
    and loads with numpy 1 and 2; read it safely with sdprep.export.maptrv2.read_infos.

    \b
    Example:
      sdprep export maptrv2 --dataset nuscenes --dataroot data/nuscenes --version v1.0-trainval \\
                            --split train --align align/ \\
                            --out data/nuscenes/nuscenes_map_infos_temporal_train.pkl --figures check/
      sdprep export maptrv2 --dataset av2 --dataroot data/argoverse2/sensor --split val \\
                            --align align-av2/ --out data/argoverse2/sensor/av2_map_infos_val.pkl
    """
    from tqdm import tqdm

    from sdprep.export.maptrv2 import export_maptrv2

    cfg = MaptrExportConfig(
        dataset=dataset,
        dataroot=dataroot,
        align_dir=align_dir,
        out=out,
        version=version,
        split=split,
        split_file=split_file,
        pc_range=pc_range,
        sd_range_m=sd_range,
        sd_corruption=sd_corruption,
        sd_corruption_seed=seed,
        write_json=write_json,
        frame_stride=stride,
        max_sweeps=max_sweeps,
        can_bus_root=can_bus_root,
        figures=figures,
        figure_samples=figure_samples,
    )
    with tqdm(unit="sample", desc="export", disable=not sys.stderr.isatty(), file=sys.stderr) as bar:

        def _progress(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        summary = export_maptrv2(cfg, progress=_progress)
    click.echo(f"wrote {summary.out}: {summary.n_infos} infos ({dataset} {split})")
    counts = ", ".join(f"{k} {v}" for k, v in summary.instances.items())
    click.echo(f"  GT instances: {counts}; SD polylines {summary.sd_polylines}")
    if summary.json_out is not None:
        click.echo(f"  JSON: {summary.json_out}")
    for note in summary.notes:
        click.echo(f"  {note}")
    if summary.figures:
        click.echo(f"  figures: {len(summary.figures)} in {figures}")
