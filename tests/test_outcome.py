"""The outcome rules and the reward on numbers alone (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerial_recovery_env.config import make_scenario
from aerial_recovery_env.mother import MotherState
from aerial_recovery_env.outcome import PLATFORM_CONTACT_TIMEOUT, TouchdownJudge
from aerial_recovery_env.reward import REWARD_WEIGHTS, Reward, funnel_distance

SC = make_scenario("hover", capture_rule="lenient")
"""The lenient rule (the ideal loop's); the strict one is built where it is tested."""
REST = 0.05
DT = 0.002
Z = np.zeros(3)
EYE = np.eye(3)
P_WP = np.array([13.0, 0.0, 4.3])


def _judge(airborne: bool = True) -> TouchdownJudge:
    j = TouchdownJudge(SC, REST, DT)
    j.reset(airborne=airborne)
    return j


def _land(j: TouchdownJudge, rel: tuple[float, float, float], v: tuple[float, float, float],
          r_wb: np.ndarray = EYE) -> None:
    if j.contacts({"platform"}):
        j.platform_contact(P_WP + np.asarray(rel), r_wb, np.asarray(v), P_WP, EYE, Z, Z)


def test_gentle_central_touchdown_is_captured_with_its_error():
    j = _judge()
    _land(j, (0.3, -0.4, REST), (0.0, 0.0, -0.3))
    assert j.outcome == "captured"
    assert j.landing_error == pytest.approx(0.5)
    assert j.touchdown_speed == pytest.approx(0.3)


def test_hard_touchdown_is_judged_at_the_first_contact():
    j = _judge()
    _land(j, (0.0, 0.0, REST), (0.0, 0.3, -0.45))
    assert j.outcome == "hard_landing"
    assert j.touchdown_speed == pytest.approx(math.hypot(0.3, 0.45))


def test_the_touchdown_speed_is_relative_to_the_platform_point_under_the_cog():
    j = _judge()
    w = np.array([0.0, 0.0, 0.5])                      # she turns at 0.5 rad/s
    v_wp = np.array([11.5, 0.0, 0.0])
    p = P_WP + np.array([0.0, 1.0, REST])
    v = v_wp + np.cross(w, p - P_WP) + np.array([0.0, 0.0, -0.2])
    j.contacts({"platform"})
    j.platform_contact(p, EYE, v, P_WP, EYE, v_wp, w)
    assert j.touchdown_speed == pytest.approx(0.2)


def test_off_zone_contact_and_tilt_and_timeout():
    j = _judge()
    _land(j, (1.05, 0.0, REST), (0.0, 0.0, -0.1))
    assert j.outcome == "crashed_platform"
    j = _judge()
    c, s = math.cos(1.0), math.sin(1.0)            # 57 deg of roll: the magnet cannot hold
    _land(j, (0.0, 0.0, REST), (0.0, 0.0, -0.1), np.array([[1, 0, 0], [0, c, -s], [0, s, c]]))
    assert j.outcome is None
    for _ in range(int(PLATFORM_CONTACT_TIMEOUT / DT) + 1):
        _land(j, (0.0, 0.0, REST + 0.2), (0.0, 0.0, 0.0))
    assert j.outcome == "crashed_platform"


def test_airframe_ground_and_bounds():
    j = _judge()
    assert not j.contacts({"airframe", "platform"})
    assert j.outcome == "crashed_mother"
    j = _judge(airborne=False)
    assert not j.contacts({"ground"}) and j.outcome is None   # still on the take-off spot
    j.airborne = True
    j.contacts({"ground"})
    assert j.outcome == "crashed_ground"
    j = _judge()
    j.bounds(np.array([13.0 + SC.max_separation + 1.0, 0.0, 5.0]), P_WP)
    assert j.outcome == "out_of_bounds"
    j = _judge()
    j.bounds(np.array([0.0, 0.0, -2.0]), P_WP)
    assert j.outcome == "crashed_ground"


def _mother() -> MotherState:
    return MotherState.from_euler_rates(P_WP - [0, 0, 0.3], np.zeros(3), np.zeros(3),
                                        (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.3)


def test_progress_is_potential_based():
    """Summed over any path, the progress terms are the change of the potential only."""
    m = _mother()
    rw = Reward(REST)
    rng = np.random.default_rng(0)
    p0 = P_WP + np.array([8.0, -3.0, 6.0])
    rw.reset(SC, p0, m)
    total, p = 0.0, p0
    a = np.zeros(4)
    for _ in range(50):
        p = p + rng.normal(0.0, 0.3, 3)
        total += rw.terms(p, Z, EYE, Z, m, a, a.astype(np.float32), None, math.nan)["progress"]
    d0 = funnel_distance(p0, m, REST, SC.safe_height)
    d1 = funnel_distance(p, m, REST, SC.safe_height)
    assert total == pytest.approx(REWARD_WEIGHTS["progress"] * (d0 - d1))


def test_end_terms():
    m = _mother()
    rw = Reward(REST)
    rw.reset(SC, P_WP, m)
    a = np.zeros(4)
    cap = rw.terms(P_WP, Z, EYE, Z, m, a, a.astype(np.float32), "captured", 0.5)
    assert cap["capture"] == pytest.approx(REWARD_WEIGHTS["capture"] * 0.75)
    bad = rw.terms(P_WP, Z, EYE, Z, m, a, a.astype(np.float32), "hard_landing", math.nan)
    assert bad["failure"] == REWARD_WEIGHTS["failure"] and bad["capture"] == 0.0


def test_strict_rule_judges_every_contact_of_a_bounce_and_waits_to_settle():
    strict = make_scenario("hover", capture_rule="strict")
    half = (0.2, 0.2, 0.05)

    def judge() -> TouchdownJudge:
        j = TouchdownJudge(strict, REST, DT, half)
        j.reset(airborne=True)
        return j

    # a bounce: the first contact gentle, the second too hard -> hard landing
    j = judge()
    _land(j, (0.0, 0.0, REST), (0.0, 0.0, -0.3))
    assert j.outcome is None
    j.contact_lost()
    _land(j, (0.0, 0.0, REST), (0.0, 0.0, -0.6))
    assert j.outcome == "hard_landing" and j.touchdown_speed == pytest.approx(0.6)
    # the lenient rule judged the first contact only
    lenient = _judge()
    _land(lenient, (0.0, 0.0, REST), (0.0, 0.0, -0.3))
    assert lenient.outcome == "captured"
    # settled on the floor: captured after SETTLE_TIME of slow contact, not at the touch
    from aerial_recovery_env.outcome import SETTLE_TIME

    j = judge()
    _land(j, (0.1, 0.0, REST), (0.0, 0.0, -0.3))
    assert j.outcome is None
    steps = 0
    while j.outcome is None and steps < 1000:
        _land(j, (0.1, 0.0, REST), (0.0, 0.0, -0.01))
        steps += 1
    assert j.outcome == "captured" and steps * DT == pytest.approx(SETTLE_TIME, abs=DT)
    assert j.landing_error == pytest.approx(0.1)
    # on the rim: the footprint crosses the rim's inner edge -> a rotor strike
    j = judge()
    _land(j, (0.9, 0.0, REST + 0.08), (0.0, 0.0, -0.1))
    assert j.outcome == "crashed_platform"
    # against the rim wall, on the floor, is still on the floor
    j = judge()
    for _ in range(100):
        _land(j, (0.8, 0.0, REST), (0.0, 0.0, 0.0))
    assert j.outcome == "captured"
