"""Touchdown and capture on the platform (paper Table 1 zone, 0.5 m/s limit)."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from conftest import hover_thrust_action

from aerial_recovery_env.quadrotor import steady_flight_attitude
from aerial_recovery_env.sim import PLATFORM_LINK


def _drop(env, offset_p, vz, seed=1, steps=300, fraction=0.8, idle_on_contact=False):
    """Set the child just above the platform at ``offset_p`` (platform frame, m) moving
    down at ``vz`` (m/s) relative to it, in the attitude of steady flight at the platform's
    velocity, with ``fraction`` of that flight's thrust; run to the end. With
    ``idle_on_contact`` the thrust goes to zero once it has touched (a land detector)."""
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
    idle = hover_thrust_action(env, 0.0)
    info = {}
    for _ in range(steps):
        touched = idle_on_contact and not np.isnan(env.truth().touchdown_speed)
        _, _, term, trunc, info = env.step(idle if touched else a)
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


@pytest.mark.parametrize("x", [0.85, 0.92, 0.98])
def test_rim_drops_are_captured_by_the_lenient_rule_only(make_env, x):
    """Dropped level and slowly with the CoG at platform x = 0.85-0.98 m, the 0.4 m airframe
    comes to rest on the 0.08 m rim: inside the lenient rule's 0.1 m height window, so it
    counts as captured there; under the strict rule its rotors strike the rim."""
    lenient = _drop(make_env(scenario="hover"), (x, 0.0, 0.1), -0.1, steps=400)
    assert lenient["outcome"] == "captured"
    strict = _drop(make_env(scenario="hover", capture_rule="strict"), (x, 0.0, 0.1), -0.1,
                   steps=400)
    assert strict["outcome"] == "crashed_platform", strict["outcome"]


@pytest.mark.parametrize("scenario", ["hover", "circling"])
def test_gentle_central_landing_is_captured_by_the_strict_rule(make_env, scenario):
    """Set down 2 cm over the floor; the motors idle after the first contact (as a land
    detector sets them), so the child stops on the platform and settles."""
    env = make_env(scenario=scenario, capture_rule="strict")
    info = _drop(env, (0.2, -0.1, 0.02), -0.2, idle_on_contact=True)
    assert info["outcome"] == "captured", info["outcome"]
    assert info["touchdown_speed_mps"] < 0.5 and env.world.captured
    tol = 0.03 if scenario == "hover" else 0.12
    assert info["landing_error_m"] == pytest.approx(np.hypot(0.2, 0.1), abs=tol)
