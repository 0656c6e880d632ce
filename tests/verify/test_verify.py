"""sdprep verify: passes an aligned store, names the check that fails on misaligned ones, survives damage."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import zarr
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.align import AlignConfig
from sdprep.pipeline import align_and_rasterize
from sdprep.records import ResidualStats
from sdprep.schema import validate
from sdprep.store import open_store
from sdprep.synthetic import Misalignment, WorldConfig, build_world
from sdprep.synthetic.prepare import prepare_world
from sdprep.verify import Thresholds
from sdprep.verify.checks import city_checks

# The defaults as docs/verify.md's table of checks gives them.
DOCUMENTED_THRESHOLDS = {
    "max_sd_shift_m": 1.5,
    "max_centre_offset_m": 4.5,
    "max_centre_offset_p90_m": 10.0,
    "min_gt_centre_covered": 0.6,
    "min_sd_on_road": 0.5,
    "max_residual_m": 3.5,
    "max_empty_fraction": 0.2,
}


@pytest.fixture(scope="module")
def verify_world(tmp_path_factory):
    return build_world(
        WorldConfig(
            seed=12,
            n_scenes=4,
            keyframes_per_scene=8,
            image_width_px=64,
            misalignment=Misalignment(8.0, 0.0, 0.0),
        ),
        tmp_path_factory.mktemp("vw"),
    )


def make_store(world, out, refine=True):
    """The world's OSM aligned (``--refine`` or not) and its mini_train split rasterized."""
    return prepare_world(world, out, ["mini_train"], refine=refine, shard_size=8).stores["mini_train"]


@pytest.fixture(scope="module")
def good_store(verify_world, tmp_path_factory):
    return make_store(verify_world, tmp_path_factory.mktemp("good"))


def run_verify(store, out, *extra):
    return CliRunner().invoke(cli, ["verify", "--store", str(store), "--out", str(out), *extra])


def test_aligned_store_passes_and_writes_the_report_and_pictures(good_store, tmp_path):
    result = run_verify(good_store, tmp_path / "v", "--samples", "3")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    validate("verify", doc)
    assert doc["passed"] and set(doc["cities"]) == {"boston-seaport"}
    assert doc["thresholds"] == DOCUMENTED_THRESHOLDS
    city = doc["cities"]["boston-seaport"]
    assert set(city["bands"]) == {"0-50m", "50-100m", "100-150m", "150-200m"}
    assert city["all"]["sd_centre_offset_median_m"] < 1.0 and city["all"]["sd_on_road"] > 0.8
    assert city["alignment"]["refinement"]["dx_m"] == pytest.approx(8.0, abs=0.3)
    figures = set(doc["figures"])
    assert "contact_sheet.png" in figures and "overview_boston-seaport.png" in figures
    assert sum(f.startswith("samples/") for f in figures) == 3
    for f in figures:
        assert (tmp_path / "v" / f).stat().st_size > 10_000


def test_offset_left_uncorrected_fails_and_names_the_check(verify_world, tmp_path):
    store = make_store(verify_world, tmp_path, refine=False)
    result = run_verify(store, tmp_path / "v", "--no-figures")
    assert result.exit_code == 1
    failing = [ln for ln in result.output.splitlines() if ln.startswith("FAIL")]
    # the offset runs along the east-west roads and across the north-south ones: the median misses it,
    # the shift estimate reads it (8 m east)
    assert any("consistent shift of the SD roads" in ln and "<= 1.5 m" in ln for ln in failing)
    assert any("alignment residual" in ln for ln in failing)
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    city = doc["cities"]["boston-seaport"]["all"]
    assert city["sd_centre_offset_p90_m"] > 6.5
    # the correction that was not applied moves OSM 8 m east: the GT centres sit 8 m east of the SD roads
    assert city["sd_shift_xy_m"][0] == pytest.approx(8.0, abs=1.0) and abs(city["sd_shift_xy_m"][1]) < 1.0


def test_naive_3857_in_boston_fails(verify_world, tmp_path):
    align = AlignConfig(
        dataset="nuscenes",
        city="boston",
        dataroot=verify_world.dataroot,
        osm=verify_world.osm_paths[-1],
        out=tmp_path / "align",
        method="naive",
    )
    store = align_and_rasterize(align, ["mini_train"], tmp_path, shard_size=8).stores["mini_train"]
    result = run_verify(store, tmp_path / "v", "--no-figures")
    assert result.exit_code == 1
    # most SD pixels land off the HD map (k = 1 spreads Boston by 35 %): those near it are far off-centre
    assert "FAIL boston-seaport: SD centreline offset from the GT road centre (median)" in result.output
    assert "FAIL boston-seaport: GT road centre within 3 m of an SD road" in result.output


