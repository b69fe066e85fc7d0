"""The landing state machine's rules beyond the paper's: the low-passed steady test and the
filter's confidence through a short tag gap."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.mission import Mission
from baselines.settings import PolicyConfig

P = np.array([0.0, 0.0, 10.0])


def _tracking(cfg):
    m = Mission(cfg)
    m.phase = "track"
    m.tracked = True
    return m


def _steps_to_land(cfg, speeds):
    """Control steps until ``land`` under a relative speed that swings as ``speeds``."""
    m = _tracking(cfg)
    for k, s in enumerate(speeds):
        m.advance(P, P, 0.1, 2.5, 0.0, s)
        if m.phase == "land":
            return k + 1
    return None


def test_the_steady_test_on_low_passed_values_sees_through_gust_swings():
    # the relative speed swings 0.1 <-> 0.8 m/s each half second (mean 0.45 < 0.5)
    swing = [0.1 if (k // 50) % 2 == 0 else 0.8 for k in range(2000)]
    assert _steps_to_land(PolicyConfig(), swing) is None          # the raw test never holds
    k = _steps_to_land(PolicyConfig(steady_filter=1.0), swing)
    assert k is not None and k < 600
    # a steadily fast child is not steady either way
    assert _steps_to_land(PolicyConfig(steady_filter=1.0), [0.8] * 2000) is None


def _landing(cfg, since_fix, est_std, height=1.5):
    m = _tracking(cfg)
    m.phase = "land"
    m.attempts = 1
    m.offset = height
    m.advance(P, P, 0.1, height, since_fix, 0.1, est_std)
    return m


def test_the_landing_command_relaxes_its_speed_bound_after_the_patience():
    """With ``steady_patience`` a child that has tracked that long without a landing command
    is held to ``steady_speed_late`` instead of ``steady_speed``: 0.6 m/s of relative speed,
    never steady by the first bound, is commanded to land 1.5 s after 20 s; 0.9 m/s is not,
    and without the patience 0.6 m/s never is (the paper's)."""
    patient = PolicyConfig(steady_filter=1.0, steady_patience=20.0, steady_speed_late=0.75)
    k = _steps_to_land(patient, [0.6] * 4000)
    assert k is not None and 2000 + 150 <= k <= 2000 + 150 + 1
    assert _steps_to_land(patient, [0.9] * 4000) is None
    assert _steps_to_land(PolicyConfig(steady_filter=1.0), [0.6] * 4000) is None
    # the patience counts tracking time: a child commanded early is not delayed by it
    assert _steps_to_land(patient, [0.3] * 4000) == _steps_to_land(
        PolicyConfig(steady_filter=1.0), [0.3] * 4000)


def test_a_short_tag_gap_is_flown_through_while_the_filter_is_confident():
    paper = PolicyConfig()
    assert _landing(paper, paper.tag_timeout + 0.05, 0.02).phase == "climb"
    cfg = PolicyConfig(lost_std=0.1, lost_timeout=1.0)
    m = _landing(cfg, 0.6, 0.02)
    assert m.phase == "land" and m.aborts == []
    m = _landing(cfg, 0.6, 0.2)                                   # unsure: broken off
    assert m.phase == "climb" and m.aborts == ["tag_lost"]
    assert _landing(cfg, 1.1, 0.02).phase == "climb"             # too long, however sure


def test_the_windy_default_flies_through_a_longer_gap_than_the_calm_one():
    """``tracking-gust`` keeps a landing through 2.5 s without a fix (a child tilted by gusts
    loses the tag for longer just above the blind height), ``tracking`` through 1 s."""
    from baselines.settings import PRESETS

    calm, windy = (PolicyConfig(**PRESETS[name]) for name in ("tracking", "tracking-gust"))
    assert _landing(calm, 2.0, 0.02).phase == "climb"
    assert _landing(windy, 2.0, 0.02).phase == "land"
    assert _landing(windy, 2.6, 0.02).phase == "climb"
    assert _landing(windy, 2.0, 0.2).phase == "climb"             # unsure: broken off


def test_the_flare_eases_the_blind_sink_and_the_land_detector_follows_it():
    from baselines.mission import blind_sink_rate

    cfg = PolicyConfig(flare_height=0.4, flare_floor=0.5)
    assert blind_sink_rate(cfg, 0.6) == cfg.final_descent_rate
    assert np.isclose(blind_sink_rate(cfg, 0.3), 0.75 * cfg.final_descent_rate)
    assert np.isclose(blind_sink_rate(cfg, 0.05), 0.5 * cfg.final_descent_rate)
    assert blind_sink_rate(PolicyConfig(), 0.05) == PolicyConfig().final_descent_rate
    # sinking at the eased rate is not a stall: the detector's threshold eases with it
    m = Mission(cfg)
    m.phase = "land"
    support = 0.8 + 2 * cfg.land_detect_accel
    assert not any(m.touchdown(0.05, 0.8 * blind_sink_rate(cfg, 0.05), 0.8) for _ in range(50))
    # supported, sinking at 0.06 m/s: slower than half the paper's 0.2, not than half 0.1
    assert not any(m.touchdown(0.05, 0.06, support) for _ in range(50))
    assert any(m.touchdown(0.05, 0.0, support) for _ in range(50))


def test_the_labelling_mode_reapproaches_a_platform_left_far_behind():
    """Tracking 10 m off the platform: the default machine keeps tracking; with
    ``reapproach_distance`` (the labelling mode) it flies the approach again."""
    for phase in ("track", "land", "climb"):
        m = _tracking(PolicyConfig())
        m.phase = phase
        m.advance(P, P, 10.0, 2.5, 0.0, 0.1)
        assert m.phase != "approach"
        m = _tracking(PolicyConfig(reapproach_distance=6.0))
        m.phase, m.offset = phase, 0.5
        m.advance(P, P, 10.0, 2.5, 0.0, 0.1)
        assert m.phase == "approach" and m.offset == m.cfg.safe_height
    m = _tracking(PolicyConfig(reapproach_distance=6.0))
    m.advance(P, P, 5.0, 2.5, 0.0, 0.1)
    assert m.phase == "track"


def test_the_jolt_meter_sees_a_kink_in_the_body_rate_not_a_smooth_manoeuvre():
    from baselines.mission import JoltMeter

    meter = JoltMeter()
    # a steady angular acceleration of 50 rad/s^2 (0.5 rad/s a step): no jolt
    smooth = [meter(np.array([0.5 * k, 0.0, 0.0])) for k in range(10)]
    assert max(smooth) < 1e-9
    # an impact: the rate jumps by 0.6 rad/s about another axis within one step
    assert meter(np.array([5.0, 0.6, 0.0])) > 0.5


def test_the_jolt_lands_the_child_at_once_but_only_in_the_blind_descent():
    cfg = PolicyConfig(land_detect_jolt=0.3, land_detect_support=False)
    m = Mission(cfg)
    m.phase = "land"
    high = cfg.blind_height + 0.2
    assert not m.touchdown(high, 0.2, 0.0, jolt=1.0)             # above it: a manoeuvre
    assert not m.touchdown(0.05, 0.2, 0.0, jolt=0.25)             # under the limit
    assert m.touchdown(0.05, 0.2, 0.0, jolt=0.35) and m.phase == "landed"
    # without the support test, a stalled, supported child is not counted as landed ...
    m = Mission(cfg)
    m.phase = "land"
    assert not any(m.touchdown(0.05, 0.0, 0.8 + 2 * cfg.land_detect_accel) for _ in range(50))
    # ... and with it (the default), it is
    m = Mission(PolicyConfig(land_detect_jolt=0.3))
    m.phase = "land"
    m.touchdown(0.05, 0.0, 0.8)
    assert any(m.touchdown(0.05, 0.0, 0.8 + 2 * cfg.land_detect_accel) for _ in range(50))


def test_the_blind_descent_holds_its_sink_while_sliding_over_the_platform():
    from baselines.mission import blind_sink_rate

    cfg = PolicyConfig(sink_hold_speed=0.4)
    full = cfg.final_descent_rate
    assert blind_sink_rate(cfg, 0.3, 0.1) == full
    assert np.isclose(blind_sink_rate(cfg, 0.3, 0.3), 0.5 * full)
    assert blind_sink_rate(cfg, 0.3, 0.5) == 0.0
    assert blind_sink_rate(PolicyConfig(), 0.3, 0.5) == full            # off: the paper's


def test_the_climbing_hold_climbs_past_the_hold_speed_on_the_holds_slope():
    """``sink_hold_climb``: past the hold speed the blind descent climbs, on the hold's own
    slope (2 full rates per hold speed), down to that fraction of the sink rate; under the
    hold speed it is the stopping hold's, and out of [0, 1] it is refused by name."""
    from baselines.mission import blind_sink_rate

    stop, climb = PolicyConfig(sink_hold_speed=0.4), PolicyConfig(sink_hold_speed=0.4,
                                                                  sink_hold_climb=0.5)
    full = climb.final_descent_rate
    for sliding in (0.1, 0.3, 0.4):
        assert blind_sink_rate(climb, 0.3, sliding) == blind_sink_rate(stop, 0.3, sliding)
    assert np.isclose(blind_sink_rate(climb, 0.3, 0.45), -0.25 * full)
    assert np.isclose(blind_sink_rate(climb, 0.3, 0.5), -0.5 * full)
    assert np.isclose(blind_sink_rate(climb, 0.3, 2.0), -0.5 * full)
    assert blind_sink_rate(stop, 0.3, 2.0) == 0.0
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="sink_hold_climb must be in \\[0, 1\\]"):
            PolicyConfig(sink_hold_climb=bad)


