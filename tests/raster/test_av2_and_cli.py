"""Real Argoverse 2 logs into a store; sdprep rasterize through CliRunner."""

from __future__ import annotations

import numpy as np
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.raster import RasterConfig, rasterize
from sdprep.store import open_store


def test_real_av2_logs_have_drivable_area_at_the_ego(shared_data, tmp_path):
    store = tmp_path / "av2.zarr"
    result = CliRunner().invoke(
        cli,
        [
            "rasterize",
            "--dataset",
            "av2",
            "--dataroot",
            str(shared_data),
            "--split",
            "av2",
            "--allow-missing-sd",
            "--stride",
            "20",
            "--store",
            str(store),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "no alignment for MIA, PIT" in result.output
    root, manifest = open_store(store)
    # paper Table 2 (drivable_area, road_boundary) plus the lane segments' lane and lane_divider
    assert manifest.gt_channels == ("drivable_area", "road_boundary", "lane", "lane_divider")
    assert manifest.dataset == "av2" and manifest.version is None and manifest.frame_stride == 20
    assert manifest.sd_missing_cities == ("MIA", "PIT") and manifest.alignments == {}
    assert sorted(set(root["city"][:].tolist())) == ["MIA", "PIT"]
    gt = root["gt"][:]
    at_ego = gt[:, 0, 47:49, 199:201].any(axis=(1, 2))
    assert at_ego.mean() > 0.9
    assert gt[:, 1].any(axis=(1, 2)).mean() > 0.9  # a road boundary in view
    # the av2 pose of the first sample is the feather's first pose (city frame)
    import pyarrow.feather as feather

    log = str(root["sample_token"][0]).split("_")[0]
    first = feather.read_table(shared_data / "av2" / log / "city_SE3_egovehicle.feather").to_pydict()
    assert np.allclose(root["pose"][0][:2], [first["tx_m"][0], first["ty_m"][0]])


def test_rasterize_cli(boston_world, boston_align, tmp_path):
    store = tmp_path / "s.zarr"
    args = [
        "rasterize",
        "--dataroot",
        str(boston_world.dataroot),
        "--split",
        "mini_val",
        "--align",
        str(boston_align),
        "--store",
        str(store),
        "--sd-margin",
        "8",
        "--sd-channels",
        "road,primary,minor",
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "samples (6 rendered now" in result.output and "KB/sample" in result.output
    root, manifest = open_store(store)
    assert root["sd"].shape == (6, 3, 112, 416) and manifest.sd_margin_px == 8
    assert manifest.sd_channels == ("road", "primary", "minor") and manifest.split == "mini_val"
    # the CLI's defaults are the library's: the same run through RasterConfig has the same config hash
    lib = tmp_path / "lib.zarr"
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=boston_world.dataroot,
            align_dir=boston_align,
            store=lib,
            split="mini_val",
            sd_margin_px=8,
            sd_channels=("road", "primary", "minor"),
        )
    )
    assert open_store(lib).manifest.config_hash == manifest.config_hash
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 2 and "pass --resume" in again.output
    bad = CliRunner().invoke(cli, [*args[:-4], "--store", str(tmp_path / "x.zarr"), "--split", "val"])
    assert bad.exit_code == 2 and "does not belong to v1.0-mini" in bad.output
    wrong = CliRunner().invoke(
        cli, ["rasterize", "--dataroot", str(tmp_path), "--store", str(tmp_path / "y.zarr")]
    )
    assert wrong.exit_code == 2 and "has no nuScenes tables" in wrong.output
