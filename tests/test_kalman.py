"""The platform Kalman filter and the paper's prediction equations."""

from __future__ import annotations

import numpy as np
from scipy import stats

from baselines.kalman import (
    KalmanConfig,
    PlatformKalmanFilter,
    predict_trajectory,
    predict_window,
    process_noise,
    transition,
)


def _simulate(rng, cfg, steps, dt, vision_every=3, world=None, per_axis=False):
    """A linear-Gaussian world that is exactly the filter's model (or ``world``'s): white
    snap drives the jerk, the radio offset random-walks, measurements carry white noise of
    the stated std. Returns the NEES per step (summed over the axes, or (steps, 3))."""
    world = world or cfg
    f = transition(dt)
    lqs = [np.linalg.cholesky(process_noise(dt, s, world.bias_psd) + 1e-18 * np.eye(5))
           for s in world.axis_snap_psds]
    x = np.zeros((5, 3))
    x[0] = rng.normal(0, 1.0, 3)
    x[1] = rng.normal(0, 1.0, 3)
    x[4] = rng.normal(0, cfg.initial_bias_std, 3)
    kf = PlatformKalmanFilter(cfg)
    nees = []
    for k in range(steps):
        n = rng.standard_normal((5, 3))
        x = f @ x + np.column_stack([lqs[i] @ n[:, i] for i in range(3)])
        kf.predict(dt)
        if k % 5 == 0:
            kf.update_radio(x[0] + x[4] + rng.normal(0, cfg.radio_position_std, 3),
                            x[1] + rng.normal(0, cfg.radio_velocity_std, 3), 0.0)
        if kf.initialised and k % vision_every == 0:
            rng_m = 2.0
            std = cfg.vision_std_floor + cfg.vision_std_per_m * rng_m
            kf.update_vision(x[0] + rng.normal(0, std, 3), 0.0, rng_m)
        if kf.initialised:
            p = kf.covariance
            assert np.allclose(p, p.transpose(0, 2, 1))
            assert np.all(np.linalg.eigvalsh(p) > 0)
            e = x - kf.x
            per = [e[:, i] @ np.linalg.solve(p[i], e[:, i]) for i in range(3)]
            nees.append(per if per_axis else sum(per))
    return np.array(nees)


def test_normalised_estimation_error_within_chi_square_bounds():
    cfg = KalmanConfig(initial_position_std=1.0, initial_velocity_std=1.0)
    rng = np.random.default_rng(0)
    runs, steps = 40, 600
    nees = np.array([_simulate(rng, cfg, steps, 0.01) for _ in range(runs)])
    dof = 15  # 5 states x 3 axes
    avg = nees.mean(axis=0)[50:]  # after the first radio updates
    lo, hi = stats.chi2.ppf([0.025, 0.975], runs * dof) / runs
    inside = np.mean((avg >= lo) & (avg <= hi))
    assert inside >= 0.9, f"average NEES inside [{lo:.1f}, {hi:.1f}] only {inside:.0%} of steps"
    assert abs(avg.mean() - dof) < 0.15 * dof


def test_vertical_snap_psd_fits_a_platform_that_heaves_faster_than_it_turns():
    """A world whose vertical jerk is driven 400x harder than the horizontal (a mother heaving
    in turbulence): the filter told so (vertical_snap_psd) is consistent on every axis; the
    filter with one snap PSD for all three is overconfident on the vertical one only."""
    world = KalmanConfig(initial_position_std=1.0, initial_velocity_std=1.0,
                         vertical_snap_psd=20.0)
    plain = KalmanConfig(initial_position_std=1.0, initial_velocity_std=1.0)
    runs, steps, dof = 30, 600, 5
    lo, hi = stats.chi2.ppf([0.005, 0.995], runs * dof) / runs
    for cfg, z_ok in ((world, True), (plain, False)):
        rng = np.random.default_rng(1)
        nees = np.array([_simulate(rng, cfg, steps, 0.01, world=world, per_axis=True)
                         for _ in range(runs)])
        avg = nees.mean(axis=0)[100:].mean(axis=0)  # per axis, after the first updates
        assert lo <= avg[0] <= hi and lo <= avg[1] <= hi, avg
        assert (lo <= avg[2] <= hi) == z_ok, avg
        if not z_ok:
            assert avg[2] > 3 * dof, avg


