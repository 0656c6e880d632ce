"""The city registry against independent sources: pyproj (EPSG:3857, UTM) and av2's own conversion.

The published map origins below are the nuScenes map expansion's (docs/contract.md section 2). They
are inputs to pyproj here, never compared with themselves: a wrong origin, k, zone or axis order in
sdprep moves every expected point.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Proj, Transformer

from sdprep.errors import SdprepError, UnknownCityError
from sdprep.frames import AV2_CITY_CODES, av2_city, get_city, nuscenes_city, projection_for

# name -> (lat0, lon0) of the map frame's (0, 0), the nuScenes map expansion's published values.
PUBLISHED_ORIGINS = {
    "boston-seaport": (42.336849169438615, -71.05785369873047),
    "singapore-onenorth": (1.2882100868743724, 103.78475189208984),
    "singapore-hollandvillage": (1.2993652317780957, 103.78217697143555),
    "singapore-queenstown": (1.2782562240223188, 103.76741409301758),
}
WEB_MERCATOR = Proj("EPSG:3857")
TO_3857 = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
# map-frame test points (metres): the origin, along each axis, and inside every map's extent
MAP_POINTS_M = np.array([[0.0, 0.0], [1000.0, 0.0], [0.0, 1000.0], [1500.0, 1800.0], [-250.0, 40.0]])


@pytest.mark.parametrize(
    ("alias", "name"),
    [
        ("boston", "boston-seaport"),
        ("ONENORTH", "singapore-onenorth"),
        ("hollandvillage", "singapore-hollandvillage"),
        ("singapore_queenstown", "singapore-queenstown"),
    ],
)
def test_aliases(alias, name):
    assert nuscenes_city(alias).name == name


@pytest.mark.parametrize("name", sorted(PUBLISHED_ORIGINS))
def test_k_is_the_meridional_scale_of_epsg3857_from_pyproj(name):
    """k = 1/cos(lat0) is what EPSG:3857 stretches a metre by at the origin (pyproj's own factor)."""
    lat0, lon0 = PUBLISHED_ORIGINS[name]
    k_pyproj = WEB_MERCATOR.get_factors(lon0, lat0).meridional_scale
    city = nuscenes_city(name)
    assert city.mercator_scale == pytest.approx(k_pyproj, rel=1e-9)
    assert projection_for(city, "mercator").scale == pytest.approx(k_pyproj, rel=1e-9)
    # the contract's rounded values: 1.35282 in Boston, 1.00025 in Singapore
    assert city.mercator_scale == pytest.approx(1.35282 if name == "boston-seaport" else 1.00025, abs=1e-5)


@pytest.mark.parametrize("name", sorted(PUBLISHED_ORIGINS))
def test_map_frame_is_epsg3857_from_the_published_origin_over_k(name):
    """map = (EPSG:3857(p) - EPSG:3857(origin)) / k with pyproj doing every projection: both directions."""
    lat0, lon0 = PUBLISHED_ORIGINS[name]
    k = WEB_MERCATOR.get_factors(lon0, lat0).meridional_scale
    x0, y0 = TO_3857.transform(lon0, lat0)
    lon, lat = TO_3857.transform(
        x0 + k * MAP_POINTS_M[:, 0], y0 + k * MAP_POINTS_M[:, 1], direction="INVERSE"
    )
    proj = projection_for(nuscenes_city(name), "mercator")
    got_lat, got_lon = proj.map_to_wgs84(MAP_POINTS_M)
    # 1e-9 deg is 0.1 mm of latitude
    assert np.abs(got_lat - lat).max() < 1e-9 and np.abs(got_lon - lon).max() < 1e-9
    assert np.abs(proj.wgs84_to_map(lat, lon) - MAP_POINTS_M).max() < 1e-4
    assert (got_lat[0], got_lon[0]) == pytest.approx((lat0, lon0), abs=1e-12)


def _hand_utm_zone(lon_deg: float) -> int:
    """The UTM zone of a longitude: 6-degree bands from 180 W (no Norway / Svalbard exceptions here)."""
    return math.floor((lon_deg + 180.0) / 6.0) + 1


@pytest.mark.parametrize("code", AV2_CITY_CODES)
def test_av2_city_frame_is_utm_minus_the_av2_origin(code):
    """sdprep's WGS84 -> city frame against pyproj's EPSG:326xx and against av2's convert_gps_to_utm."""
    from av2.geometry import utm

    city_name = utm.CityName(code)
    lat0, lon0 = utm.CITY_ORIGIN_LATLONG_DICT[city_name]  # av2 keeps (lat, lon)
    zone = _hand_utm_zone(lon0)
    city = av2_city(code)
    assert city.utm_zone == zone

    # points 0-3 km north-east of the origin (and one south-west), in degrees
    lat = lat0 + np.array([0.0, 0.01, -0.02, 0.025])
    lon = lon0 + np.array([0.0, 0.015, -0.01, 0.03])
    to_utm = Transformer.from_crs("EPSG:4326", f"EPSG:{32600 + zone}", always_xy=True)
    e, n = to_utm.transform(lon, lat)
    e0, n0 = to_utm.transform(lon0, lat0)
    expected = np.column_stack([np.asarray(e) - e0, np.asarray(n) - n0])

    got = projection_for(city).wgs84_to_map(lat, lon)
    assert np.abs(got - expected).max() < 1e-6
    # av2's function takes (latitude, longitude) and returns (easting, northing)
    ea, na = utm.convert_gps_to_utm(lat, lon, city_name)
    ea0, na0 = utm.convert_gps_to_utm(lat0, lon0, city_name)
    assert np.abs(got - np.column_stack([ea - ea0, na - na0])).max() < 1e-6
    # and back: city frame -> (lat, lon) in that order
    back_lat, back_lon = projection_for(city).map_to_wgs84(expected)
    assert np.abs(back_lat - lat).max() < 1e-9 and np.abs(back_lon - lon).max() < 1e-9


def test_av2_aliases():
    assert av2_city("pittsburgh").name == "PIT" and av2_city("pit").name == "PIT"
    assert get_city("av2", "Palo-Alto").name == "PAO"


def test_unknown_city_lists_known_names():
    with pytest.raises(UnknownCityError) as exc:
        get_city("nuscenes", "paris")
    msg = str(exc.value)
    assert "paris" in msg and "boston-seaport (boston)" in msg and "queenstown" in msg
    assert isinstance(exc.value, SdprepError) and isinstance(exc.value, KeyError)
    with pytest.raises(UnknownCityError, match="PIT"):
        get_city("av2", "boston")
    with pytest.raises(UnknownCityError, match="known: nuscenes, av2"):
        get_city("kitti", "x")
