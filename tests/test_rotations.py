from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_recovery_env.rotations import (
    axis_angle_to_rot,
    euler_to_quat,
    euler_to_rot,
    hat,
    quat_to_rot,
    rot_to_euler,
    rot_to_quat,
    vee,
)

angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))


@settings(max_examples=300, deadline=None)
@given(angles)
def test_round_trips(e):
    r = euler_to_rot(*e)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(r) - 1.0) < 1e-12
    np.testing.assert_allclose(quat_to_rot(rot_to_quat(r)), r, atol=1e-12)
    np.testing.assert_allclose(quat_to_rot(euler_to_quat(*e)), r, atol=1e-12)
    np.testing.assert_allclose(euler_to_rot(*rot_to_euler(r)), r, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3), angles)
def test_frame_transforms_invert(v, e):
    r = euler_to_rot(*e)
    v = np.asarray(v)
    np.testing.assert_allclose(r.T @ (r @ v), v, atol=1e-12)
    np.testing.assert_allclose(vee(hat(v)), v)
    np.testing.assert_allclose(hat(v) @ np.array([1.0, 2.0, 3.0]), np.cross(v, [1.0, 2.0, 3.0]),
                               atol=1e-12)
    rv = axis_angle_to_rot(v)
    np.testing.assert_allclose(rv @ rv.T, np.eye(3), atol=1e-12)
