"""Map-frame projections: round trips, the k values, distances, against pyproj as the independent source."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod, Proj, Transformer

from sdprep.frames import NUSCENES_CITIES, av2_city, nuscenes_city, projection_for
from sdprep.frames.cities import AV2_CITY_CODES, WEB_MERCATOR_RADIUS_M

TO_3857 = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
SPHERE = Geod(a=WEB_MERCATOR_RADIUS_M, b=WEB_MERCATOR_RADIUS_M)  # the sphere EPSG:3857 assumes
WGS84 = Geod(ellps="WGS84")

unit = st.floats(0.0, 1.0, allow_nan=False)


@pytest.mark.parametrize("city", NUSCENES_CITIES, ids=lambda c: c.name)
@pytest.mark.parametrize("method", ["mercator", "paper", "local"])
@settings(max_examples=200, deadline=None)
@given(u=unit, v=unit)
def test_map_wgs84_map_round_trip_within_1mm(city, method, u, v):
    proj = projection_for(city, method)
    w, h = city.extent_m
    xy = np.array([[u * w, v * h]])
    lat, lon = proj.map_to_wgs84(xy)
    back = proj.wgs84_to_map(lat, lon)
    assert np.abs(back - xy).max() < 1e-3


@pytest.mark.parametrize("city", NUSCENES_CITIES, ids=lambda c: c.name)
@settings(max_examples=100, deadline=None)
@given(u=unit, v=unit)
def test_wgs84_map_wgs84_round_trip_within_1mm(city, u, v):
    proj = projection_for(city)
    lat0, lon0 = proj.map_to_wgs84(np.array([[0.0, 0.0]]))
    lat1, lon1 = proj.map_to_wgs84(np.array([city.extent_m]))
    lat = lat0 + u * (lat1 - lat0)
    lon = lon0 + v * (lon1 - lon0)
    lat2, lon2 = proj.map_to_wgs84(proj.wgs84_to_map(lat, lon))
    _, _, dist = WGS84.inv(lon, lat, lon2, lat2)
    assert float(np.max(dist)) < 1e-3


@pytest.mark.parametrize("code", AV2_CITY_CODES)
@settings(max_examples=50, deadline=None)
@given(u=unit, v=unit)
def test_av2_round_trip_within_1mm(code, u, v):
    city = av2_city(code)
    proj = projection_for(city)
    half_w, half_h = city.extent_m
    xy = np.array([[(2 * u - 1) * half_w, (2 * v - 1) * half_h]])
    back = proj.wgs84_to_map(*proj.map_to_wgs84(xy))
    assert np.abs(back - xy).max() < 1e-3


def test_boston_k_is_1_35282_and_singapore_1_00025():
    assert round(nuscenes_city("boston").mercator_scale, 5) == 1.35282
    for name in ("onenorth", "hollandvillage", "queenstown"):
        assert nuscenes_city(name).mercator_scale == pytest.approx(1.00025, abs=1e-5)
    assert nuscenes_city("boston").paper_scale == 1.35


@pytest.mark.parametrize("city", NUSCENES_CITIES, ids=lambda c: c.name)
def test_k_equals_pyproj_3857_stretch_over_sphere_geodesic(city):
    """k measured independently: EPSG:3857 metres (pyproj) per metre of geodesic on the 3857 sphere."""
    lat0, lon0 = city.origin_lat, city.origin_lon
    dlon = 0.001
    x0, y0 = TO_3857.transform(lon0 - dlon, lat0)
    x1, y1 = TO_3857.transform(lon0 + dlon, lat0)
    _, _, geo = SPHERE.inv(lon0 - dlon, lat0, lon0 + dlon, lat0)
    k_measured = math.hypot(x1 - x0, y1 - y0) / geo
    assert k_measured == pytest.approx(city.mercator_scale, rel=1e-6)


def test_projection_agrees_with_pyproj_epsg3857():
    city = nuscenes_city("boston")
    proj = projection_for(city)
    rng = np.random.default_rng(0)
    lat = city.origin_lat + rng.uniform(0, 0.02, 50)
    lon = city.origin_lon + rng.uniform(0, 0.035, 50)
    ox, oy = TO_3857.transform(city.origin_lon, city.origin_lat)
    px, py = TO_3857.transform(lon, lat)
    # k from pyproj (EPSG:3857's scale at the origin), not from the code under test
    k = Proj("EPSG:3857").get_factors(city.origin_lon, city.origin_lat).meridional_scale
    expected = np.column_stack([px - ox, py - oy]) / k
    assert np.abs(proj.wgs84_to_map(lat, lon) - expected).max() < 1e-4


@pytest.mark.parametrize("city", NUSCENES_CITIES, ids=lambda c: c.name)
@settings(max_examples=60, deadline=None)
@given(u=unit, v=unit, bearing=st.floats(0.0, 360.0), length=st.floats(500.0, 3000.0))
def test_map_distances_equal_geodesic_within_0_1_percent(city, u, v, bearing, length):
    """Over up to 3 km anywhere in the map, on the sphere that EPSG:3857 is defined on."""
    proj = projection_for(city)
    w, h = city.extent_m
    lat_a, lon_a = proj.map_to_wgs84(np.array([[u * w, v * h]]))
    lon_b, lat_b, _ = SPHERE.fwd(lon_a, lat_a, bearing, length)
    a = proj.wgs84_to_map(lat_a, lon_a)
    b = proj.wgs84_to_map(np.atleast_1d(lat_b), np.atleast_1d(lon_b))
    assert float(np.linalg.norm(b - a)) == pytest.approx(length, rel=1e-3)


def _ellipsoid_scale_errors(proj, xy):
    lat0, lon0 = proj.map_to_wgs84(np.array([xy]))
    errors = {}
    for name, bearing in (("east", 90.0), ("north", 0.0)):
        lon1, lat1, _ = WGS84.fwd(lon0, lat0, bearing, 1000.0)
        p1 = proj.wgs84_to_map(np.atleast_1d(lat1), np.atleast_1d(lon1))
        errors[name] = float(np.linalg.norm(p1 - proj.wgs84_to_map(lat0, lon0))) / 1000.0 - 1.0
    return errors


@pytest.mark.parametrize(
    ("name", "east", "north"), [("boston", -0.00137, 0.00238), ("onenorth", 0.0, 0.00674)]
)
def test_wgs84_ellipsoid_anisotropy_of_the_mercator_model_is_pinned(name, east, north):
    """EPSG:3857 is not conformal on the WGS84 ellipsoid (docs/frames.md): at the map centre, Boston
    reads -0.14 % east-west and +0.24 % north-south, Singapore +0.67 % north-south. Pinned here."""
    city = nuscenes_city(name)
    w, h = city.extent_m
    errors = _ellipsoid_scale_errors(projection_for(city, "mercator"), [w / 2, h / 2])
    assert errors["east"] == pytest.approx(east, abs=1e-4)
    assert errors["north"] == pytest.approx(north, abs=1e-4)


@pytest.mark.parametrize("city", NUSCENES_CITIES, ids=lambda c: c.name)
@settings(max_examples=40, deadline=None)
@given(u=unit, v=unit, bearing=st.floats(0.0, 360.0), length=st.floats(500.0, 3000.0))
def test_local_method_is_true_to_wgs84_geodesics_within_0_01_percent(city, u, v, bearing, length):
    proj = projection_for(city, "local")
    assert proj.scale == 1.0
    w, h = city.extent_m
    lat_a, lon_a = proj.map_to_wgs84(np.array([[u * w, v * h]]))
    lon_b, lat_b, _ = WGS84.fwd(lon_a, lat_a, bearing, length)
    a = proj.wgs84_to_map(lat_a, lon_a)
    b = proj.wgs84_to_map(np.atleast_1d(lat_b), np.atleast_1d(lon_b))
    assert float(np.linalg.norm(b - a)) == pytest.approx(length, rel=1e-4)
