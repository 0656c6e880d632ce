"""The map-frame similarity (docs/contract.md section 5's ``refinement``): properties and hand values.

Expected points are computed here with their own cos / sin, never through sdprep's matrices.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sdprep.errors import ConfigError
from sdprep.frames.poses import rotation_2d
from sdprep.frames.similarity import Similarity

shift = st.floats(-1000.0, 1000.0, allow_nan=False)
yaw = st.floats(-180.0, 180.0, allow_nan=False)
scale = st.floats(0.5, 2.0, allow_nan=False)
coord = st.floats(-5000.0, 5000.0, allow_nan=False)
similarities = st.builds(Similarity, shift, shift, yaw, scale)
points = st.lists(st.tuples(coord, coord), min_size=1, max_size=8).map(
    lambda p: np.array(p, dtype=np.float64)
)


def by_hand(sim: Similarity, p: np.ndarray) -> np.ndarray:
    """p' = scale * R(yaw) * p + t, written out component by component."""
    a = math.radians(sim.yaw_deg)
    x, y = p[:, 0], p[:, 1]
    return np.column_stack(
        [
            sim.scale * (math.cos(a) * x - math.sin(a) * y) + sim.dx_m,
            sim.scale * (math.sin(a) * x + math.cos(a) * y) + sim.dy_m,
        ]
    )


def close(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal to 1e-9 relative to the coordinates' size (float64 rounding of a few operations)."""
    return bool(np.allclose(a, b, rtol=0.0, atol=1e-9 * max(1.0, float(np.abs(b).max()))))


def test_hand_values():
    # 90 deg left, doubled, then shifted: (1, 0) -> (0, 2) -> (1, 4)
    sim = Similarity(1.0, 2.0, 90.0, 2.0)
    assert np.allclose(sim.apply(np.array([[1.0, 0.0]])), [[1.0, 4.0]], atol=1e-12)
    assert np.allclose(sim.inverse_apply(np.array([[1.0, 4.0]])), [[1.0, 0.0]], atol=1e-12)
    assert np.allclose(sim.rotate(np.array([[1.0, 0.0]])), [[0.0, 1.0]], atol=1e-15)
    inv = sim.inverse()
    # R(-90) (p' - t) / 2: t' = -(R(-90) t) / 2 = -(2, -1) / 2
    assert (inv.dx_m, inv.dy_m, inv.yaw_deg, inv.scale) == pytest.approx((-1.0, 0.5, -90.0, 0.5))
    # about (10, 0), a half turn maps (11, 0) to (9, 0) and keeps (10, 0)
    half = Similarity.about((10.0, 0.0), 180.0)
    assert np.allclose(
        half.apply(np.array([[11.0, 0.0], [10.0, 0.0]])), [[9.0, 0.0], [10.0, 0.0]], atol=1e-12
    )
    assert (half.dx_m, half.dy_m) == pytest.approx((20.0, 0.0), abs=1e-12)


def test_rotation_2d_is_the_counter_clockwise_rotation():
    assert np.allclose(rotation_2d(math.pi / 2), [[0.0, -1.0], [1.0, 0.0]], atol=1e-16)
    batch = rotation_2d(np.array([0.0, math.pi / 6]))
    assert batch.shape == (2, 2, 2)
    assert np.allclose(batch[1], [[math.sqrt(3) / 2, -0.5], [0.5, math.sqrt(3) / 2]], atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(sim=similarities, p=points)
def test_apply_is_scale_rotation_translation(sim, p):
    assert close(sim.apply(p), by_hand(sim, p))
    m = sim.matrix()
    assert close(p @ m[:, :2].T + m[:, 2], by_hand(sim, p))


@settings(max_examples=200, deadline=None)
@given(sim=similarities, p=points)
def test_inverse_undoes_apply_and_composes_to_identity(sim, p):
    assert close(sim.inverse_apply(sim.apply(p)), p)
    assert close(sim.inverse().apply(sim.apply(p)), p)
    for ident in (sim.compose(sim.inverse()), sim.inverse().compose(sim)):
        assert abs(ident.dx_m) < 1e-9 * max(1.0, abs(sim.dx_m) + abs(sim.dy_m)) / min(sim.scale, 1.0)
        assert abs(ident.dy_m) < 1e-9 * max(1.0, abs(sim.dx_m) + abs(sim.dy_m)) / min(sim.scale, 1.0)
        assert abs(ident.yaw_deg) < 1e-9 and ident.scale == pytest.approx(1.0, abs=1e-12)
    assert sim.inverse().inverse().to_dict() == pytest.approx(sim.to_dict(), rel=1e-12, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(a=similarities, b=similarities, p=points)
def test_compose_is_b_then_a(a, b, p):
    ab = a.compose(b)
    assert close(ab.apply(p), a.apply(b.apply(p)))
    assert close(ab.apply(p), by_hand(a, by_hand(b, p)))
    assert ab.scale == pytest.approx(a.scale * b.scale, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(cx=coord, cy=coord, yaw_deg=yaw, k=scale, dx=shift, dy=shift, p=points)
def test_about_keeps_the_centre_fixed_and_rotates_about_it(cx, cy, yaw_deg, k, dx, dy, p):
    centre = np.array([[cx, cy]])
    fixed = Similarity.about((cx, cy), yaw_deg, k)
    assert close(fixed.apply(centre), centre)
    sim = Similarity.about((cx, cy), yaw_deg, k, dx, dy)
    assert (sim.yaw_deg, sim.scale) == (yaw_deg, k)
    assert close(sim.apply(centre), centre + [dx, dy])
    # q = k R (p - c) + c + d, by hand
    about_origin = Similarity(dx, dy, yaw_deg, k)
    assert close(sim.apply(p), by_hand(about_origin, p - centre) + centre)
    rad = Similarity.about_radians((cx, cy), math.radians(yaw_deg), k, dx, dy)
    assert close(rad.apply(p), sim.apply(p)) and rad.yaw_deg == pytest.approx(yaw_deg, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(sim=similarities)
def test_to_dict_round_trips_through_json(sim):
    doc = json.loads(json.dumps(sim.to_dict()))
    assert set(doc) == {"dx_m", "dy_m", "yaw_deg", "scale"}
    assert Similarity.from_dict(doc) == sim


def test_bad_values_name_the_field_and_the_value():
    with pytest.raises(ConfigError, match=r"scale must be > 0, got 0\.0"):
        Similarity(scale=0.0)
    with pytest.raises(ConfigError, match=r"dy_m must be a finite number, got nan"):
        Similarity(dy_m=float("nan"))
    with pytest.raises(ConfigError, match=r"yaw_deg must be a finite number, got inf"):
        Similarity(yaw_deg=math.inf)
    with pytest.raises(ConfigError, match=r"missing \['scale'\], unknown \['yaw'\]"):
        Similarity.from_dict({"dx_m": 0.0, "dy_m": 0.0, "yaw_deg": 0.0, "yaw": 0.0})
    with pytest.raises(ConfigError, match="refinement dx_m must be a number, got '1'"):
        Similarity.from_dict({"dx_m": "1", "dy_m": 0.0, "yaw_deg": 0.0, "scale": 1.0})
