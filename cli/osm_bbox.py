"""``sdprep osm-bbox``: which extract a city needs, and how to get it."""

from __future__ import annotations

from pathlib import Path

import click
from sdprep_cli.options import city_option, dataset_option, handle_errors


@click.command(name="osm-bbox")
@dataset_option
@city_option
@click.option(
    "--margin", type=float, default=300.0, show_default=True, help="Metres around the map's extent."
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
    from sdprep.align.pipeline import load_surface, lonlat_box, region_of
    from sdprep.errors import ConfigError
    from sdprep.frames import get_city, projection_for
    from sdprep.frames.cities import NuScenesCity
    from sdprep.osm.fetch import download_overpass, osmium_extract_command, overpass_query

    city_rec = get_city(dataset, city)
    if not isinstance(city_rec, NuScenesCity):
        if dataroot is None:
            raise ConfigError(
                "av2 cities have no fixed canvas: pass --dataroot so the log map archives define it"
            )
        region = region_of(city_rec, load_surface(city_rec, dataroot), margin)
    else:
        region = (-margin, -margin, city_rec.extent_m[0] + margin, city_rec.extent_m[1] + margin)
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
