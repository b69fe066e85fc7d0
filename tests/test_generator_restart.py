"""The generator's model restarted on its reference when it swings off it
(:meth:`baselines.mpc.MPCGenerator.restart_if_off`, :attr:`PolicyConfig.track_resync`)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.kalman import predict_window
from baselines.mpc import MPCConfig, MPCGenerator
from baselines.presets import TRACKING_SETTINGS

SPEED = 11.5
LEAD = 0.15


def _fly(offset, limit=None, seconds=15.0):
    """The model's along-track gaps from its reference's first point, step by step, on a
    straight 11.5 m/s track flown with the default tracking weights, started ``offset``
    (position m, velocity m/s, acceleration m/s^2) off it along the track; ``limit``: the
    restart's gap (None: none)."""
    q = TRACKING_SETTINGS["track_q"]
    gen = MPCGenerator(MPCConfig(q=q, q_final=q, jerk_reference=True))
    dp, dv, da = offset
    # offset from the reference's first point less a step (the model's next position)
    gen.sync(np.array([SPEED * LEAD + dp, 0.0, 5.0]), np.array([SPEED + dv, 0.0, 0.0]),
             np.array([da, 0.0, 0.0]))
    taus = LEAD + gen.cfg.dt * np.arange(1, gen.cfg.horizon + 1)
    zero = np.zeros(3)
    gaps = []
    for k in range(int(seconds / gen.cfg.dt)):
        t = k * gen.cfg.dt
        rp, rv, ra = predict_window(np.array([SPEED * t, 0.0, 5.0]),
                                    np.array([SPEED, 0.0, 0.0]), zero, zero, taus)
        gen.restart_if_off(rp[0], rv[0], ra[0], limit, gen.cfg.dt, zero)
        out = gen.step(rp, rv, ra, gen.state[:, 0], gen.state[:, 1], gen.state[:, 2],
                       ref_j=zero)
        gaps.append(out.position[0] - rp[0, 0])
    return np.abs(np.array(gaps)), gen


@pytest.mark.parametrize("offset", [(0.0, -4.0, 0.0), (-0.5, -3.5, 0.0)])
def test_the_tracking_weights_swing_off_a_velocity_error_and_the_restart_catches_it(offset):
    # under the jerk-rate bound the model cannot turn its jerk round within the 0.4 s
    # horizon: 0.5 m behind and falling back at 3.5 m/s it swings out by tens of metres
    # (on randomized seed 6031 at 77 s the model was 1.8 m behind at 3.8 m/s, after a
    # swing that had grown from 0.4 m over 4 s in moderate turbulence)
    free, gen = _fly(offset)
    assert free[300:].max() > 10.0 and gen.restarts == 0
    held, gen = _fly(offset, limit=0.6)
    assert gen.restarts == 1
    assert held.max() <= 0.6 + 1e-9 and held[-100:].max() < 0.01


def test_a_model_on_its_reference_is_never_restarted():
    gaps, gen = _fly((0.5, 0.0, 0.0), limit=0.6)
    assert gen.restarts == 0 and gaps[-100:].max() < 0.01


def test_the_restart_keeps_the_vertical_axis_and_the_bounds():
    gen = MPCGenerator(MPCConfig())
    c = gen.cfg
    gen.sync(np.array([0.0, 0.0, 7.0]), np.array([1.0, 2.0, -0.4]), np.array([0.5, 0.0, 0.3]),
             jerk=np.array([0.0, 0.0, 1.5]))
    z_before, uz_before = gen.state[2].copy(), float(gen.u_prev[2])
    target = np.array([3.0, 4.0, 99.0])
    # within the limit, or without one: only the gap, measured from the next position
    gap = gen.restart_if_off(target, np.zeros(3), np.zeros(3), None, 0.01)
    assert gap == pytest.approx(np.hypot(3.0 - 0.01, 4.0 - 0.02))
    assert gen.restart_if_off(target, np.zeros(3), np.zeros(3), 10.0, 0.01) == gap
    assert gen.restarts == 0 and gen.state[0, 0] == 0.0
    v, a, j = np.array([50.0, -1.0, 9.0]), np.array([-30.0, 2.0, 9.0]), np.array([99.0, -3.0, 9.0])
    assert gen.restart_if_off(target, v, a, 1.0, 0.01, j) == 0.0
    assert gen.restarts == 1
    np.testing.assert_allclose(gen.state[:2, 0], [3.0 - 0.5, 4.0 + 0.01])
    np.testing.assert_allclose(gen.state[:2, 1], [c.v_max, -1.0])
    np.testing.assert_allclose(gen.state[:2, 2], [-c.a_max, 2.0])
    np.testing.assert_allclose(gen.u_prev[:2], [c.u_max[0], -3.0])
    np.testing.assert_array_equal(gen.state[2], z_before)
    assert gen.u_prev[2] == uz_before



def test_the_restart_looks_ahead_and_leaves_a_far_vehicle_to_the_resynchronisation():
    gen = MPCGenerator(MPCConfig())
    ahead = gen.cfg.horizon * gen.cfg.dt
    on = np.array([0.0, 0.0, 5.0])
    # on its reference's point but 2 m/s faster: the gap is nil, carried over the horizon
    # it is 0.8 m
    gen.sync(on - 0.01 * np.array([12.0, 0.0, 0.0]), np.array([12.0, 0.0, 0.0]), np.zeros(3))
    ref_v = np.array([10.0, 0.0, 0.0])
    assert gen.restart_if_off(on, ref_v, np.zeros(3), 2.0 * ahead + 0.01, 0.01) < 1e-12
    assert gen.restarts == 0
    # the vehicle more than half the resynchronisation distance away: no restart
    far = on + np.array([0.0, 0.5 * gen.cfg.resync_distance + 0.01, 0.0])
    gen.restart_if_off(on, ref_v, np.zeros(3), 2.0 * ahead - 0.01, 0.01, vehicle=far)
    assert gen.restarts == 0 and gen.state[0, 1] == 12.0
    near = on + np.array([0.0, 0.5 * gen.cfg.resync_distance - 0.01, 0.0])
    assert gen.restart_if_off(on, ref_v, np.zeros(3), 2.0 * ahead - 0.01, 0.01,
                              vehicle=near) == 0.0
    assert gen.restarts == 1 and gen.state[0, 1] == 10.0

def test_the_default_presets_restart_the_generator_and_the_paper_does_not():
    from baselines.presets import PRESETS
    from baselines.settings import PolicyConfig

    assert PolicyConfig().track_resync is None
    for name, settings in PRESETS.items():
        assert settings.get("track_resync") == (0.6 if name.startswith("tracking") else None)
