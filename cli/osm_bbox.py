"""``sdprep osm-bbox``: which extract a city needs, and how to get it."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import city_option, config_option, dataset_option, handle_errors

from sdprep.align.config import AlignConfig


@click.command(name="osm-bbox")
@dataset_option
@city_option
@config_option(
    "--margin", config=AlignConfig, field="margin_m", type=float, help="Metres around the map's extent."
)
@click.option(
    "--dataroot",
    type=click.Path(path_type=Path),
    default=None,
    help="av2 only: the root whose log map archives define the city's area.",
)
@click.option(
    "--download",
    "url",
    default=None,
    metavar="URL",
    help="Fetch the extract from this Overpass API endpoint (needs a network).",
)
@click.option(
    "--out",
    "out_file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Where --download writes the extract (default: <city>.osm).",
)
@handle_errors
def osm_bbox(
    dataset: str, city: str, margin: float, dataroot: Path | None, url: str | None, out_file: Path | None
) -> None:
    """Print a city's WGS84 bbox (with margin), the Overpass query and the `osmium extract` line.

    \b
    Example:
      sdprep osm-bbox --city boston
      sdprep osm-bbox --city boston --download https://overpass.example/api/interpreter --out boston.osm
    """
    from sdprep.align.pipeline import lonlat_box
    from sdprep.datasets import get_adapter
    from sdprep.frames import projection_for
    from sdprep.osm.fetch import download_overpass, osmium_extract_command, overpass_query

    adapter = get_adapter(dataset)
    city_rec = adapter.city(city)
    surface = None
    if dataroot is not None and not adapter.fixed_canvas:
        surface = adapter.road_surface(dataroot, city_rec.name)
    region = adapter.map_box(city_rec, surface, margin)
    bbox = lonlat_box(projection_for(city_rec), region)
    click.echo(
        f"{city_rec.name}: lon {bbox[0]:.6f}..{bbox[2]:.6f}, lat {bbox[1]:.6f}..{bbox[3]:.6f} "
        f"(map extent plus {margin:.0f} m)"
    )
    click.echo("")
    click.echo("Overpass query:")
    click.echo(overpass_query(bbox))
    click.echo("")
    click.echo("From a regional extract:")
    click.echo("  " + osmium_extract_command(bbox, out=f"{city_rec.name}.osm.pbf"))
    if url is not None:
        target = out_file or Path(f"{city_rec.name}.osm")
        n = download_overpass(url, bbox, target)
        click.echo("")
        click.echo(f"downloaded {n} bytes to {target}")
