"""``MaptrExportConfig``: MapTRv2's ranges, the SD range's default, and the option checks."""

from __future__ import annotations

from pathlib import Path

import pytest

from sdprep.errors import ConfigError
from sdprep.export.config import PC_RANGES, SD_MARGIN_M, MaptrExportConfig
from sdprep.export.maptrv2 import corruption_spec, export_maptrv2
from sdprep.vectors import MAPTR_PC_RANGE
from sdprep.vectors.av2 import AV2_PC_RANGE


def cfg(**kw) -> MaptrExportConfig:
    base = {"dataset": "nuscenes", "dataroot": Path("d"), "align_dir": Path("a"), "out": Path("o.pkl")}
    return MaptrExportConfig(**{**base, **kw})


def test_the_ranges_are_the_geometrys():
    assert PC_RANGES == {"nuscenes": MAPTR_PC_RANGE, "av2": AV2_PC_RANGE}


def test_the_sd_range_default_is_the_patch_plus_the_margin():
    assert SD_MARGIN_M == 10.0
    assert cfg().sd_range == (-25.0, -40.0, 25.0, 40.0)
    assert cfg(dataset="av2").sd_range == (-40.0, -25.0, 40.0, 25.0)
    assert cfg(pc_range=(-10, -20, 0, 10, 20, 1)).sd_range == (-20.0, -30.0, 20.0, 30.0)
    assert cfg(sd_range_m=(-50, -50, 50, 50)).sd_range == (-50.0, -50.0, 50.0, 50.0)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"dataset": "kitti"}, "unknown dataset"),
        ({"pc_range": (1, 0, 0, 0, 1, 1)}, "--pc-range"),
        ({"pc_range": (0, 0, 0, 1)}, "--pc-range"),
        ({"sd_range_m": (0, 0, -1, 1)}, "--sd-range"),
        ({"sd_range_m": (0.05, 0, 1, 1)}, "multiples of 0.1"),
        ({"frame_stride": 0}, "--stride"),
    ],
)
def test_bad_options_are_one_clear_error(kw, message):
    with pytest.raises(ConfigError, match=message):
        cfg(**kw)


def test_the_corruption_spec_is_the_suites():
    spec = corruption_spec(cfg(sd_corruption="offset:2, delete:1.5", sd_corruption_seed=7))
    assert spec is not None and dict(spec.levels) == {"offset": 2.0, "delete": 1.5} and spec.seed == 7
    assert corruption_spec(cfg(sd_corruption="mask:1,seed=3", sd_corruption_seed=7)).seed == 3
    assert corruption_spec(cfg()) is None


@pytest.mark.parametrize(
    ("spec", "message"),
    [("offset", "has no level"), ("offset:4", "outside \\[0, 3\\]"), ("delte:1", "unknown corruption")],
)
def test_a_bad_corruption_spec_is_one_clear_error_before_any_file_is_read(spec, message, tmp_path):
    # the dataroot does not exist: the SPEC is refused first
    with pytest.raises(ConfigError, match=message):
        export_maptrv2(cfg(sd_corruption=spec, dataroot=tmp_path / "none", out=tmp_path / "x.pkl"))
    assert not (tmp_path / "x.pkl").exists()