def test_the_heave_hold_counts_her_vertical_speed_with_the_slide():
    """With ``sink_hold_heave`` the sink hold judges the horizontal slide and the platform's
    vertical speed together: a mother heaving at 0.4 m/s stops the sink of a child that is
    not sliding at all, which the horizontal hold alone lets sink at the full rate."""
    from baselines.mission import blind_sink_rate, hold_speed

    child = np.array([10.0, 0.0, -0.2])
    heaving = np.array([10.0, 0.0, 0.4])
    plain = PolicyConfig(sink_hold_speed=0.4)
    heave = PolicyConfig(sink_hold_speed=0.4, sink_hold_heave=True)
    assert hold_speed(plain, heaving, child) == 0.0
    assert hold_speed(heave, heaving, child) == 0.4
    sliding = np.array([10.3, 0.4, 0.3])  # 0.5 m/s horizontally, 0.3 m/s up
    assert np.isclose(hold_speed(plain, sliding, child), 0.5)
    assert np.isclose(hold_speed(heave, sliding, child), np.hypot(0.5, 0.3))
    assert blind_sink_rate(plain, 0.3, hold_speed(plain, heaving, child)) == 0.2
    assert blind_sink_rate(heave, 0.3, hold_speed(heave, heaving, child)) == 0.0
