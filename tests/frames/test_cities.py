from __future__ import annotations

import pytest

from sdprep.errors import SdprepError, UnknownCityError
from sdprep.frames import av2_city, get_city, nuscenes_city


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


def test_origins_match_spec():
    c = nuscenes_city("boston-seaport")
    assert (c.origin_lat, c.origin_lon) == (42.336849169438615, -71.05785369873047)


def test_av2_cities_come_from_av2_utm():
    from av2.geometry import utm

    for code in ("ATX", "DTW", "MIA", "PAO", "PIT", "WDC"):
        city = av2_city(code)
        assert city.utm_zone == utm.UTM_ZONE_MAP[utm.CityName(code)]
        assert (city.origin_lat, city.origin_lon) == utm.CITY_ORIGIN_LATLONG_DICT[utm.CityName(code)]
    assert av2_city("pittsburgh").name == "PIT"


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


def test_city_objects_are_frozen():
    c = nuscenes_city("boston")
    with pytest.raises(AttributeError):
        c.origin_lat = 0.0  # type: ignore[misc]
