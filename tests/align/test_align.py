"""sdprep align on generated worlds: recovery of injected misalignments, residuals, outputs.

The local correction on top of the similarity: tests/align/test_local.py.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest
import shapely

from sdprep.align import AlignConfig, align_city, read_skeleton
from sdprep.errors import AlignmentError, ConfigError, InputFileError
from sdprep.records import AlignmentRecord, RefineState
from sdprep.schema import validate
from sdprep.synthetic import Misalignment, WorldConfig, build_world

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)


def small_world(tmp_path, city, mis=None, seed=0):
    mis = mis or Misalignment()
    cfg = WorldConfig(
        city=city,
        seed=seed,
        n_scenes=2,
        keyframes_per_scene=2,
        image_width_px=64,
        misalignment=mis,
        osm_formats=("osm.pbf",),
    )
    return build_world(cfg, tmp_path / "world")


def run(world, tmp_path, **kw):
    cfg = AlignConfig(
        dataset="nuscenes",
        city=world.city,
        dataroot=world.dataroot,
        osm=world.osm_paths[0],
        out=tmp_path / "align",
        **kw,
    )
    return align_city(cfg)


@pytest.mark.parametrize(
    ("city", "mis", "seed", "correction"),
    [
        ("boston", Misalignment(15.0, 0.0, 1.0), 1, "similarity"),
        ("boston", Misalignment(-8.0, 12.0, -0.7), 2, "local"),
        ("onenorth", Misalignment(10.0, -10.0, 0.8), 3, "similarity"),
        ("hollandvillage", Misalignment(-15.0, 3.0, -1.0), 4, "local"),
    ],
    ids=["boston-15m-1deg", "boston-14m-0.7deg", "onenorth-14m-0.8deg", "hollandvillage-15m-1deg"],
)
def test_refine_recovers_injected_misalignment(tmp_path, city, mis, seed, correction):
    world = small_world(tmp_path, city, mis, seed)
    result = run(world, tmp_path, refine=True, correction=correction)
    rec = result.record
    # the city-wide similarity is `refinement` either way; the local field is recorded beside it
    assert (rec.local is None) == (correction == "similarity")
    assert ("local" in json.loads(result.record_path.read_text())) == (correction == "local")
    ref = rec.refinement
    assert rec.refine.accepted, rec.refine.reason
    assert abs(ref.dx_m - mis.dx_m) < 0.3 and abs(ref.dy_m - mis.dy_m) < 0.3
    assert abs(ref.yaw_deg - mis.yaw_deg) < 0.05
    assert rec.residual_after_m.median < 0.5
    assert rec.residual_before_m.median > 2.0
    assert rec.warnings == ()


def test_mercator_record_without_refine_on_an_exact_world(tmp_path):
    world = small_world(tmp_path, "boston")
    rec = run(world, tmp_path).record
    assert round(rec.projection_k, 5) == 1.35282 and rec.method == "mercator"
    assert rec.refinement.to_dict() == {"dx_m": 0.0, "dy_m": 0.0, "yaw_deg": 0.0, "scale": 1.0}
    assert rec.refine == RefineState(requested=False, accepted=False, reason="", estimate=None)
    assert rec.residual_before_m.median < 0.1 and rec.residual_after_m == rec.residual_before_m
    assert rec.residual_before_m.n > 1000
    on_disk = json.loads(result_path(tmp_path).read_text())
    validate("alignment", on_disk)
    assert "local" not in on_disk and rec.local is None  # no --refine: no correction of any kind
    assert (
        on_disk["coverage"]["osm_points"]
        == on_disk["coverage"]["on_hd_map"] + on_disk["coverage"]["outside_hd_map"]
    )
    assert AlignmentRecord.from_dict(on_disk) == rec
    assert rec.osm_sha256 == hashlib.sha256(world.osm_paths[0].read_bytes()).hexdigest()


def result_path(tmp_path):
    return tmp_path / "align" / "alignment" / "boston-seaport.json"


def test_paper_method_shows_its_scale_error_and_refine_removes_it(tmp_path):
    world = small_world(tmp_path, "boston")
    paper = run(world, tmp_path, method="paper").record
    assert paper.projection_k == 1.35
    # 1.35282 / 1.35 - 1 = 0.209 %: 2.3-3.4 m at this world's 1.1-1.6 km from the origin
    assert 1.0 < paper.residual_before_m.median < 4.0
    assert any("residual median" in w for w in paper.warnings)
    fixed = run(world, tmp_path, method="paper", refine=True).record
    # paper divides by 1.35 < k: its map coordinates are 0.209 % too large, so the correction shrinks them
    assert fixed.refinement_scale == pytest.approx(1.35 / 1.35282, abs=2e-4)
    assert fixed.residual_after_m.median < 0.1


def test_skeleton_is_in_the_map_frame_with_the_correction_applied(tmp_path):
    mis = Misalignment(6.0, -4.0, 0.4)
    world = small_world(tmp_path, "boston", mis)
    result = run(world, tmp_path, refine=True)
    skel = read_skeleton(result.skeleton_path)
    assert skel.meta["city"] == "boston-seaport"
    assert skel.meta["refinement"] == result.record.refinement.to_dict()
    assert set(skel.ways.highway) == {"primary", "secondary", "tertiary", "residential", "service"}
    assert all(g.geom_type in ("LineString", "MultiLineString") for g in skel.ways.geometry)
    from nuscenes.map_expansion.map_api import NuScenesMap

    nmap = NuScenesMap(dataroot=str(world.dataroot), map_name="boston-seaport")
    divider = shapely.union_all([nmap.extract_line(r["line_token"]) for r in nmap.road_divider])
    primary = skel.ways.geometry[skel.ways.highway.index("primary")]
    # the two-way arterial's OSM centreline now runs on its road divider
    pts = shapely.line_interpolate_point(primary, np.linspace(200, 800, 30))
    assert np.median(shapely.distance(divider, pts)) < 0.2
    assert list(skel.ways.oneway).count(1) == 1


def test_rejects_a_fit_outside_the_bounds(tmp_path):
    from sdprep.align import Bounds

    world = small_world(tmp_path, "boston", Misalignment(12.0, 0.0, 0.0))
    rec = run(world, tmp_path, refine=True, bounds=Bounds(max_shift_m=5.0)).record
    assert not rec.refine.accepted and "outside the bounds" in rec.refine.reason
    assert rec.refinement.dx_m == 0.0 and rec.residual_after_m == rec.residual_before_m


def test_bad_inputs(tmp_path, boston_world):
    ok = dict(
        dataset="nuscenes",
        city="boston",
        dataroot=boston_world.dataroot,
        osm=boston_world.osm_paths[1],
        out=tmp_path / "o",
    )
    with pytest.raises(InputFileError, match="not found"):
        align_city(AlignConfig(**{**ok, "osm": tmp_path / "nope.osm.pbf"}))
    bad = tmp_path / "corrupt.osm.pbf"
    bad.write_bytes(b"\x00\x01 not a pbf" * 100)
    with pytest.raises(InputFileError, match="could not be read"):
        align_city(AlignConfig(**{**ok, "osm": bad}))
    with pytest.raises(InputFileError, match="maps/expansion"):
        align_city(AlignConfig(**{**ok, "dataroot": tmp_path}))
    with pytest.raises(ConfigError, match="UTM"):
        align_city(AlignConfig(**{**ok, "dataset": "av2", "city": "PIT", "method": "paper"}))
    assert not (tmp_path / "o" / "alignment").exists()


def test_no_hd_roads_near_osm_roads_is_an_error(tmp_path):
    # the extract lies 1 km east and 700 m north of the HD map: the wrong neighbourhood
    world = small_world(tmp_path, "boston", Misalignment(-1000.0, -700.0, 0.0))
    with pytest.raises(AlignmentError, match="within 30 m"):
        run(world, tmp_path, refine=True)


def test_similarity_bounds_report_the_violation():
    from sdprep.align import Bounds, Similarity

    b = Bounds()
    assert b.violation(Similarity(25, 25, 0, 1)) == f"|t| = {math.hypot(25, 25):.1f} m > 30.0 m"
    assert "yaw" in b.violation(Similarity(0, 0, 2.5, 1))
    assert "scale" in b.violation(Similarity(0, 0, 0, 1.02))
    assert b.violation(Similarity(3, 4, 1.0, 1.001)) is None


def test_av2_city_through_utm_and_the_log_map_archives(tmp_path):
    mis = Misalignment(5.0, 7.0, -0.5)
    cfg = WorldConfig(
        dataset="av2",
        city="PIT",
        seed=8,
        n_scenes=2,
        keyframes_per_scene=2,
        misalignment=mis,
        osm_formats=("osm.pbf",),
    )
    world = build_world(cfg, tmp_path / "w")
    rec = align_city(
        AlignConfig(
            dataset="av2",
            city="PIT",
            dataroot=world.dataroot,
            osm=world.osm_paths[0],
            out=tmp_path / "a",
            refine=True,
        )
    ).record
    assert rec.method == "utm" and rec.projection_k == 1.0 and "av2 log map archives" in rec.hd_map
    assert abs(rec.refinement.dx_m - 5.0) < 0.3 and abs(rec.refinement.dy_m - 7.0) < 0.3
    assert abs(rec.refinement.yaw_deg + 0.5) < 0.05 and rec.residual_after_m.median < 0.5
    with pytest.raises(InputFileError, match="no av2 log map archive of city MIA"):
        align_city(
            AlignConfig(
                dataset="av2", city="MIA", dataroot=world.dataroot, osm=world.osm_paths[0], out=tmp_path / "b"
            )
        )
