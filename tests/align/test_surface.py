"""The centre field's cross-sections: the walks that skip work give the whole walk's answer exactly."""

from __future__ import annotations

import numpy as np

from sdprep.align.surface import CentreField
from sdprep.datasets import get_adapter


class WholeWalk(CentreField):
    """Every point walked over the whole -30 .. +30 m (the first walk is the whole one: no shortcut)."""

    WINDOW_M = 30.0


def test_cross_sections_equal_the_whole_walk(boston_world):
    adapter = get_adapter("nuscenes")
    city = adapter.city(boston_world.city)
    surface = adapter.road_surface(boston_world.dataroot, city.name)
    b = surface.bounds
    bounds = (b[0] - 60, b[1] - 60, b[2] + 60, b[3] + 60)
    fast, whole = CentreField(surface, bounds), WholeWalk(surface, bounds)
    rng = np.random.default_rng(0)
    # points over the map and around it (on roads, beside them, far off), normals in every direction
    n = 20_000
    points = np.column_stack([rng.uniform(bounds[0], bounds[2], n), rng.uniform(bounds[1], bounds[3], n)])
    angle = rng.uniform(0, 2 * np.pi, n)
    normals = np.column_stack([np.cos(angle), np.sin(angle)])
    a, w = fast.cross_sections(points, normals), whole.cross_sections(points, normals)
    for name in ("offset_m", "width_m", "valid", "reached"):
        assert np.array_equal(getattr(a, name), getattr(w, name)), name
    # the sample holds each case the shortcuts decide: sections near their point, far from it
    # (beyond the first walk's 10 m), and lines with no surface along them at all
    near = a.reached & (np.abs(a.offset_m) < 5)
    far = a.reached & (np.abs(a.offset_m) > 12)
    assert near.sum() > 100 and far.sum() > 100 and (~a.reached).sum() > 100
