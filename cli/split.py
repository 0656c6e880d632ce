"""``sdprep split``: the geographic leakage of a split pair, and a geographically disjoint pair."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import dataset_option, default_of, handle_errors

from sdprep.splits.config import SplitConfig


@click.command()
@dataset_option
@click.option(
    "--dataroot",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="nuScenes: the folder holding <version>/; av2: the folder of logs or of split folders.",
)
@click.option(
    "--version",
    default=default_of(SplitConfig, "version"),
    show_default=True,
    help="nuScenes table version (ignored for av2).",
)
@click.option(
    "--train", default=None, help="Official split to report as train (default: mini_train / train)."
)
@click.option("--val", default=None, help="Official split to report as val (default: mini_val / val).")
@click.option(
    "--pair",
    "pair_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also report the train / val of this split file (one `sdprep split` wrote).",
)
@click.option(
    "--lilja",
    type=click.Path(dir_okay=False, path_type=Path),
    multiple=True,
    help="Lilja et al.'s geographical-splits file(s) (.pkl, or <split>.txt; repeatable): "
    "reported, and written to --out as an sdprep split file.",
)
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the geographically disjoint pair (or the --lilja pair) here, for rasterize --split-file.",
)
@click.option(
    "--min-distance",
    "min_distance_m",
    type=float,
    default=default_of(SplitConfig, "min_distance_m"),
    show_default=True,
    help="No val keyframe within this distance (m) of a train keyframe.",
)
@click.option(
    "--val-share",
    type=float,
    default=default_of(SplitConfig, "val_share"),
    show_default=True,
    help="Target share of each city's keyframes in val.",
)
@click.option(
    "--seed",
    type=int,
    default=default_of(SplitConfig, "seed"),
    show_default=True,
    help="Seed of the disjoint pair (same seed, same keyframes: same pair).",
)
@click.option(
    "--stride",
    "frame_stride",
    type=int,
    default=default_of(SplitConfig, "frame_stride"),
    show_default=True,
    help="av2: keep every n-th pose (5: 2 Hz, nuScenes' keyframe rate).",
)
@handle_errors
def split(**kw: object) -> None:
    """Report the geographic leakage of a train / val pair and write a geographically disjoint one.

    \b
    Leakage: per city, the share of val keyframes within 5, 10 and 50 m of a train keyframe.
    The disjoint pair keeps scenes (nuScenes) or logs (av2) whole, has no val keyframe within
    --min-distance of a train keyframe, and is what `sdprep rasterize --split-file` reads.

    \b
    Example:
      sdprep split --dataroot /data/nuscenes --version v1.0-trainval --out geo_split.json
      sdprep rasterize ... --split train --split-file geo_split.json --store train.zarr
    """
    from sdprep.splits.run import run_split

    report = run_split(SplitConfig(**kw))  # type: ignore[arg-type]
    for line in report.lines():
        click.echo(line)
