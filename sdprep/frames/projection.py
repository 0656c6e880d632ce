"""WGS84 <-> EPSG:3857 <-> dataset map frame.

nuScenes: the map frame is in true metres east/north of the map origin, whereas EPSG:3857
(spherical Web-Mercator) metres are stretched by k = 1/cos(lat). Two methods exist:

- ``mercator`` (default): map = (M(p) - M(origin)) / k0 with k0 = 1/cos(lat0), exact at the origin;
- ``paper``: the BLOS-BEV paper's procedure with its constants (k0 = 1.35 in Boston, 1.0 elsewhere);
- ``local``: a transverse Mercator on the WGS84 ellipsoid centred at the map origin (scale 1 there):
  true ground metres in every direction, where EPSG:3857 (spherical formulas on ellipsoidal
  coordinates) reads north-south distances 0.24 % long in Boston and 0.67 % long in Singapore
  (docs/frames.md). Not the default: docs/contract.md section 2 fixes ``mercator`` as the default;
- ``naive``: EPSG:3857 metres taken as map metres (k = 1), the mistake the paper's "1.35x" fixes in
  Boston; kept as a baseline that ``sdprep verify`` must flag.

All arithmetic is float64 relative to the origin (``M(p) - M(origin)`` is formed analytically, never
by subtracting two absolute Web-Mercator values of ~5e6 m), so city-scale coordinates keep
sub-micrometre precision.

Argoverse 2: the city frame is UTM minus the UTM of the city origin, through ``av2.geometry.utm``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Final, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sdprep.errors import ConfigError, MissingDependencyError
from sdprep.frames.cities import WEB_MERCATOR_RADIUS_M, Av2City, City, NuScenesCity

Method = Literal["mercator", "paper", "local", "naive"]
METHODS: Final[tuple[Method, ...]] = ("mercator", "paper", "local", "naive")

F64 = NDArray[np.float64]


def _as_f64(values: ArrayLike) -> F64:
    return np.asarray(values, dtype=np.float64)


def wgs84_to_mercator_offset(lat_deg: ArrayLike, lon_deg: ArrayLike, lat0_deg: float, lon0_deg: float) -> F64:
    """EPSG:3857 coordinates of (lat, lon) minus those of (lat0, lon0): (N, 2) float64, metres.

    Uses psi(lat) = asinh(tan(lat)) (the Mercator ordinate on the unit sphere) so that the difference
    is formed before scaling by the radius.
    """
    lat = np.radians(_as_f64(lat_deg))
    lon = np.radians(_as_f64(lon_deg))
    lat0, lon0 = np.radians(lat0_deg), np.radians(lon0_deg)
    dx = WEB_MERCATOR_RADIUS_M * (lon - lon0)
    dy = WEB_MERCATOR_RADIUS_M * (np.arcsinh(np.tan(lat)) - np.arcsinh(np.tan(lat0)))
    return np.stack([dx, dy], axis=-1)


def mercator_offset_to_wgs84(offset_m: ArrayLike, lat0_deg: float, lon0_deg: float) -> tuple[F64, F64]:
    """Inverse of :func:`wgs84_to_mercator_offset`: (N, 2) metres -> (lat_deg, lon_deg) arrays."""
    off = _as_f64(offset_m)
    psi = np.arcsinh(np.tan(np.radians(lat0_deg))) + off[..., 1] / WEB_MERCATOR_RADIUS_M
    lat = np.degrees(np.arctan(np.sinh(psi)))
    lon = lon0_deg + np.degrees(off[..., 0] / WEB_MERCATOR_RADIUS_M)
    return lat, lon


class CityProjection(Protocol):
    """Maps WGS84 to a city's map frame and back; ``scale`` is the k applied (1 for UTM)."""

    @property
    def scale(self) -> float:
        """The scale factor divided out of projected metres."""
        ...

    def wgs84_to_map(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> F64:
        """(N,) lat, lon in degrees -> (N, 2) float64, metres, map frame."""
        ...

    def map_to_wgs84(self, xy_m: ArrayLike) -> tuple[F64, F64]:
        """(N, 2) metres, map frame -> (lat_deg, lon_deg)."""
        ...


@dataclass(frozen=True)
class MercatorProjection:
    """nuScenes map frame from EPSG:3857: map = (M(p) - M(origin)) / scale."""

    origin_lat: float
    origin_lon: float
    scale: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(f"projection scale must be a positive number, got {self.scale!r}")

    def wgs84_to_map(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> F64:
        """(N,) lat, lon in degrees -> (N, 2) float64, metres, map frame."""
        return wgs84_to_mercator_offset(lat_deg, lon_deg, self.origin_lat, self.origin_lon) / self.scale

    def map_to_wgs84(self, xy_m: ArrayLike) -> tuple[F64, F64]:
        """(N, 2) metres, map frame -> (lat_deg, lon_deg)."""
        return mercator_offset_to_wgs84(_as_f64(xy_m) * self.scale, self.origin_lat, self.origin_lon)


@dataclass(frozen=True)
class LocalTransverseMercator:
    """True-metre map frame: transverse Mercator (WGS84 ellipsoid, k = 1) centred at the origin (pyproj)."""

    origin_lat: float
    origin_lon: float

    @property
    def scale(self) -> float:
        """Nothing is divided out: the projection is true to scale at the origin."""
        return 1.0

    @cached_property
    def _transformer(self) -> Any:
        from pyproj import Transformer

        crs = (
            f"+proj=tmerc +lat_0={self.origin_lat!r} +lon_0={self.origin_lon!r} +k=1 +x_0=0 +y_0=0 "
            "+ellps=WGS84 +units=m +no_defs"
        )
        return Transformer.from_crs("EPSG:4326", crs, always_xy=True)

    def wgs84_to_map(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> F64:
        """(N,) lat, lon in degrees -> (N, 2) float64, metres, map frame."""
        x, y = self._transformer.transform(_as_f64(lon_deg), _as_f64(lat_deg))
        return np.stack([np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)], axis=-1)

    def map_to_wgs84(self, xy_m: ArrayLike) -> tuple[F64, F64]:
        """(N, 2) metres, map frame -> (lat_deg, lon_deg)."""
        from pyproj.enums import TransformDirection

        xy = _as_f64(xy_m)
        lon, lat = self._transformer.transform(xy[..., 0], xy[..., 1], direction=TransformDirection.INVERSE)
        return np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64)


@dataclass(frozen=True)
class Av2UtmProjection:
    """Argoverse 2 city frame: UTM of ``city.utm_zone`` minus the UTM of the city origin (av2's own code)."""

    city: Av2City

    @property
    def scale(self) -> float:
        """UTM is conformal with scale ~0.9996-1.0004 in the cities; nothing is divided out."""
        return 1.0

    def wgs84_to_map(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> F64:
        """(N,) lat, lon in degrees -> (N, 2) float64, metres, city frame (via av2.geometry.utm)."""
        utm = _av2_utm()
        code = utm.CityName(self.city.name)
        east, north = utm.convert_gps_to_utm(_as_f64(lat_deg), _as_f64(lon_deg), code)
        east0, north0 = utm.convert_gps_to_utm(self.city.origin_lat, self.city.origin_lon, code)
        return np.stack([np.asarray(east) - east0, np.asarray(north) - north0], axis=-1).astype(np.float64)

    def map_to_wgs84(self, xy_m: ArrayLike) -> tuple[F64, F64]:
        """(N, 2) metres, city frame -> (lat_deg, lon_deg) (av2 returns (lat, lon) columns)."""
        utm = _av2_utm()
        pts = np.atleast_2d(_as_f64(xy_m))
        latlon = utm.convert_city_coords_to_wgs84(pts, utm.CityName(self.city.name))
        return latlon[:, 0].astype(np.float64), latlon[:, 1].astype(np.float64)


def _av2_utm() -> Any:
    try:
        from av2.geometry import utm
    except ImportError as exc:
        raise MissingDependencyError(
            "Argoverse 2 frames need the av2 package: run `make install` (see docs/install.md)"
        ) from exc
    return utm


def scale_for(city: NuScenesCity, method: Method) -> float:
    """The k that ``method`` divides EPSG:3857 metres by for ``city``."""
    if method == "mercator":
        return city.mercator_scale
    if method == "paper":
        return city.paper_scale
    if method in ("local", "naive"):
        return 1.0
    raise ConfigError(f"unknown alignment method {method!r}; known: {', '.join(METHODS)}")


def projection_for(city: City, method: Method = "mercator") -> CityProjection:
    """The projection from WGS84 to ``city``'s map frame by ``method`` (av2 cities always use UTM)."""
    if isinstance(city, NuScenesCity):
        if method == "local":
            return LocalTransverseMercator(city.origin_lat, city.origin_lon)
        return MercatorProjection(city.origin_lat, city.origin_lon, scale_for(city, method))
    return Av2UtmProjection(city)
