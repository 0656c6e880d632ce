"""sdprep verify on real nuScenes HD-map excerpts aligned to real OSM (boston-seaport, singapore-onenorth).

The aligned store passes and reports the road-divider measure and the divider shift beside the
road-centre one; moved 4 m north, east or north-east it fails, and the shift reads the 4 m. A store
whose OSM holds only one carriageway of each dual carriageway (the structure that made verify fail a
correctly aligned real map) passes, and fails moved 4 m. The same on real av2 logs:
``test_verify_real.py``.
"""

from __future__ import annotations

import pytest
from real_roots import NUSCENES_MAPS, nuscenes_root, nuscenes_store
from real_shifts import SHIFT_IDS, SHIFTS, assert_shift_measured, one_direction_of_one_way, shifted, verify

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)


@pytest.fixture(scope="module")
def real_nuscenes(shared_data, tmp_path_factory):
    """A dataroot of the real nuScenes HD-map excerpts, and the real OSM of both maps aligned to it."""
    src = shared_data / "nuscenes-real-subset"
    if not src.is_dir():
        pytest.skip("../shared/data has no nuscenes-real-subset")
    root = tmp_path_factory.mktemp("real_nuscenes")
    records = nuscenes_root(shared_data, root)
    return root, records


def test_aligned_real_nuscenes_store_passes_and_reports_the_road_divider(real_nuscenes, tmp_path):
    root, records = real_nuscenes
    for name in NUSCENES_MAPS:
        divider = records[name].divider_offset_m
        assert divider is not None and divider.after.n > 200
        # the two-way OSM centrelines lie on the HD road divider, independently of the road surface fit
        # (0.47 / 0.58 m measured on these skeletons)
        assert divider.after.median < 1.0
    store = nuscenes_store(root, tmp_path / "good.zarr", root / "align")
    result, doc = verify(store, tmp_path / "v")
    assert result.exit_code == 0, result.output
    for name in NUSCENES_MAPS:
        city = doc["cities"][name]
        assert city["all"]["sd_shift_m"] < 1.0
        reported = city["alignment"]["divider_offset_m"]
        assert reported == records[name].divider_offset_m.to_dict()
        assert f"info {name}: two-way OSM centrelines to the HD road divider" in result.output
        # the report says which shift decides, and shows both where the dividers give one
        shift = city["shift"]
        assert shift["road_centre_m"] == city["all"]["sd_shift_m"]
        assert shift["road_divider_m"] == city["all"]["divider_shift_m"]
        if shift["road_divider_m"] is None:
            assert shift["decided_by"] == "road_centre" and shift["shift_m"] == shift["road_centre_m"]
        else:
            assert shift["decided_by"] == "road_divider" and shift["shift_m"] == shift["road_divider_m"]
            assert f"info {name}: two-way SD roads -> HD road dividers: dx" in result.output
        check = next(c for c in doc["checks"] if c["name"].startswith(f"{name}: consistent shift"))
        assert check["passed"] and check["value"] == f"{shift['shift_m']:.2f} m"
    # boston-seaport's two-way roads have their painted dividers in the excerpt: they decide there
    boston = doc["cities"]["boston-seaport"]
    assert boston["shift"]["decided_by"] == "road_divider" and boston["all"]["divider_shift_m"] < 0.5
    assert "info boston-seaport: the shift check reads the road dividers" in result.output
    assert "FAIL" not in result.output


@pytest.mark.parametrize(("dx_m", "dy_m"), SHIFTS, ids=SHIFT_IDS)
def test_real_nuscenes_store_shifted_4_m_fails_and_reads_4_m(real_nuscenes, tmp_path, dx_m, dy_m):
    root, _ = real_nuscenes
    align_dir = shifted(root / "align", tmp_path / "align", dx_m, dy_m)
    result, doc = verify(nuscenes_store(root, tmp_path / "shifted.zarr", align_dir), tmp_path / "v")
    assert result.exit_code == 1
    for name in NUSCENES_MAPS:
        assert f"FAIL {name}: consistent shift of the SD roads" in result.output
    assert_shift_measured(doc, NUSCENES_MAPS, dx_m, dy_m)


def test_one_carriageway_of_each_dual_carriageway_passes_and_moved_4_m_fails(real_nuscenes, tmp_path):
    """The false alarm's mechanism, on the real singapore-onenorth excerpt and its real OSM.

    There the dual carriageways are two one-way OSM ways, and the GT road centre (the lanes' surface)
    lies to one side of the traffic on them (1.5 m right of travel, median: docs/verify.md). Kept
    aligned but with only the westward carriageways (as where one direction of a divided road lies
    outside the HD excerpt or OSM), the road-centre estimate read that offset as a 1.87 m shift and
    failed the store; balancing the directions of travel reads the store as aligned, and the same
    skeleton moved 4 m north still fails with the 4 m measured.
    """
    root, _ = real_nuscenes
    west = one_direction_of_one_way(root / "align", tmp_path / "west", 90.0, 270.0)
    result, doc = verify(nuscenes_store(root, tmp_path / "west.zarr", west), tmp_path / "v")
    assert result.exit_code == 0, result.output
    singapore = doc["cities"]["singapore-onenorth"]
    assert singapore["shift"]["shift_m"] < 1.2
    moved = shifted(west, tmp_path / "west_north", 0.0, 4.0)
    result, doc = verify(nuscenes_store(root, tmp_path / "moved.zarr", moved), tmp_path / "v2")
    assert result.exit_code == 1
    assert "FAIL singapore-onenorth: consistent shift of the SD roads" in result.output
    assert_shift_measured(doc, ["singapore-onenorth"], 0.0, 4.0)
