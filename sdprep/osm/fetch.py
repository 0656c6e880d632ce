"""Getting an extract for a city: its WGS84 bbox, the Overpass query, the osmium line, a download."""

from __future__ import annotations

import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

from sdprep.atomic import atomic_path
from sdprep.errors import InputFileError

LonLatBox = tuple[float, float, float, float]


def overpass_query(bbox: LonLatBox, timeout_s: int = 180) -> str:
    """An Overpass QL query for every way (and its nodes) in ``bbox``, as OSM XML."""
    lon0, lat0, lon1, lat1 = bbox
    return (
        f"[out:xml][timeout:{timeout_s}];\n"
        f'(way["highway"]({lat0:.6f},{lon0:.6f},{lat1:.6f},{lon1:.6f}););\n'
        "(._;>;);\nout meta;"
    )


def osmium_extract_command(
    bbox: LonLatBox, source: str = "REGION-latest.osm.pbf", out: str = "city.osm.pbf"
) -> str:
    """The ``osmium extract -b`` line that cuts ``bbox`` out of a regional file."""
    lon0, lat0, lon1, lat1 = bbox
    return f"osmium extract -b {lon0:.6f},{lat0:.6f},{lon1:.6f},{lat1:.6f} {source} -o {out}"


def download_overpass(url: str, bbox: LonLatBox, out: Path, timeout_s: float = 300.0) -> int:
    """POST the query for ``bbox`` to the Overpass endpoint ``url``; write the answer to ``out`` atomically.

    Returns the number of bytes written. Raises :class:`InputFileError` when the endpoint cannot be
    reached or does not answer with OSM XML.
    """
    data = urllib.parse.urlencode({"data": overpass_query(bbox)}).encode()
    request = urllib.request.Request(url, data=data, headers={"User-Agent": "sdprep"})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:  # noqa: S310 (user-given URL)
            body = response.read()
    except (urllib.error.URLError, OSError) as exc:
        raise InputFileError(f"could not download from {url} ({exc}): check the URL and the network") from exc
    if b"<osm" not in body[:2000]:
        raise InputFileError(f"{url} did not answer with OSM XML (first bytes: {body[:80]!r})")
    with atomic_path(Path(out)) as tmp:
        tmp.write_bytes(body)
    return len(body)
