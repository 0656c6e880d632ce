"""SE(2)/SE(3) against pyquaternion (the devkit's own quaternion library) as the independent source."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pyquaternion import Quaternion

from sdprep.frames import Se2, Se3, quaternion_from_yaw, yaw_from_quaternion
from sdprep.frames.poses import rotation_from_quaternion, wrap_angle

angle = st.floats(-np.pi, np.pi, allow_nan=False)
coord = st.floats(-5000, 5000, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(yaw=angle)
def test_yaw_quaternion_round_trip_and_pyquaternion(yaw):
    q = quaternion_from_yaw(yaw)
    assert abs(wrap_angle(yaw_from_quaternion(q) - yaw)) < 1e-12
    assert np.allclose(rotation_from_quaternion(q), Quaternion(*q).rotation_matrix, atol=1e-12)
    # pyquaternion's yaw_pitch_roll[0] is the heading the devkit uses.
    assert abs(wrap_angle(Quaternion(*q).yaw_pitch_roll[0] - yaw)) < 1e-9


@settings(max_examples=100, deadline=None)
@given(w=st.floats(-1, 1), x=st.floats(-1, 1), y=st.floats(-1, 1), z=st.floats(-1, 1))
def test_rotation_from_quaternion_matches_pyquaternion(w, x, y, z):
    q = np.array([w, x, y, z])
    if np.linalg.norm(q) < 1e-3:
        return
    q = q / np.linalg.norm(q)
    assert np.allclose(rotation_from_quaternion(q), Quaternion(*q).rotation_matrix, atol=1e-9)
    se3 = Se3.from_quaternion(q, [1.0, 2.0, 3.0])
    assert np.allclose(rotation_from_quaternion(se3.quaternion), se3.rotation, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(x=coord, y=coord, yaw=angle, px=coord, py=coord)
def test_se2_inverse_and_transform(x, y, yaw, px, py):
    pose = Se2(np.array([[x, y, yaw]]))
    p_ego = np.array([[px, py]])
    p_map = pose.transform_points(p_ego)
    assert np.allclose(pose.inverse().transform_points(p_map), p_ego, atol=1e-6)
    ident = pose.compose(pose.inverse())
    assert np.allclose(ident.xy_yaw, 0.0, atol=1e-6)
    # ego x is forward: a point 1 m ahead lies along the heading
    ahead = pose.transform_points(np.array([[1.0, 0.0]]))[0] - [x, y]
    assert np.allclose(ahead, [np.cos(yaw), np.sin(yaw)], atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(yaw=angle, x=coord, y=coord)
def test_se3_compose_inverse(yaw, x, y):
    a = Se3.from_quaternion(quaternion_from_yaw(yaw), [x, y, 1.5])
    b = Se3.from_quaternion([0.5, -0.5, 0.5, -0.5], [1.7, 0.0, 1.5])
    ab = a.compose(b)
    pts = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]])
    assert np.allclose(ab.transform_points(pts), a.transform_points(b.transform_points(pts)), atol=1e-9)
    assert np.allclose(ab.inverse().transform_points(ab.transform_points(pts)), pts, atol=1e-6)
    assert abs(wrap_angle(a.to_se2().yaw_rad[0] - yaw)) < 1e-9
