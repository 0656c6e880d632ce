"""The city registry: the four nuScenes maps and the six Argoverse 2 cities as frozen value objects.

A city is looked up by name or alias through :func:`get_city` (or the per-dataset helpers); nothing
else in sdprep compares city strings. Constants carry their source.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final, Literal

from sdprep.errors import MissingDependencyError, UnknownCityError

Dataset = Literal["nuscenes", "av2"]
DATASETS: Final[tuple[Dataset, ...]] = ("nuscenes", "av2")

# The EPSG:3857 sphere radius, the WGS84 semi-major axis (EPSG:7030), metres.
WEB_MERCATOR_RADIUS_M: Final[float] = 6378137.0


@dataclass(frozen=True)
class NuScenesCity:
    """A nuScenes map: map frame x east, y north, true metres, (0, 0) at the south-west origin.

    ``extent_m`` is the map's size (x, y) in metres, as the devkit's ``get_map_mask`` hard-codes it
    (nuscenes-devkit 1.2.0, ``map_api.py``). ``paper_scale`` is the constant the BLOS-BEV paper's
    procedure divides Web-Mercator metres by (its "1.35x" for Boston, 1.0 elsewhere).
    """

    name: str
    aliases: tuple[str, ...]
    origin_lat: float
    origin_lon: float
    extent_m: tuple[float, float]
    paper_scale: float
    dataset: Dataset = field(default="nuscenes", init=False)

    @property
    def mercator_scale(self) -> float:
        """K = 1/cos(lat0): how much EPSG:3857 stretches true metres at the map origin."""
        return 1.0 / math.cos(math.radians(self.origin_lat))


@dataclass(frozen=True)
class Av2City:
    """An Argoverse 2 city: city frame = UTM (``utm_zone``) minus the UTM of the city origin.

    Values come from ``av2.geometry.utm`` (``UTM_ZONE_MAP``, ``CITY_ORIGIN_LATLONG_DICT``).
    ``extent_m`` is a half-width around the origin that covers the city's logs (used for range
    checks and tests; av2 publishes no map canvas).
    """

    name: str
    aliases: tuple[str, ...]
    origin_lat: float
    origin_lon: float
    utm_zone: int
    extent_m: tuple[float, float] = (20_000.0, 20_000.0)
    dataset: Dataset = field(default="av2", init=False)


City = NuScenesCity | Av2City

# Origins: docs/contract.md section 2 (the map expansion's published origins). Extents: devkit map_dims.
NUSCENES_CITIES: Final[tuple[NuScenesCity, ...]] = (
    NuScenesCity(
        "boston-seaport", ("boston",), 42.336849169438615, -71.05785369873047, (2979.5, 2118.1), 1.35
    ),
    NuScenesCity(
        "singapore-onenorth", ("onenorth",), 1.2882100868743724, 103.78475189208984, (1585.6, 2025.0), 1.0
    ),
    NuScenesCity(
        "singapore-hollandvillage",
        ("hollandvillage",),
        1.2993652317780957,
        103.78217697143555,
        (2808.3, 2922.9),
        1.0,
    ),
    NuScenesCity(
        "singapore-queenstown", ("queenstown",), 1.2782562240223188, 103.76741409301758, (3228.6, 3687.1), 1.0
    ),
)
#: The city a command (``--city``) and a generated world use unless told otherwise.
DEFAULT_CITY: Final = NUSCENES_CITIES[0].name

# City codes of av2.geometry.utm.CityName (a tuple here so that errors can list them without av2).
AV2_CITY_CODES: Final[tuple[str, ...]] = ("ATX", "DTW", "MIA", "PAO", "PIT", "WDC")
_AV2_ALIASES: Final[dict[str, tuple[str, ...]]] = {
    "ATX": ("austin",),
    "DTW": ("detroit",),
    "MIA": ("miami",),
    "PAO": ("palo-alto",),
    "PIT": ("pittsburgh",),
    "WDC": ("washington",),
}


def _normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-")


def nuscenes_city(name: str) -> NuScenesCity:
    """The nuScenes map called ``name`` (full name or alias, case-insensitive)."""
    key = _normalise(name)
    for city in NUSCENES_CITIES:
        if key == city.name or key in city.aliases:
            return city
    raise UnknownCityError(f"unknown nuScenes city {name!r}; known: {_known('nuscenes')}")


def av2_city(name: str) -> Av2City:
    """The Argoverse 2 city called ``name`` (code such as ``PIT`` or alias such as ``pittsburgh``)."""
    key = _normalise(name)
    code = next(
        (c for c in AV2_CITY_CODES if key == c.lower() or key in _AV2_ALIASES[c]),
        None,
    )
    if code is None:
        raise UnknownCityError(f"unknown Argoverse 2 city {name!r}; known: {_known('av2')}")
    try:
        from av2.geometry import utm
    except ImportError as exc:
        raise MissingDependencyError(
            "Argoverse 2 cities need the av2 package: run `make install` (see docs/install.md)"
        ) from exc
    city_name = utm.CityName(code)
    lat, lon = utm.CITY_ORIGIN_LATLONG_DICT[city_name]
    return Av2City(code, _AV2_ALIASES[code], float(lat), float(lon), int(utm.UTM_ZONE_MAP[city_name]))


def get_city(dataset: str, name: str) -> City:
    """The city ``name`` of ``dataset`` (``nuscenes`` or ``av2``)."""
    lookup = _LOOKUP.get(dataset)
    if lookup is None:
        raise UnknownCityError(f"unknown dataset {dataset!r}; known: {', '.join(DATASETS)}")
    return lookup(name)


# The registry of each dataset's cities, by dataset name.
_LOOKUP: Final[dict[str, Callable[[str], City]]] = {"nuscenes": nuscenes_city, "av2": av2_city}


def _known(dataset: Dataset) -> str:
    names = {
        "nuscenes": [f"{c.name} ({'/'.join(c.aliases)})" for c in NUSCENES_CITIES],
        "av2": [f"{c} ({'/'.join(_AV2_ALIASES[c])})" for c in AV2_CITY_CODES],
    }
    return ", ".join(names[dataset])
