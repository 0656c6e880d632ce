"""sdprep verify on real nuScenes HD-map excerpts aligned to real OSM (boston-seaport, singapore-onenorth).

The aligned store passes and reports the road-divider measure; moved 4 m it fails, and the shift
reads the 4 m. The same on real av2 logs: ``test_verify_real.py``.
"""

from __future__ import annotations

import gzip
import json
import shutil

import pytest
from real_shifts import SHIFT_IDS, SHIFTS, assert_shift_measured, shifted, verify

from sdprep.align import AlignConfig, align_city
from sdprep.raster import RasterConfig, rasterize

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)
NUSCENES_MAPS = ("boston-seaport", "singapore-onenorth")
NUSCENES_SCENES = ("scene-0061", "scene-0103", "scene-0553", "scene-0655", "scene-0757")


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


def test_aligned_real_nuscenes_store_passes_and_reports_the_road_divider(real_nuscenes, tmp_path):
    root, records = real_nuscenes
    for name in NUSCENES_MAPS:
        divider = records[name].divider_offset_m
        assert divider is not None and divider.after.n > 200
        # the two-way OSM centrelines lie on the HD road divider, independently of the road surface fit
        # (0.47 / 0.58 m measured on these skeletons)
        assert divider.after.median < 1.0
    store = _nuscenes_store(root, root / "align", tmp_path / "good.zarr")
    result, doc = verify(store, tmp_path / "v")
    assert result.exit_code == 0, result.output
    for name in NUSCENES_MAPS:
        assert doc["cities"][name]["all"]["sd_shift_m"] < 0.5
        reported = doc["cities"][name]["alignment"]["divider_offset_m"]
        assert reported == records[name].divider_offset_m.to_dict()
        assert f"info {name}: two-way OSM centrelines to the HD road divider" in result.output


@pytest.mark.parametrize(("dx_m", "dy_m"), SHIFTS, ids=SHIFT_IDS)
def test_real_nuscenes_store_shifted_4_m_fails_and_reads_4_m(real_nuscenes, tmp_path, dx_m, dy_m):
    root, _ = real_nuscenes
    align_dir = shifted(root / "align", tmp_path / "align", dx_m, dy_m)
    result, doc = verify(_nuscenes_store(root, align_dir, tmp_path / "shifted.zarr"), tmp_path / "v")
    assert result.exit_code == 1
    for name in NUSCENES_MAPS:
        assert f"FAIL {name}: consistent shift of the SD roads" in result.output
    assert_shift_measured(doc, NUSCENES_MAPS, dx_m, dy_m)
