"""The local correction: recovery of an injected deformation, no harm elsewhere, the record, real data."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree

from sdprep.align import AlignConfig, align_city, read_skeleton
from sdprep.align.local import GridField, LocalConfig, holdout_folds
from sdprep.align.pipeline import to_map_frame
from sdprep.align.register import Samples, measure, sample_lines
from sdprep.align.surface import CentreField
from sdprep.datasets import get_adapter
from sdprep.errors import ConfigError
from sdprep.frames import projection_for
from sdprep.osm import read_road_ways
from sdprep.records import AlignmentRecord
from sdprep.synthetic import Deformation, DeformationField, Misalignment, WorldConfig, build_world
from sdprep.synthetic.network import make_network
from sdprep.synthetic.world import DEFAULT_WORLD_ORIGIN_M

# a 5 m deformation of 640-960 m wavelength over a 900 m world, on top of a 5.8 m / 0.5 deg misalignment
DEFORMED = WorldConfig(
    seed=3,
    n_scenes=2,
    keyframes_per_scene=2,
    image_width_px=64,
    misalignment=Misalignment(5.0, 3.0, 0.5),
    deformation=Deformation(max_shift_m=5.0, scale_m=400.0),
    osm_formats=("osm.pbf",),
)


def _align(world, out, **kw):
    cfg = AlignConfig("nuscenes", world.city, world.dataroot, world.osm_paths[0], out, refine=True, **kw)
    return align_city(cfg)


@pytest.fixture(scope="module")
def deformed(tmp_path_factory):
    root = tmp_path_factory.mktemp("local")
    world = build_world(DEFORMED, root / "world")
    return world, _align(world, root / "align")


def test_local_field_removes_an_injected_deformation(deformed):
    _, result = deformed
    rec = result.record
    loc = rec.local
    assert loc is not None and loc.accepted, loc and loc.reason
    assert loc.residual_before_m.median > 1.0  # the city-wide similarity alone
    assert rec.residual_after_m.median <= 0.3 and rec.residual_after_m == loc.residual_after_m
    # the held-out residual is reported beside the fitted one, and is what chose the parameters
    assert loc.held_out_local_m.median <= 0.3 < loc.held_out_city_wide_m.median
    assert len(loc.candidates) == 12
    best = min(loc.candidates, key=lambda c: c.held_out_m.median)
    assert (best.cell_m, best.smoothness) == (loc.grid.cell_m, loc.smoothness)
    assert best.held_out_m == loc.held_out_local_m
    assert 2.0 < loc.max_shift_m <= LocalConfig().max_shift_m
    assert rec.warnings == ()
    c = rec.coverage
    assert c is not None and c.osm_points == c.on_hd_map + c.outside_hd_map and c.outside_hd_map > 100
    assert any("local correction (grid_bilinear) applied" in line for line in result.summary_lines())


def _observed_both_ways(points, normals, radius_m=60.0):
    """Points with roads of both directions within ``radius_m``: both components of d are measured there."""
    tree = cKDTree(points)
    smallest = [
        np.linalg.eigvalsh(normals[nb].T @ normals[nb] / len(nb))[0]
        for nb in tree.query_ball_point(points, radius_m)
    ]
    return np.asarray(smallest) > 0.1


def test_recovered_field_matches_the_injected_one(deformed):
    """At the OSM points on the HD map: recovered total correction vs refinement_true + the recorded D."""
    world, result = deformed
    rec = result.record
    adapter = get_adapter("nuscenes")
    city = adapter.city(world.city)
    ways, _ = read_road_ways(world.osm_paths[0])
    samples = sample_lines(to_map_frame(ways.geometry, projection_for(city)))
    q = samples.points
    sim, field = rec.refinement, GridField.from_record(rec.local.grid)
    recovered = field.apply(sim.apply(q))
    p_true = Misalignment(**world.truth["refinement_true"]).apply(q)
    truth = p_true + DeformationField.from_dict(world.truth["deformation"]).displacement(p_true)
    surface = adapter.road_surface(world.dataroot, city.name)
    b = surface.bounds
    centre = CentreField(surface, (b[0] - 60, b[1] - 60, b[2] + 60, b[3] + 60))
    normals = sim.rotate(samples.normals)
    _, sec = measure(centre, recovered, normals)
    on = sec.valid
    err = (recovered - truth)[on]
    across = np.sum(err * normals[on], axis=1)
    assert np.sqrt(np.mean(across**2)) < 0.5  # the component the HD map measures: every point
    both = _observed_both_ways(recovered[on], normals[on])
    assert both.mean() > 0.25
    assert np.sqrt(np.mean(np.sum(err[both] ** 2, axis=1))) < 0.5  # the whole vector where both are measured
    # the similarity alone leaves the deformation in place
    assert np.sqrt(np.mean(np.sum((sim.apply(q) - truth)[on] ** 2, axis=1))) > 1.0


def test_skeleton_follows_the_field_onto_the_true_centrelines(deformed):
    world, result = deformed
    skel = read_skeleton(result.skeleton_path)
    assert skel.meta["local"] == {"model": "grid_bilinear", "accepted": True}
    network = make_network(DEFAULT_WORLD_ORIGIN_M[world.city], np.random.default_rng(DEFORMED.seed), 900.0)
    hd_roads = [r for r in network.osm_roads() if r.in_hd_map]
    centrelines = shapely.union_all([r.line for r in hd_roads])
    x0, y0, x1, y1 = world.truth["hd_extent_m"]
    on_map = [g for g, name in zip(skel.ways.geometry, skel.ways.name, strict=True) if name != "Depot Lane"]
    xy = shapely.get_coordinates(np.asarray(on_map, dtype=object))
    inside = (xy[:, 0] > x0 + 30) & (xy[:, 0] < x1 - 30) & (xy[:, 1] > y0 + 30) & (xy[:, 1] < y1 - 30)
    assert np.median(shapely.distance(centrelines, shapely.points(xy[inside]))) < 0.3
    # densified where the field applies: every segment within the grid is <= 10 m
    seg = np.linalg.norm(np.diff(shapely.get_coordinates(on_map[0]), axis=0), axis=1)
    assert seg.max() <= 10.0 + 1e-6


def test_local_changes_nothing_much_on_an_undeformed_world(tmp_path):
    cfg = WorldConfig(
        seed=4, n_scenes=2, keyframes_per_scene=2, image_width_px=64,
        misalignment=Misalignment(6.0, -4.0, 0.4), osm_formats=("osm.pbf",),
    )  # fmt: skip
    rec = _align(build_world(cfg, tmp_path / "w"), tmp_path / "a").record
    loc = rec.local
    assert loc is not None and loc.grid.nx > 0 and loc.held_out_local_m.median is not None
    assert abs(loc.residual_after_m.median - loc.residual_before_m.median) <= 0.05
    assert abs(loc.held_out_local_m.median - loc.held_out_city_wide_m.median) <= 0.05
    assert loc.max_shift_m <= 0.1 and rec.residual_after_m.median < 0.05


def test_record_round_trips_and_old_records_stay_byte_identical(deformed):
    _, result = deformed
    rec = result.record
    doc = json.loads(result.record_path.read_text())
    newer = ["coverage", "local", "divider_offset_m"]  # optional keys, added in this order
    assert list(doc)[-3:] == newer
    assert AlignmentRecord.from_dict(doc) == rec and rec.to_dict() == doc
    old = {k: v for k, v in doc.items() if k not in newer}
    parsed = AlignmentRecord.from_dict(old)
    assert parsed.local is None and parsed.coverage is None and parsed.divider_offset_m is None
    assert json.dumps(parsed.to_dict(), indent=2) == json.dumps(old, indent=2)
    grid = doc["local"]["grid"]
    assert all(round(v, 3) == v for row in grid["dx_m"] + grid["dy_m"] for v in row)  # mm


def test_grid_field_is_bilinear_zero_outside_and_densifies_lines():
    dx = np.zeros((3, 3))
    dx[1, 1] = 1.0
    field = GridField(0.0, 0.0, 100.0, dx, np.zeros((3, 3)))
    pts = np.array([[100.0, 100.0], [50.0, 50.0], [150.0, 100.0], [-1.0, 50.0], [250.0, 100.0]])
    # hand computation: the centre control point's weight is 1, 1/4, 1/2, 0 (outside), 0 (outside)
    assert np.allclose(field.displacement(pts)[:, 0], [1.0, 0.25, 0.5, 0.0, 0.0])
    assert np.allclose(field.displacement(pts)[:, 1], 0.0)
    line = shapely.LineString([(0.0, 100.0), (200.0, 100.0)])
    moved = field.apply_to_geometry(
        np.array([line, shapely.LineString([(500, 0), (600, 0)])], dtype=object), 10.0
    )
    xy = shapely.get_coordinates(moved[0])
    assert len(xy) == 21 and np.allclose(xy[10], [101.0, 100.0]) and np.allclose(xy[0], [0.0, 100.0])
    assert len(shapely.get_coordinates(moved[1])) == 2  # outside the grid: untouched


def test_holdout_folds_alternate_pieces_along_each_part():
    along = np.arange(0.0, 500.0, 50.0)
    samples = Samples(
        np.zeros((20, 2)),
        np.zeros((20, 2)),
        np.repeat([0, 1], 10).astype(np.int64),
        np.concatenate([along, along]),
    )
    folds = holdout_folds(samples, 200.0)
    assert folds.tolist() == [0] * 4 + [1] * 4 + [0] * 2 + [1] * 4 + [0] * 4 + [1] * 2


def test_bad_local_options_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="unknown correction 'affine'"):
        AlignConfig("nuscenes", "boston", tmp_path, tmp_path / "x.osm", tmp_path, correction="affine")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="cell_sizes_m"):
        LocalConfig(cell_sizes_m=(5.0,))
    with pytest.raises(ConfigError, match="iterations"):
        LocalConfig(iterations=0)


def test_local_does_not_make_real_data_worse_on_held_out_points(shared_data, tmp_path):
    """Real av2 MIA drivable areas against P-MapNet's SD roads: no worse than the city-wide fit, held out."""
    root = tmp_path / "av2" / "train"
    root.mkdir(parents=True)
    for log in sorted((shared_data / "av2").glob("*-*-*-*-*")):
        (root / log.name).symlink_to(log.resolve())
    cfg = AlignConfig(
        "av2", "MIA", root.parent, shared_data / "osm" / "av2_MIA_sd.osm.gz", tmp_path / "a", refine=True
    )
    rec = align_city(cfg).record
    loc = rec.local
    assert loc is not None and loc.held_out_local_m.n > 200 and loc.held_out_city_wide_m.median is not None
    applied = loc.held_out_local_m.median if loc.accepted else loc.held_out_city_wide_m.median
    assert applied <= loc.held_out_city_wide_m.median
    if not loc.accepted:
        assert rec.residual_after_m == loc.residual_before_m  # the city-wide fit alone was applied
    # the extract covers far more than the HD map: that alone is no warning
    assert rec.coverage.outside_hd_map > rec.coverage.on_hd_map
    assert not any("lie on the HD map" in w for w in rec.warnings)
