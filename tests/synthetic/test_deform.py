"""The injected smooth deformation of generated worlds: recorded, invertible, placed independently."""

from __future__ import annotations

import numpy as np
import osmium
import pytest
import shapely
from pyproj import Proj, Transformer

from sdprep.errors import ConfigError
from sdprep.frames.cities import nuscenes_city
from sdprep.synthetic import Deformation, DeformationField, Misalignment, WorldConfig, build_world
from sdprep.synthetic.network import make_network
from sdprep.synthetic.world import DEFAULT_WORLD_ORIGIN_M


def _cfg(deformation=None):
    return WorldConfig(
        seed=3,
        n_scenes=2,
        keyframes_per_scene=2,
        image_width_px=64,
        misalignment=Misalignment(5.0, 3.0, 0.5),
        deformation=deformation or Deformation(),
        osm_formats=("osm",),
    )


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("deform")
    plain = build_world(_cfg(), root / "plain")
    deformed = build_world(_cfg(Deformation(max_shift_m=5.0, scale_m=400.0)), root / "deformed")
    return plain, deformed


def test_deformation_is_recorded_and_moves_only_osm(worlds):
    plain, deformed = worlds
    assert "deformation" not in plain.truth
    rec = deformed.truth["deformation"]
    assert rec["model"] == "waves" and rec["max_shift_m"] == 5.0 and len(rec["components"]) == 3
    hd = "nuscenes/maps/expansion/boston-seaport.json"
    assert (plain.root / hd).read_bytes() == (deformed.root / hd).read_bytes()
    assert plain.truth["scenes"] == deformed.truth["scenes"]
    assert (plain.root / "osm/boston-seaport.osm").read_bytes() != (
        deformed.root / "osm/boston-seaport.osm"
    ).read_bytes()
    # densified: OSM ways follow the deformation between the original vertices
    assert deformed.truth["osm_counts"]["nodes"] > 3 * plain.truth["osm_counts"]["nodes"]


def test_field_peaks_at_max_shift_and_inverts(worlds):
    _, deformed = worlds
    field = DeformationField.from_dict(deformed.truth["deformation"])
    x0, y0, x1, y1 = deformed.truth["hd_extent_m"]
    gx, gy = np.meshgrid(np.linspace(x0, x1, 300), np.linspace(y0, y1, 240))
    p = np.column_stack([gx.ravel(), gy.ravel()])
    assert np.linalg.norm(field.displacement(p), axis=1).max() == pytest.approx(5.0, abs=0.05)
    y = field.inverse_apply(p)
    assert np.abs(y + field.displacement(y) - p).max() < 1e-9
    assert DeformationField.from_dict(field.to_dict()).to_dict() == field.to_dict()


def test_osm_nodes_land_on_the_road_centres_once_both_recorded_corrections_are_applied(worlds):
    """pyproj EPSG:3857 / k, then refinement_true, then the recorded D -> the network's centrelines."""
    _, world = worlds
    city = nuscenes_city(world.city)
    fp = osmium.FileProcessor(str(world.osm_paths[0])).with_locations()
    lonlat = np.array(
        [
            (n.lon, n.lat)
            for obj in fp
            if obj.is_way() and obj.tags.get("highway") in {"primary", "secondary", "tertiary", "residential"}
            for n in obj.nodes
        ]
    )
    to3857 = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    ox, oy = to3857.transform(city.origin_lon, city.origin_lat)
    px, py = to3857.transform(lonlat[:, 0], lonlat[:, 1])
    k = Proj("EPSG:3857").get_factors(city.origin_lon, city.origin_lat).meridional_scale
    p = Misalignment(**world.truth["refinement_true"]).apply(np.column_stack([px - ox, py - oy]) / k)
    field = DeformationField.from_dict(world.truth["deformation"])
    p_true = p + field.displacement(p)
    network = make_network(DEFAULT_WORLD_ORIGIN_M[city.name], np.random.default_rng(3), 900.0)
    centrelines = shapely.union_all([r.line for r in network.osm_roads()])
    d_true = shapely.distance(centrelines, shapely.points(p_true))
    d_similarity_only = shapely.distance(centrelines, shapely.points(p))
    assert np.median(d_true) < 0.05 and np.max(d_true) < 0.1
    assert np.median(d_similarity_only) > 0.5


def test_bad_deformations_are_refused():
    with pytest.raises(ConfigError, match="max_shift_m"):
        Deformation(max_shift_m=-1.0)
    with pytest.raises(ConfigError, match="scale_m"):
        Deformation(max_shift_m=2.0, scale_m=5.0)
    with pytest.raises(ConfigError, match="model"):
        Deformation(max_shift_m=2.0, model="twist")  # type: ignore[arg-type]
