"""sdprep verify on real av2 logs: the aligned store passes; moved 4 m it fails, and the shift reads 4 m.

Real av2 logs aligned to the real av2 SD roads. The logs of ../shared/data/av2 are laid out as a
dataroot of symbolic links (``train/<log_id>`` -> the log), as users often do; align and rasterize
must both find them. The same on real nuScenes maps: ``test_verify_real_nuscenes.py``.
"""

from __future__ import annotations

import pytest
from real_roots import AV2_CITIES, av2_root, av2_store
from real_shifts import SHIFT_IDS, SHIFTS, assert_shift_measured, shifted, verify

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)
CITIES = AV2_CITIES


@pytest.fixture(scope="module")
def real_av2(shared_data, tmp_path_factory):
    """A dataroot of links to the real logs, and the real SD roads aligned to it with --refine."""
    return av2_root(shared_data, tmp_path_factory.mktemp("real_av2"))


def test_aligned_real_store_passes(real_av2, tmp_path):
    result, doc = verify(av2_store(real_av2, tmp_path / "good.zarr", real_av2 / "align"), tmp_path / "v")
    assert result.exit_code == 0, result.output
    assert set(doc["cities"]) == set(CITIES)
    for city in CITIES:
        metrics = doc["cities"][city]["all"]
        # the real SD roads run beyond the logs' HD maps: counted as outside, kept out of the metrics
        assert 0.02 < metrics["sd_outside_hd_map"] < 0.5
        assert metrics["sd_shift_m"] < 0.5


@pytest.mark.parametrize(("dx_m", "dy_m"), SHIFTS, ids=SHIFT_IDS)
def test_real_store_shifted_4_m_fails(real_av2, tmp_path, dx_m, dy_m):
    align_dir = shifted(real_av2 / "align", tmp_path / "align", dx_m, dy_m)
    result, doc = verify(av2_store(real_av2, tmp_path / "shifted.zarr", align_dir), tmp_path / "v")
    assert result.exit_code == 1
    for city in CITIES:
        assert f"FAIL {city}: consistent shift of the SD roads" in result.output
    assert_shift_measured(doc, CITIES, dx_m, dy_m)