def test_vision_waits_for_the_radio_and_then_pins_the_offset():
    cfg = KalmanConfig()
    kf = PlatformKalmanFilter(cfg)
    kf.update_vision(np.ones(3), 0.0, 2.0)
    assert not kf.initialised
    truth, offset = np.array([10.0, -5.0, 4.3]), np.array([0.3, -0.2, 0.1])
    rng = np.random.default_rng(1)
    for k in range(2000):
        kf.predict(0.01)
        if k % 5 == 0:
            kf.update_radio(truth + offset + rng.normal(0, 0.1, 3), rng.normal(0, 0.05, 3), 0.0)
        if k > 200 and k % 3 == 0:
            kf.update_vision(truth + rng.normal(0, 0.03, 3), 0.0, 2.0)
    np.testing.assert_allclose(kf.position, truth, atol=0.03)
    np.testing.assert_allclose(kf.radio_offset, offset, atol=0.05)


def test_delayed_radio_message_is_fused_at_its_age():
    """A platform at 10 m/s: messages 0.1 s old, the estimate still has no lag."""
    kf = PlatformKalmanFilter(KalmanConfig())
    v = np.array([10.0, 0.0, 0.0])
    for k in range(1000):
        t = (k + 1) * 0.01
        kf.predict(0.01)
        if k % 5 == 0:
            kf.update_radio(v * (t - 0.1), v, 0.1)
    np.testing.assert_allclose(kf.position, v * 10.0, atol=0.02)


def test_delayed_tag_fix_is_fused_at_its_age():
    """A platform at 10 m/s seen through a camera whose fixes arrive 50 ms after their
    exposure (``vision_latency``): fused at their age, the estimate has no lag; fused as if
    fresh, it lags by about the 0.5 m the platform flies in 50 ms."""
    v = np.array([10.0, 0.0, 0.0])
    ends = {}
    for honest in (True, False):
        kf = PlatformKalmanFilter(KalmanConfig())
        for k in range(1000):
            t = (k + 1) * 0.01
            kf.predict(0.01)
            if k % 5 == 0:
                kf.update_radio(v * (t - 0.1) + 0.3, v, 0.1)  # an offset GPS
            if k % 3 == 0:
                kf.update_vision(v * (t - 0.05), 0.05 if honest else 0.0, 2.0)
        ends[honest] = kf.position
    np.testing.assert_allclose(ends[True], v * 10.0, atol=0.02)
    assert v[0] * 10.0 - ends[False][0] > 0.3


def test_prediction_is_the_papers_equations():
    p, v, a, j = np.array([1.0, 2, 3]), np.array([4.0, -1, 0]), np.array([0.5, 0, -1]), \
        np.array([0.1, 0.2, 0.3])
    ps, vs, as_ = predict_trajectory(p, v, a, j, 0.01, 40)
    t = 0.4
    np.testing.assert_allclose(ps[-1], p + v * t + a * t**2 / 2 + j * t**3 / 6, atol=1e-12)
    np.testing.assert_allclose(vs[-1], v + a * t + j * t**2 / 2, atol=1e-12)
    np.testing.assert_allclose(as_[-1], a + j * t, atol=1e-12)
    # the pipeline's closed-form window is the same prediction
    wp, wv, wa = predict_window(p, v, a, j, 0.01 * np.arange(1, 41))
    np.testing.assert_allclose(wp, ps, atol=1e-10)
    np.testing.assert_allclose(wv, vs, atol=1e-10)
    np.testing.assert_allclose(wa, as_, atol=1e-10)


def _numpy_update(x, p, h, z, var):
    """The filter's update as the NumPy expression it was before it was compiled."""
    ph = p @ h
    s = ph @ h + var
    k = ph / s[:, None]
    innov = z - h @ x
    x = x + k.T * innov
    i_kh = np.eye(5)[None] - k[:, :, None] * h[None, None, :]
    p = i_kh @ p @ i_kh.transpose(0, 2, 1) + var * k[:, :, None] * k[:, None, :]
    return x, 0.5 * (p + p.transpose(0, 2, 1)), innov**2 / s