def test_threshold_options_reach_the_checks(good_store, tmp_path):
    result = run_verify(
        good_store, tmp_path / "v", "--no-figures", "--max-centre-offset-p90", "0", "--min-on-road", "1"
    )
    assert result.exit_code == 1, result.output
    failing = [ln for ln in result.output.splitlines() if ln.startswith("FAIL")]
    assert len(failing) == 2
    assert "(p90)" in failing[0] and "(<= 0.0 m (an offset" in failing[0]
    assert "SD road pixels on GT road" in failing[1] and "(>= 100%)" in failing[1]
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["thresholds"] == {
        **DOCUMENTED_THRESHOLDS,
        "max_centre_offset_p90_m": 0.0,
        "min_sd_on_road": 1.0,
    }


def test_a_percentage_given_for_a_fraction_is_refused(tmp_path):
    result = run_verify(tmp_path / "s.zarr", tmp_path / "v", "--min-on-road", "60")
    assert result.exit_code == 2
    assert "--min-on-road" in result.output and "got 60.0: write 60 % as 0.6" in result.output
    with pytest.raises(ValueError, match="max_residual_m is a distance in metres >= 0, got -1"):
        Thresholds(max_residual_m=-1.0)


def test_av2_store_checks_sd_roads_against_drivable_area(av2_world, tmp_path):
    store = prepare_world(av2_world, tmp_path, ["train"], shard_size=8).stores["train"]
    result = run_verify(store, tmp_path / "v", "--samples", "1")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    # the generated av2 root holds calibration and no image: the cameras are not checked, and it says so
    assert doc["cameras"]["images_absent"] and not doc["cameras"]["checked"]
    assert "info cameras not checked: none of the" in result.output
    # with no road channel found the GT road would be empty and sd_on_road 0
    assert doc["cities"]["PIT"]["all"]["sd_on_road"] > 0.8
    assert "overview_PIT.png" in doc["figures"]


def test_damaged_store_is_reported_not_crashed_on(good_store, tmp_path):
    store = tmp_path / "damaged.zarr"
    shutil.copytree(good_store, store)
    root = zarr.open_group(str(store), mode="r+")
    root["done"][3] = False
    shard = sorted((store / "gt" / "c").rglob("*"))
    victim = next(p for p in shard if p.is_file())
    victim.write_bytes(victim.read_bytes()[:100])  # a torn shard
    result = run_verify(store, tmp_path / "v", "--samples", "2")
    assert result.exit_code == 1, result.output
    assert "FAIL done flags: 1 of" in result.output
    assert "FAIL readable chunks" in result.output
    assert "Traceback" not in result.output


def test_invalid_manifest_is_the_one_failed_check(good_store, tmp_path):
    store = tmp_path / "bad_manifest.zarr"
    shutil.copytree(good_store, store)
    doc = open_store(store).manifest.to_dict()
    doc["shard_size"] = 0
    zarr.open_group(str(store), mode="r+").attrs.update({"sdprep": doc})
    result = run_verify(store, tmp_path / "v")
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert (
        "FAIL manifest schema: " in result.output
        and "at shard_size: expected minimum 1, found 0" in result.output
    )
    report = json.loads((tmp_path / "v" / "verify.json").read_text())
    validate("verify", report)
    assert not report["passed"] and report["integrity"] is None and report["cities"] == {}
    assert [c["name"] for c in report["checks"]] == ["manifest schema"]
    assert report["figures"] == [] and not (tmp_path / "v" / "samples").exists()


def test_not_a_store_is_exit_2(tmp_path):
    result = run_verify(tmp_path / "nothing.zarr", tmp_path / "v")
    assert result.exit_code == 2 and "not found" in result.output
    assert not (tmp_path / "v").exists()


def test_city_checks_compare_each_value_with_its_bound():
    pooled = {
        "sd_shift_m": 1.5,  # = the bound: passes
        "sd_centre_offset_median_m": 4.6,
        "sd_centre_offset_p90_m": None,  # nothing measured: fails
        "gt_centre_covered": 0.59,
        "sd_on_road": 0.5,
    }
    checks = city_checks("c", pooled, ResidualStats(math.nan, None, 0), Thresholds())
    assert [c.line() for c in checks] == [
        "ok   c: consistent shift of the SD roads against the GT road centres: 1.50 m "
        "(<= 1.5 m (the layer displaced as a whole))",
        "FAIL c: SD centreline offset from the GT road centre (median): 4.60 m (<= 4.5 m)",
        "FAIL c: SD centreline offset from the GT road centre (p90): no SD pixel near a GT road "
        "(<= 10.0 m (an offset along some roads only shows here))",
        "FAIL c: GT road centre within 3 m of an SD road: 59.0% (>= 60%)",
        "ok   c: SD road pixels on GT road: 50.0% (>= 50%)",
        "FAIL c: alignment residual (median, from the manifest): nan m (<= 3.5 m)",
    ]
    without_record = city_checks("c", pooled, None, Thresholds())
    assert [c.name for c in without_record] == [c.name for c in checks[:5]]
    residual = city_checks("c", pooled, ResidualStats(None, None, 0), Thresholds())[-1]
    assert not residual.passed and residual.value == "n/a"
