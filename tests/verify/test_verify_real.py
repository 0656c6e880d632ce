"""sdprep verify on real data: aligned stores pass; moved 4 m they fail, and the shift reads the 4 m.

Real av2 logs aligned to the real av2 SD roads, and real nuScenes HD-map excerpts (boston-seaport,
singapore-onenorth) aligned to real OSM. The logs of ../shared/data/av2 are laid out as a dataroot
of symbolic links (``train/<log_id>`` -> the log), as users often do; align and rasterize must both
find them.
"""

from __future__ import annotations

import gzip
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
NUSCENES_MAPS = ("boston-seaport", "singapore-onenorth")
NUSCENES_SCENES = ("scene-0061", "scene-0103", "scene-0553", "scene-0655", "scene-0757")
# 4 m north, east and north-east: the estimate must read it within 25 %.
SHIFTS = [(0.0, 4.0), (4.0, 0.0), (2.828, 2.828)]
SHIFT_IDS = ["north", "east", "north-east"]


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


@pytest.fixture(scope="module")
def real_nuscenes(shared_data, tmp_path_factory):
    """A dataroot of the real nuScenes HD-map excerpts, and the real OSM of both maps aligned to it."""
    src = shared_data / "nuscenes-real-subset"
    if not src.is_dir():
        pytest.skip("../shared/data has no nuscenes-real-subset")
    root = tmp_path_factory.mktemp("real_nuscenes")
    shutil.copytree(src / "v1.0-mini", root / "dataroot" / "v1.0-mini")
    (root / "dataroot" / "maps" / "expansion").mkdir(parents=True)
    for png in (src / "maps").glob("*.png"):
        shutil.copy(png, root / "dataroot" / "maps" / png.name)
    for name in NUSCENES_MAPS:
        with gzip.open(src / "maps" / "expansion" / f"{name}.json.gz") as fh:
            (root / "dataroot" / "maps" / "expansion" / f"{name}.json").write_bytes(fh.read())
    (root / "split.json").write_text(json.dumps({"all": list(NUSCENES_SCENES)}))
    records = {}
    for name in NUSCENES_MAPS:
        records[name] = align_city(
            AlignConfig(
                dataset="nuscenes",
                city=name,
                dataroot=root / "dataroot",
                osm=src / f"{name}.osm.gz",
                out=root / "align",
                refine=True,  # with the default local correction, as users run it
            )
        ).record
    return root, records


def _nuscenes_store(root, align_dir, store):
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=root / "dataroot",
            align_dir=align_dir,
            store=store,
            split="all",
            version="v1.0-mini",
            split_file=root / "split.json",
            camera_cache=False,
        )
    )
    return store


def _assert_shift_measured(doc, cities, dx_m, dy_m):
    """Each city's shift estimate points back by the 4 m, within 25 %, and little across it."""
    for city in cities:
        tx, ty = doc["cities"][city]["all"]["sd_shift_xy_m"]
        along = -(tx * dx_m + ty * dy_m) / 4.0
        across = abs(tx * dy_m - ty * dx_m) / 4.0
        assert 3.0 <= along <= 5.0, (city, tx, ty)
        assert across < 1.0, (city, tx, ty)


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


@pytest.mark.parametrize(("dx_m", "dy_m"), SHIFTS, ids=SHIFT_IDS)
def test_real_store_shifted_4_m_fails(real_av2, tmp_path, dx_m, dy_m):
    align_dir = _shifted(real_av2 / "align", tmp_path / "align", dx_m, dy_m)
    result, doc = _verify(_store(real_av2, align_dir, tmp_path / "shifted.zarr"), tmp_path / "v")
    assert result.exit_code == 1
    for city in CITIES:
        assert f"FAIL {city}: consistent shift of the SD roads" in result.output
    _assert_shift_measured(doc, CITIES, dx_m, dy_m)


def test_aligned_real_nuscenes_store_passes_and_reports_the_road_divider(real_nuscenes, tmp_path):
    root, records = real_nuscenes
    for name in NUSCENES_MAPS:
        divider = records[name].divider_offset_m
        assert divider is not None and divider.after.n > 200
        # the two-way OSM centrelines lie on the HD road divider, independently of the road surface fit
        # (0.47 / 0.58 m measured on these skeletons)
        assert divider.after.median < 1.0
    store = _nuscenes_store(root, root / "align", tmp_path / "good.zarr")
    result, doc = _verify(store, tmp_path / "v")
    assert result.exit_code == 0, result.output
    for name in NUSCENES_MAPS:
        assert doc["cities"][name]["all"]["sd_shift_m"] < 0.5
        reported = doc["cities"][name]["alignment"]["divider_offset_m"]
        assert reported == records[name].divider_offset_m.to_dict()
        assert f"info {name}: two-way OSM centrelines to the HD road divider" in result.output


@pytest.mark.parametrize(("dx_m", "dy_m"), SHIFTS, ids=SHIFT_IDS)
def test_real_nuscenes_store_shifted_4_m_fails_and_reads_4_m(real_nuscenes, tmp_path, dx_m, dy_m):
    root, _ = real_nuscenes
    align_dir = _shifted(root / "align", tmp_path / "align", dx_m, dy_m)
    result, doc = _verify(_nuscenes_store(root, align_dir, tmp_path / "shifted.zarr"), tmp_path / "v")
    assert result.exit_code == 1
    for name in NUSCENES_MAPS:
        assert f"FAIL {name}: consistent shift of the SD roads" in result.output
    _assert_shift_measured(doc, NUSCENES_MAPS, dx_m, dy_m)
