"""sdprep verify on real data: real av2 logs aligned to the real av2 SD roads pass; shifted 4 m they fail.

The logs of ../shared/data/av2 are laid out as a dataroot of symbolic links (``train/<log_id>`` ->
the log), as users often do; align and rasterize must both find them.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import shapely
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.align import AlignConfig, align_city, read_skeleton
from sdprep.align.skeleton import write_skeleton
from sdprep.raster import RasterConfig, rasterize

CITIES = ("PIT", "MIA")


@pytest.fixture(scope="module")
def real_av2(shared_data, tmp_path_factory):
    """A dataroot of links to the real logs, and the real SD roads aligned to it with --refine."""
    root = tmp_path_factory.mktemp("real_av2")
    split = root / "dataroot" / "train"
    split.mkdir(parents=True)
    for log in sorted((shared_data / "av2").iterdir()):
        if (log / "city_SE3_egovehicle.feather").is_file():
            (split / log.name).symlink_to(log.resolve(), target_is_directory=True)
    for city in CITIES:
        align_city(
            AlignConfig(
                dataset="av2",
                city=city,
                dataroot=root / "dataroot",
                osm=shared_data / "osm" / f"av2_{city}_sd.osm.gz",
                out=root / "align",
                refine=True,
            )
        )
    return root


def _store(root, align_dir, store):
    rasterize(
        RasterConfig(
            dataset="av2",
            dataroot=root / "dataroot",
            align_dir=align_dir,
            store=store,
            split="train",
            version=None,
            frame_stride=20,
        )
    )
    return store


def _verify(store, out):
    result = CliRunner().invoke(cli, ["verify", "--store", str(store), "--out", str(out), "--no-figures"])
    return result, json.loads((out / "verify.json").read_text())


def _shifted(align_dir, out, dx_m, dy_m):
    """A copy of the align folder whose skeletons are moved by (dx_m, dy_m) after alignment."""
    shutil.copytree(align_dir, out)
    for path in sorted((out / "skeleton").glob("*.parquet")):
        skel = read_skeleton(path)
        moved = shapely.transform(skel.ways.geometry, lambda xy: xy + np.array([dx_m, dy_m]))
        write_skeleton(path, skel.ways, np.asarray(moved, dtype=object), skel.meta)
    return out


def test_aligned_real_store_passes(real_av2, tmp_path):
    result, doc = _verify(_store(real_av2, real_av2 / "align", tmp_path / "good.zarr"), tmp_path / "v")
    assert result.exit_code == 0, result.output
    assert set(doc["cities"]) == set(CITIES)
    for city in CITIES:
        metrics = doc["cities"][city]["all"]
        # the real SD roads run beyond the logs' HD maps: counted as outside, kept out of the metrics
        assert 0.02 < metrics["sd_outside_hd_map"] < 0.5
        assert metrics["sd_shift_m"] < 0.5


@pytest.mark.parametrize(("dx_m", "dy_m"), [(4.0, 0.0), (-2.83, 2.83)], ids=["east", "north-west"])
def test_real_store_shifted_4_m_fails(real_av2, tmp_path, dx_m, dy_m):
    align_dir = _shifted(real_av2 / "align", tmp_path / "align", dx_m, dy_m)
    result, doc = _verify(_store(real_av2, align_dir, tmp_path / "shifted.zarr"), tmp_path / "v")
    assert result.exit_code == 1
    for city in CITIES:
        assert f"FAIL {city}: consistent shift of the SD roads" in result.output
        # the estimate points back from the SD roads to where they belong
        tx, ty = doc["cities"][city]["all"]["sd_shift_xy_m"]
        assert tx * dx_m + ty * dy_m < -1.5 * 4.0
