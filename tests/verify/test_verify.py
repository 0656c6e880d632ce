"""sdprep verify: passes an aligned store, names the check that fails on misaligned ones, survives damage."""

from __future__ import annotations

import json
import shutil

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.align import AlignConfig, align_city
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.schema import validate
from sdprep.synthetic import Misalignment, WorldConfig, build_world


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


def make_store(world, tmp, name, method="mercator", refine=True):
    align = tmp / f"align_{name}"
    align_city(
        AlignConfig(
            dataset="nuscenes",
            city="boston",
            dataroot=world.dataroot,
            osm=world.osm_paths[-1],
            out=align,
            method=method,
            refine=refine,
        )
    )
    store = tmp / f"{name}.zarr"
    rasterize(
        RasterConfig(dataset="nuscenes", dataroot=world.dataroot, align_dir=align, store=store, shard_size=8)
    )
    return store


@pytest.fixture(scope="module")
def good_store(verify_world, tmp_path_factory):
    return make_store(verify_world, tmp_path_factory.mktemp("good"), "good")


def run_verify(store, out, *extra):
    return CliRunner().invoke(cli, ["verify", "--store", str(store), "--out", str(out), *extra])


def test_aligned_store_passes_and_writes_the_report_and_pictures(good_store, tmp_path):
    result = run_verify(good_store, tmp_path / "v", "--samples", "3")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    validate("verify", doc)
    assert doc["passed"] and set(doc["cities"]) == {"boston-seaport"}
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
    store = make_store(verify_world, tmp_path, "offset", refine=False)
    result = run_verify(store, tmp_path / "v", "--no-figures")
    assert result.exit_code == 1
    failing = [ln for ln in result.output.splitlines() if ln.startswith("FAIL")]
    # the offset runs along the east-west roads and across the north-south ones: the p90 names it
    assert any(
        "SD centreline offset from the GT road centre (p90)" in ln and "<= 3.0 m" in ln for ln in failing
    )
    assert any("alignment residual" in ln for ln in failing)
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["cities"]["boston-seaport"]["all"]["sd_centre_offset_p90_m"] > 6.0


def test_naive_3857_in_boston_fails(verify_world, tmp_path):
    store = make_store(verify_world, tmp_path, "naive", method="naive", refine=False)
    result = run_verify(store, tmp_path / "v", "--no-figures")
    assert result.exit_code == 1
    assert "FAIL boston-seaport: SD road pixels on GT road" in result.output


def test_damaged_store_is_reported_not_crashed_on(good_store, tmp_path):
    store = tmp_path / "damaged.zarr"
    shutil.copytree(good_store, store)
    import zarr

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


def test_not_a_store_is_exit_2(tmp_path):
    result = run_verify(tmp_path / "nothing.zarr", tmp_path / "v")
    assert result.exit_code == 2 and "not found" in result.output
