"""The road-divider measure: two-way OSM centrelines against HD road dividers; the record's optional key."""

from __future__ import annotations

import json

import numpy as np
import pytest
import shapely

from sdprep.align.divider import divider_offsets, divider_stats
from sdprep.records import AlignmentRecord, DividerOffsets, ResidualStats


def test_two_way_centrelines_measure_their_distance_to_a_parallel_divider():
    divider = shapely.LineString([(0, 0), (200, 0)])
    crossing = shapely.LineString([(100, -50), (100, 50)])  # a crossing road's divider: never matched
    ways = np.array(
        [
            shapely.LineString([(10, 0.3), (190, 0.3)]),  # two-way, 0.3 m off its divider
            shapely.LineString([(10, -3.0), (190, -3.0)]),  # one-way carriageway beside it: left out
            shapely.LineString([(10, 20.0), (190, 20.0)]),  # two-way, no divider within reach
        ],
        dtype=object,
    )
    oneway = np.array([0, 1, 0], np.int8)
    off = divider_offsets(ways, oneway, [divider, crossing])
    assert len(off) > 80
    # points near x = 100 see the crossing divider nearest; it is not parallel, so they drop out
    assert np.allclose(off, 0.3, atol=1e-9)
    stats = divider_stats(off)
    assert stats.median == pytest.approx(0.3) and stats.n == len(off)
    assert divider_stats(np.zeros(0)) == ResidualStats(None, None, 0)
    moved = shapely.transform(ways, lambda xy: xy + np.array([0.0, 4.0]))
    assert np.median(divider_offsets(moved, oneway, [divider])) == pytest.approx(4.3)


def test_the_record_reads_with_and_without_the_divider_key(boston_align):
    path = next((boston_align / "alignment").glob("*.json"))
    doc = json.loads(path.read_text())
    record = AlignmentRecord.from_dict(doc)
    assert record.divider_offset_m is not None  # the generated nuScenes world has road dividers
    assert record.divider_offset_m.after.median is not None and record.divider_offset_m.after.median < 0.5
    older = {k: v for k, v in doc.items() if k != "divider_offset_m"}
    old_record = AlignmentRecord.from_dict(older)
    assert old_record.divider_offset_m is None and old_record.to_dict() == older
    again = DividerOffsets.from_dict(record.divider_offset_m.to_dict())
    assert again == record.divider_offset_m
