"""The shift estimates on drawn tiles: one-way roads whose road centre lies beside the traffic, dividers.

The real-data versions (real nuScenes maps and av2 logs, moved 4 m north, east and north-east) are
``test_verify_real_nuscenes.py`` and ``test_verify_real.py``; these run in a fraction of a second.
"""

from __future__ import annotations

import numpy as np
import pytest

from sdprep.frames.tile import TileSpec
from sdprep.verify.checks import Thresholds, city_checks, shift_decision
from sdprep.verify.metrics import BandAccumulator, SdWays, accumulate, balanced_weights, band_accumulators
from sdprep.verify.run import VerifyReport

TILE = TileSpec()  # 96 rows (y, left = north at yaw 0) x 400 columns (x, forward = east)
TWO_WAY_ROWS = (20,)
ONE_WAY_ROWS = (50, 75)  # eastbound only: the road centre lies 2 m to their right (south)
COLUMNS = (60, 160, 240, 340)
HALF_WIDTH = 7


def tiles(dy_px=0, dividers=False):
    """SD road, GT road, GT road divider, and the SD ways of the drawn grid; SD moved ``dy_px`` north."""
    h, w = TILE.shape
    gt, sd, divider = (np.zeros((h, w), bool) for _ in range(3))
    two_way = np.zeros((h, w), bool)
    travel = np.zeros((h, w, 2), np.float32)
    for r in TWO_WAY_ROWS:
        gt[r - HALF_WIDTH : r + HALF_WIDTH + 1] = True
        divider[r - 1 : r + 2] = True
        sd[r + dy_px - 1 + np.arange(3)] = True
        two_way[r + dy_px - 1 + np.arange(3)] = True
    for c in COLUMNS:
        gt[:, c - HALF_WIDTH : c + HALF_WIDTH + 1] = True
        divider[:, c - 1 : c + 2] = True
        sd[:, c - 1 : c + 2] = True
        two_way[:, c - 1 : c + 2] = True
    for r in ONE_WAY_ROWS:
        gt[r - 6 : r + 3] = True  # rows r-6 .. r+2: centred 2 m right of travel
        rows = r + dy_px - 1 + np.arange(3)
        sd[rows] = True
        travel[rows, :, 0] = 1.0
    travel[two_way] = 0.0
    return sd, gt, (divider if dividers else None), SdWays(two_way, travel)


def pooled(dy_px=0, with_ways=True, dividers=False):
    acc = band_accumulators()
    sd, gt, divider, ways = tiles(dy_px, dividers)
    accumulate(acc, sd, gt, TILE, 0.0, divider, ways if with_ways else None)
    return BandAccumulator.pooled(acc).result()


def test_balanced_weights_pair_opposite_directions_of_travel():
    east, west, two_way = np.zeros(10), np.full(4, np.pi), np.full(3, np.nan)
    w = balanced_weights(np.concatenate([east, west, two_way]))
    assert w[:10] == pytest.approx(0.4) and w[10:14] == pytest.approx(1.0) and w[14:] == pytest.approx(1.0)
    assert balanced_weights(np.full(5, 0.5 * np.pi)) == pytest.approx(0.0)  # no opposite: left out


def test_one_way_roads_with_their_centre_beside_the_traffic_read_no_shift():
    # the mechanism: without the directions of travel the one-way roads' offset reads as a shift south
    blind = pooled(with_ways=False)
    assert blind["sd_shift_xy_m"][1] < -0.7
    seen = pooled()
    assert seen["sd_shift_m"] < 0.3
    assert shift_decision(seen) == "road_centre"  # no road_divider layer here
    assert city_checks("c", seen, None, Thresholds())[0].passed


def test_moved_4_m_north_reads_4_m_and_fails():
    moved = pooled(dy_px=4)
    assert moved["sd_shift_xy_m"] == pytest.approx([0.0, -4.0], abs=0.4)
    assert not city_checks("c", moved, None, Thresholds())[0].passed


def test_dividers_decide_where_two_way_roads_lie_on_them():
    aligned = pooled(dividers=True)
    assert aligned["divider_shift_m"] is not None and aligned["divider_shift_m"] < 0.3
    assert shift_decision(aligned) == "road_divider"
    check = city_checks("c", aligned, None, Thresholds())[0]
    assert check.passed and "against the HD road dividers" in check.name
    moved = pooled(dy_px=4, dividers=True)
    assert moved["divider_shift_xy_m"] == pytest.approx([0.0, -4.0], abs=0.4)
    check = city_checks("c", moved, None, Thresholds())[0]
    assert not check.passed and check.value == f"{moved['divider_shift_m']:.2f} m"


def test_a_report_written_before_the_divider_shift_still_reads():
    """A verify.json of before (no ``shift``, no ``divider_shift_*``) prints; the road centres decide."""
    old = {"all": {"sd_shift_m": 0.2, "sd_shift_xy_m": [0.2, 0.0], "sd_shift_pixels": 900}, "bands": {}}
    lines = VerifyReport({"cities": {"c": {**old, "alignment": None}}}, []).info_lines()
    assert lines == ["info c: SD roads -> GT road centres: dx +0.20 m, dy +0.00 m (map frame; 900 pixels)"]
    assert shift_decision(old["all"]) == "road_centre"