def test_gemv_order_the_update_follows_is_numpys():
    """The order the compiled update sums ``P H^T`` and ``H P H^T`` in (rows 0-3 left to
    right, row 4 and ``S`` in two lanes: :func:`baselines.kalman._update_kernel`) is NumPy's
    on 36,000 random filter-shaped products of widely spread magnitudes, 540,000 rows."""
    rng = np.random.default_rng(11)
    n = 36_000
    p = rng.standard_normal((n, 3, 5, 5)) * 10.0 ** rng.uniform(-4, 4, (n, 3, 5, 5))
    h = rng.standard_normal((n, 5)) * 10.0 ** rng.uniform(-3, 3, (n, 5))
    h[::3, 4] = 0.0
    ph = np.stack([p[k] @ h[k] for k in range(n)])          # (n, 3, 5), NumPy's
    s = np.stack([ph[k] @ h[k] for k in range(n)]) + 0.3
    t = p * h[:, None, None, :]                              # the products, (n, 3, 5, 5)
    ltr = (((t[..., 0] + t[..., 1]) + t[..., 2]) + t[..., 3]) + t[..., 4]
    lanes = ((t[..., 0] + t[..., 2]) + (t[..., 1] + t[..., 3])) + t[..., 4]
    np.testing.assert_array_equal(ph[:, :, :4], ltr[:, :, :4])
    np.testing.assert_array_equal(ph[:, :, 4], lanes[:, :, 4])
    u = ph * h[:, None, :]
    np.testing.assert_array_equal(
        s, (((u[..., 0] + u[..., 2]) + (u[..., 1] + u[..., 3])) + u[..., 4]) + 0.3)
    assert not np.array_equal(ph[:, :, 4], ltr[:, :, 4])    # the two orders do differ


def test_compiled_update_is_the_numpy_expression_bit_for_bit():
    """The compiled Joseph-form update gives the NumPy expression's state and covariance
    exactly (under the tests' pinned BLAS kernels), on random filter states, for the
    camera's delayed position fixes and the radio's position-and-velocity messages."""
    from baselines.kalman import delayed_row

    rng = np.random.default_rng(3)
    cfg = KalmanConfig()
    kf = PlatformKalmanFilter(cfg)
    kf.initialise(np.zeros(3), np.zeros(3))
    for k in range(2000):
        a = rng.standard_normal((3, 5, 5))
        kf.p = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(5)
        kf.x = rng.standard_normal((5, 3))
        age, z, zv = rng.uniform(0.0, 0.2), rng.standard_normal(3), rng.standard_normal(3)
        if k % 2:
            rng_m = rng.uniform(0.5, 20.0)
            std = cfg.vision_std_floor + cfg.vision_std_per_m * rng_m
            want = _numpy_update(kf.x, kf.p, delayed_row(age, 0), z, std**2)
            kf.update_vision(z, age, rng_m)
        else:
            h = delayed_row(age, 0)
            h[4] = 1.0
            want = _numpy_update(kf.x, kf.p, h, z, cfg.radio_position_std**2)
            want = _numpy_update(*want[:2], delayed_row(age, 1), zv, cfg.radio_velocity_std**2)
            kf.update_radio(z, zv, age)
        np.testing.assert_array_equal(kf.x, want[0])
        np.testing.assert_array_equal(kf.p, want[1])


def test_a_banked_mothers_platform_is_found_from_the_filters_estimate():
    """On a 15 m/s circle of 50 m the mother banks 25 deg: her platform is 0.13 m inside
    her CoG's circle and 0.04 m/s slower than the velocity her radio sends. From the
    filter's velocity and acceleration (set to the truth here) the tracker puts it there
    (``banked_platform``); straight above her CoG (the paper's) misses it by that much."""
    import gymnasium as gym

    import aerial_recovery_env  # noqa: F401
    from baselines.settings import PolicyConfig
    from baselines.tracker import PlatformTracker

    env = gym.make("AerialRecovery-v0", scenario="circling", mother_speed=15.0,
                   mother_radius=50.0)
    env.reset(seed=3)
    tracker = PlatformTracker(PolicyConfig.from_env(env, banked_platform=True))
    for _ in range(3):
        env.step(np.zeros(4, dtype=np.float32))
    ms = env.unwrapped.truth().mother
    env.close()
    tracker.kf.x[3] = 5.0  # a jerk (gust noise, say) does not move it
    tracker.kf.x[1] = ms.platform_velocity
    tracker.kf.x[2] = ms.acceleration
    up, up_rate = tracker.platform_offset()
    offset, rate = ms.platform_position - ms.position, ms.platform_velocity - ms.velocity
    np.testing.assert_allclose(up, offset, atol=0.005)       # the mother's wander: mm
    np.testing.assert_allclose(up_rate, rate, atol=0.003)
    assert np.linalg.norm(offset - [0.0, 0.0, 0.30]) > 0.1
    assert np.linalg.norm(rate) > 0.03
