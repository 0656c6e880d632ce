"""The root ``sdprep`` group: version, logging, and one subcommand per pipeline stage.

The group is lazy (click's documented ``LazyGroup`` pattern, as thin as rasterio's ``rio``): it knows
each command's name, module and one-line help from :data:`COMMANDS`, lists them in ``sdprep --help``
from that table alone and imports a command's module only when the command is run (or asked for its
own ``--help``). So ``sdprep --help`` loads click and nothing of the library (``tests/cli`` holds it to
that by the modules it loads). Adding a command is one row of :data:`COMMANDS`.
"""

from __future__ import annotations

import importlib
from typing import Final

import click
from sdprep_cli.options import configure_logging

from sdprep import __version__

#: name -> ("module:attribute" of its click command, the one line ``sdprep --help`` shows), in the
#: order of the pipeline.
COMMANDS: Final[dict[str, tuple[str, str]]] = {
    "osm-bbox": ("sdprep_cli.osm_bbox:osm_bbox", "a city's extract: bbox, Overpass query, osmium line"),
    "align": ("sdprep_cli.align:align", "OSM extract -> the dataset's map frame, with measured residuals"),
    "rasterize": ("sdprep_cli.rasterize:rasterize", "ego-centred SD tiles + GT masks -> zarr v3 store"),
    "verify": ("sdprep_cli.verify:verify", "overlay PNGs, alignment metrics, store integrity"),
    "split": ("sdprep_cli.split:split", "geographic leakage of a train / val pair; a disjoint pair"),
    "train": ("sdprep_cli.train:train", "BLOS-BEV training from the store"),
    "evaluate": ("sdprep_cli.evaluate:evaluate", "IoU per class and distance band"),
    "export": ("sdprep_cli.export:export", "MapTRv2 info files: GT vectors + the aligned SD prior"),
    "demo": ("sdprep_cli.demo:demo", "all of it on a synthetic world, offline"),
}


def load_command(name: str) -> click.Command:
    """The click command of row ``name`` of :data:`COMMANDS` (its module imported now)."""
    module, _, attribute = COMMANDS[name][0].partition(":")
    command = getattr(importlib.import_module(module), attribute)
    if not isinstance(command, click.Command) or command.name != name:
        raise TypeError(f"{COMMANDS[name][0]} is not the click command {name!r}")
    return command


class LazyGroup(click.Group):
    """A group whose commands are the rows of :data:`COMMANDS`, each imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        """The command names, in the table's (pipeline) order."""
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        """The command ``cmd_name`` (its module imported), or None for an unknown name."""
        return load_command(cmd_name) if cmd_name in COMMANDS else None

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The "Commands" section of ``sdprep --help`` from the table, without importing a command."""
        with formatter.section("Commands"):
            formatter.write_dl([(name, text) for name, (_, text) in COMMANDS.items()])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sdprep")
@click.option("-v", "--verbose", count=True, help="More log output (repeat for debug).")
@click.option("-q", "--quiet", count=True, help="Less log output.")
def cli(verbose: int, quiet: int) -> None:
    """Prepare OpenStreetMap SD-map priors for BEV segmentation (BLOS-BEV) on nuScenes and Argoverse 2.

    The commands below, in pipeline order; run `sdprep COMMAND --help` for each command's options.
    """
    configure_logging(verbose, quiet)


if __name__ == "__main__":
    cli()
