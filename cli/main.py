"""The root ``sdprep`` group: version, logging, and one subcommand per pipeline stage."""

from __future__ import annotations

import click
from sdprep_cli.align import align
from sdprep_cli.demo import demo
from sdprep_cli.export import export
from sdprep_cli.options import configure_logging
from sdprep_cli.osm_bbox import osm_bbox
from sdprep_cli.rasterize import rasterize
from sdprep_cli.split import split
from sdprep_cli.train import evaluate, train
from sdprep_cli.verify import verify

from sdprep import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sdprep")
@click.option("-v", "--verbose", count=True, help="More log output (repeat for debug).")
@click.option("-q", "--quiet", count=True, help="Less log output.")
def cli(verbose: int, quiet: int) -> None:
    """Prepare OpenStreetMap SD-map priors for BEV segmentation (BLOS-BEV) on nuScenes and Argoverse 2.

    \b
    Pipeline:
      osm-bbox   the bbox / Overpass query / osmium line of a city's extract
      align      OSM extract -> the dataset's map frame, with measured residuals
      rasterize  ego-centred SD tiles + GT masks -> zarr v3 store
      verify     overlay PNGs, alignment metrics, store integrity
      split      geographic leakage of a train / val pair; a disjoint pair
      train      BLOS-BEV training from the store
      evaluate   IoU per class and distance band
      export     MapTRv2 info files: GT vectors + the aligned SD prior (export maptrv2)
      demo       all of it on a synthetic world, offline

    Run `sdprep COMMAND --help` for each command's options.
    """
    configure_logging(verbose, quiet)


cli.add_command(align)
cli.add_command(demo)
cli.add_command(osm_bbox)
cli.add_command(rasterize)
cli.add_command(verify)
cli.add_command(split)
cli.add_command(train)
cli.add_command(evaluate)
cli.add_command(export)


if __name__ == "__main__":
    cli()
