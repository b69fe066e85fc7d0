"""Touchdown and capture on the platform (paper Table 1 zone, 0.5 m/s limit)."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from conftest import hover_thrust_action

from aerial_recovery_env.quadrotor import steady_flight_attitude
from aerial_recovery_env.sim import PLATFORM_LINK


def _drop(env, offset_p, vz, seed=1, steps=300, fraction=0.8):
    """Set the child just above the platform at ``offset_p`` (platform frame, m) moving
    down at ``vz`` (m/s) relative to it, in the attitude of steady flight at the platform's
    velocity, with ``fraction`` of that flight's thrust; run to the end."""
    env.reset(seed=seed)
    ms = env.truth().mother
    r = ms.rotation
    heading = np.arctan2(r[1, 0], r[0, 0])
    v = ms.platform_velocity + r[:, 2] * vz
    r_child, thrust = steady_flight_attitude(env.child_params, v, ms.acceleration, heading)
    # height of the CoG over the lowest corner of the (tilted) box, in the platform frame
    clearance = np.abs((r.T @ r_child)[2]) @ np.asarray(env.child_params.half_extents)
    p = ms.platform_position + r @ (np.asarray(offset_p, dtype=float) + [0, 0, clearance])
    env.set_child_state(p, ms.point_velocity(p) + r[:, 2] * vz, r_child)
    a = hover_thrust_action(env, fraction * thrust / (env.child_params.mass * 9.81))
    info = {}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return info


@pytest.mark.parametrize("scenario", ["hover", "circling"])
@pytest.mark.parametrize("x,y", [(0.0, 0.0), (0.3, -0.4), (-0.7, 0.6)])
def test_gentle_touchdown_inside_zone_is_captured(make_env, scenario, x, y):
    env = make_env(scenario=scenario)
    info = _drop(env, (x, y, 0.02), -0.2)
    assert info["outcome"] == "captured" and info["is_success"] is True
    # the reported error is where the CoG is held, measured here through PyBullet's own
    # platform link pose rather than the mother trajectory the environment uses
    w = env.world
    link = pb.getLinkState(w.mother, PLATFORM_LINK, computeForwardKinematics=True,
                           physicsClientId=w.cid)
    p_child, _ = pb.getBasePositionAndOrientation(w.child, physicsClientId=w.cid)
    r_wp = np.array(pb.getMatrixFromQuaternion(link[5])).reshape(3, 3)
    rel = r_wp.T @ (np.asarray(p_child) - np.asarray(link[4]))
    assert info["landing_error_m"] == pytest.approx(np.hypot(rel[0], rel[1]), abs=0.01)
    # flat touchdowns stay where they were set down; at 11.5 m/s the child flies ~30 deg
    # nose-down relative to the platform and pivots on its front edge by a few cm
    tol = 0.03 if scenario == "hover" else 0.12
    assert info["landing_error_m"] == pytest.approx(np.hypot(x, y), abs=tol)
    assert info["touchdown_speed_mps"] < 0.5
    assert env.world.captured
    assert info["reward_terms"]["capture"] > 0


def test_touchdown_off_zone_is_not_captured(make_env):
    env = make_env(scenario="hover")
    # CoG beyond the 1 m zone: the child lands across the rim
    info = _drop(env, (1.12, 0.0, 0.1), -0.2)
    assert info["outcome"] == "crashed_platform" and info["is_success"] is False
    assert not env.world.captured


@pytest.mark.parametrize("scenario", ["hover", "circling"])
def test_fast_touchdown_is_a_hard_landing(make_env, scenario):
    env = make_env(scenario=scenario)
    info = _drop(env, (0.0, 0.0, 0.02), -1.0)
    assert info["outcome"] == "hard_landing" and info["is_success"] is False
    assert info["touchdown_speed_mps"] == pytest.approx(1.0, abs=0.1)
    assert not env.world.captured


def test_speed_limit_is_the_setting(make_env):
    env = make_env(scenario="hover", touchdown_speed_limit=1.5)
    info = _drop(env, (0.0, 0.0, 0.02), -1.0)
    assert info["outcome"] == "captured"


def test_hitting_the_airframe_is_a_crash(make_env):
    env = make_env(scenario="hover")
    env.reset(seed=0)
    ms = env.truth().mother
    # beside the fuselage, below the platform, flying into the wing's leading edge
    p = ms.position + ms.rotation @ np.array([0.0, 1.5, -0.05])
    env.set_child_state(p, ms.velocity + ms.rotation @ np.array([0.0, -1.0, 0.0]))
    info = {}
    for _ in range(200):
        _, _, term, _, info = env.step(hover_thrust_action(env))
        if term:
            break
    assert info["outcome"] in ("crashed_mother", "crashed_platform")
