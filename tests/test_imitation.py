"""Imitation of the reference: the recorder, the labelling mode, what a student sees, tiny
BC and DAgger runs."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from conftest import imitation_adapter  # noqa: E402

from aerial_recovery_env.sensors import STATE_LAYOUT  # noqa: E402
from agents.adapter import Adapter, AdapterConfig  # noqa: E402
from agents.checkpoint import load_policy  # noqa: E402
from agents.factory import CONFIG_DIR, imitation_settings, load_config  # noqa: E402
from agents.imitation import Demonstrations, label_of, rollout  # noqa: E402
from baselines.mission import PHASES  # noqa: E402
from baselines.reference import labeller  # noqa: E402
from train.cli import main  # noqa: E402
from train.evaluate import PolicySpec, evaluate, run_episode  # noqa: E402
from train.imitate import ImitationSettings, imitate  # noqa: E402

FAST = {"camera": False}
TAG_FIELDS = ("tag_detected", "tag_position", "tag_age", "tag_level")
RADIO_FIELDS = ("mother_relative_position", "mother_velocity", "radio_age")


def test_recorder_replays_the_reference_exactly():
    """A demonstration is the episode the labelling reference flies alone, step for step,
    and each label maps back through the adapter onto the reference's command."""
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    alone = run_episode(env, labeller(env), 7)
    end_alone = env.unwrapped.truth().position.copy()
    adapter = Adapter(imitation_adapter("state"), env)
    expert = labeller(env)
    feats, labels, phases, rec = rollout(env, adapter, expert, 7)
    end = env.unwrapped.truth().position.copy()
    assert rec["outcome"] == alone.outcome and rec["success"] == alone.success
    assert rec["steps"] / env.unwrapped.scenario.control_hz == pytest.approx(alone.time_s)
    np.testing.assert_array_equal(end, end_alone)
    # a row per decision until the land detector fires
    decisions = -(-rec["steps"] // adapter.config.action_repeat)
    assert len(feats) == len(labels) == len(phases) == rec["rows"]
    assert PHASES.index("land") in phases and min(phases) >= 0
    assert decisions - 100 < rec["rows"] <= decisions
    # a label is the agent output that gives the reference's command back
    obs, _ = env.reset(seed=7)
    expert.reset()
    adapter.reset()
    command = expert.predict(obs, episode_start=[True])[0]
    np.testing.assert_allclose(adapter.base + adapter.scale * label_of(adapter, command),
                               command, atol=1e-6)
    env.close()


def _perturbed(obs: np.ndarray, fields: tuple[str, ...], rng: np.random.Generator):
    out = obs.copy()
    for f in fields:
        s = STATE_LAYOUT.slices[f]
        out[s] = rng.normal(size=s.stop - s.start)
    return out


@pytest.mark.parametrize("observation", ["state", "vision"])
def test_student_features_exclude_what_it_must_not_see(observation):
    """Feeding the student's adapter the same flight with its hidden fields scrambled gives
    the same features, bit for bit: the state student never reads the tag fields, the vision
    student neither the tag nor the radio (it sees the platform only in its image). The
    fields it does read change them (so the check can fail)."""
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    hidden = TAG_FIELDS if observation == "state" else TAG_FIELDS + RADIO_FIELDS
    cfg = imitation_adapter(observation)
    assert not set(cfg.fields) & set(hidden)
    assert cfg.platform_estimate == (observation == "state")
    a, b, c = (Adapter(cfg, env) for _ in range(3))
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    expert = labeller(env)
    for k in range(300):
        fa = a.observe(obs)
        fb = b.observe(_perturbed(obs, hidden, rng))
        fc = c.observe(_perturbed(obs, ("velocity",), rng))
        np.testing.assert_array_equal(fa, fb)
        assert k < 5 or not np.array_equal(fa, fc)
        obs, *_ = env.step(expert.predict(obs, episode_start=[k == 0])[0])
    env.close()


def test_history_features_are_past_estimates():
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    cfg = AdapterConfig(fields=(), history=3, history_stride=4)
    ad = Adapter(cfg, env)
    obs, _ = env.reset(seed=1)
    rows = []
    for _ in range(30):
        rows.append(ad.observe(obs))
        obs, *_ = env.step(env.unwrapped.hover_action)
    rows = np.array(rows)
    assert rows.shape[1] == cfg.feature_size == 7 + 18
    now = rows[:, :6]
    for j, lag in enumerate((4, 8, 12)):
        past = rows[:, 7 + 6 * j: 13 + 6 * j]
        np.testing.assert_array_equal(past[lag:], now[:-lag])
        assert not past[:lag].any()
    with pytest.raises(ValueError, match="history"):
        AdapterConfig(platform_estimate=False, history=2)
    env.close()


def test_steady_clock_is_the_reference_timer():
    """The steady-clock feature runs the reference's own steadiness test on the same radio
    estimate (camera off: the reference's tracker and the adapter's are the same filter).
    The reference's timer starts at zero when tracking begins, the feature's runs in every
    phase: while the reference tracks, both grow or both are zero, the feature never behind,
    and when the landing is commanded the feature says the steady time has passed."""
    from baselines.reference import ReferencePolicy

    env = gym.make("AerialRecovery-v0", scenario="circling-terminal", observation="state",
                   **FAST)
    cfg = AdapterConfig(fields=(), steady_clock=True)
    ad = Adapter(cfg, env)
    ref = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=0)  # on this seed the steady condition breaks once while tracking
    tracked, landed, phase, breaks, last = 0, False, None, 0, 0.0
    for k in range(1500):
        feats = ad.observe(obs)
        assert feats.shape == (cfg.feature_size,) == (8,)
        assert feats[7] == pytest.approx(min(ad.clock / ref.config.steady_time, 2.0))
        action = ref.predict(obs, episode_start=[k == 0])[0]
        mission = ref.pipeline(0).mission
        if mission.phase == "track" and phase == "track":
            tracked += 1
            assert (ad.clock == 0.0) == (mission.steady_for == 0.0)
            assert ad.clock >= mission.steady_for - 1e-12
            breaks += last > 0.0 and ad.clock == 0.0
            last = ad.clock
        if mission.phase == "land" and phase == "track":
            landed = True
            assert feats[7] >= 1.0
        phase = mission.phase
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    assert tracked > 100 and landed and breaks >= 1
    with pytest.raises(ValueError, match="steady_clock"):
        AdapterConfig(platform_estimate=False, steady_clock=True)
    env.close()


def test_demonstrations_round_trip_and_bad_files(tmp_path):
    d = Demonstrations(np.arange(12, dtype=np.float32).reshape(3, 4),
                       np.zeros((3, 4), np.float32), np.array([0, 0, 1]),
                       [{"seed": 1}, {"seed": 2}], {"scenario": "hover"},
                       phase=np.array([1, 2, 3], np.int8))
    d2 = Demonstrations.load(d.save(tmp_path / "demo"))
    np.testing.assert_array_equal(d2.obs, d.obs)
    np.testing.assert_array_equal(d2.phase, d.phase)
    assert d2.episodes == d.episodes and d2.meta == d.meta
    d2.extend(d)
    assert len(d2) == 6 and list(d2.episode) == [0, 0, 1, 2, 2, 3]
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="not a demonstration set"):
        Demonstrations.load(tmp_path / "bad.npz")


def test_phase_weights_steer_the_fit():
    """Rows of a heavily weighted phase pull the regression onto their labels: the same
    input labelled -0.5 in ``track`` and +0.5 in ``land``."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    from agents.imitation import fit

    torch.manual_seed(0)
    space = gym.spaces.Box(-1.0, 1.0, (3,))
    n = 64
    data = Demonstrations(np.ones((n, 3), np.float32),
                          np.where(np.arange(n)[:, None] % 2 == 0, -0.5, 0.5
                                   ).astype(np.float32).repeat(4, axis=1),
                          np.zeros(n, np.int64), [{"seed": 0}],
                          phase=np.where(np.arange(n) % 2 == 0, PHASES.index("track"),
                                         PHASES.index("land")).astype(np.int8))
    out = {}
    for weights in ({}, {"land": 9.0}):
        policy = ActorCriticPolicy(space, gym.spaces.Box(-1.0, 1.0, (4,)), lambda _: 1e-3)
        fit(policy, np.zeros(3), np.ones(3), data, epochs=150, batch_size=64,
            learning_rate=1e-2, phase_weights=weights)
        with torch.no_grad():
            out[len(weights)] = policy.get_distribution(
                torch.ones(1, 3)).distribution.mean.numpy()[0]
    np.testing.assert_allclose(out[0], 0.0, atol=0.05)  # the plain mean of the labels
    np.testing.assert_allclose(out[1], 0.4, atol=0.05)  # (9 * 0.5 - 0.5) / 10


def test_imitation_settings_are_checked():
    cfg = load_config(CONFIG_DIR / "imitation-state.json")
    assert imitation_settings(cfg)["rounds"] >= 1
    for key, value, msg in (("rounds", -1, "rounds"), ("beta", 1.5, "beta"),
                            ("warp", 1, "unknown imitation setting"),
                            ("phase_weights", {"lnd": 2}, "unknown phase 'lnd'"),
                            ("phase_weights", {"land": 0}, r"land must lie in \(0, 1000\]"),
                            ("labeller", {"stedy_time": 1}, "unknown reference setting"),
                            ("demo_noise", -0.1, r"demo_noise must lie in \[0, 1\]"),
                            ("demo_noise", True, "demo_noise must lie")):
        bad = json.loads(json.dumps(cfg))
        bad["imitation"][key] = value
        with pytest.raises(ValueError, match=msg):
            imitation_settings(bad)
    with pytest.raises(ValueError, match="unknown scenario"):
        ImitationSettings(scenario="hover,warp").check()
    with pytest.raises(ValueError, match="bc or dagger"):
        ImitationSettings(algo="ppo").check()


def test_tiny_bc_and_dagger_train_save_load_evaluate(tmp_path, capsys):
    out = tmp_path / "dagger"
    rec = imitate(ImitationSettings(algo="dagger", scenario="hover-terminal", demos=1,
                                    rounds=1, eval_episodes=1, out=str(out), progress=False,
                                    overrides={"time_limit": 4.0}))
    assert [r["stage"] for r in rec["rounds"]] == [0, 1]
    assert rec["rounds"][1]["beta"] == pytest.approx(0.5)
    meta = json.loads((out / "agent.json").read_text())
    assert meta["record"]["rows"] == rec["rows"] > 0
    demos = Demonstrations.load(out / "demonstrations.npz")
    assert len(demos) == rec["rows"]
    assert [e["seed"] for e in demos.episodes][:1] == [500_000]
    # the student is an ordinary checkpoint: the harness loads and scores it
    res = evaluate(PolicySpec.parse(str(out / "final_model.zip")), "hover-terminal", "state",
                   1, 2000, {"camera": False, "time_limit": 2.0})
    assert len(res) == 1 and res[0].outcome
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    pol = load_policy(out / "best_model.zip", env)
    assert pol.adapter.config.history == imitation_adapter("state").history
    env.close()
    # bc through the command line
    rc = main(["train", "--algo", "bc", "--scenario", "hover-terminal", "--demos", "1",
               "--eval-episodes", "1", "--out", str(tmp_path / "bc"), "--quiet",
               "--set", "time_limit=3.0"])
    assert rc == 0 and (tmp_path / "bc" / "final_model.zip").is_file()
    assert "bc: " in capsys.readouterr().out
    for argv, msg in ((["--algo", "bc", "--residual"], "--residual does not apply"),
                      (["--algo", "ppo", "--demos", "3"], "--ensemble and --rounds apply"),
                      (["--algo", "dagger", "--rounds", "-1"], "--rounds must be")):
        assert main(["train", *argv, "--out", str(tmp_path / "x")]) == 2
        assert msg in capsys.readouterr().err


def test_labeller_reads_the_thrust_that_flew():
    """Where a student's thrust differs from the advice, the labelling mode's disturbance
    observer estimates the disturbance, not the student's difference (the default
    pipeline, which assumes its own command flew, takes the difference for a disturbance)."""
    def d_hat_z(follow: bool, extra: float) -> float:
        env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state",
                       camera=False)
        pol = labeller(env, follow_executed=follow)
        obs, _ = env.reset(seed=5)
        est = []
        for k in range(300):
            a = pol.predict(obs, episode_start=[k == 0])[0].copy()
            a[0] += extra
            obs, *_ = env.step(a)
            dob = [f for f in pol.pipeline(0).features if hasattr(f, "d_hat")][0]
            est.append(dob.d_hat[2])
        env.close()
        return float(np.mean(est[200:]))

    base = d_hat_z(True, 0.0)
    assert abs(d_hat_z(True, 0.03) - base) < 0.1
    assert abs(d_hat_z(False, 0.03) - base) > 0.3


def test_tiny_vision_student_learns_from_images(tmp_path):
    """The vision student's demonstrations carry the camera images, its checkpoint is a
    CNN policy on image + own state that the harness scores with the camera on."""
    out = tmp_path / "vision"
    imitate(ImitationSettings(algo="bc", scenario="hover-terminal", observation="vision",
                              demos=1, eval_episodes=1, out=str(out), progress=False,
                              overrides={"time_limit": 1.0}))
    demos = Demonstrations.load(out / "demonstrations.npz")
    assert demos.images is not None and demos.images.shape[0] == len(demos)
    assert demos.images.shape[1:] == (96, 96, 1) and demos.images.max() > 0
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="vision",
                   time_limit=1.0)
    pol = load_policy(out / "final_model.zip", env)
    assert "image" in pol.model.observation_space.spaces
    assert pol.model.observation_space["state"].shape == (imitation_adapter("vision").feature_size,)
    env.close()


def test_heading_frame_features_do_not_depend_on_the_heading():
    """The same flight turned about the vertical by any yaw gives the same heading-frame
    features (and different world-frame ones)."""
    from aerial_recovery_env.rotations import euler_to_rot

    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    fields = ("position", "velocity", "rotation", "body_rate")
    rng = np.random.default_rng(2)
    base = np.zeros(env.observation_space.shape, np.float64)
    r0 = euler_to_rot(0.2, -0.1, 0.4)
    v0, p0 = rng.normal(size=3), rng.normal(size=3)

    def features(yaw: float, heading: bool) -> np.ndarray:
        rz = euler_to_rot(0.0, 0.0, yaw)
        obs = base.copy()
        obs[STATE_LAYOUT.slices["position"]] = rz @ p0
        obs[STATE_LAYOUT.slices["velocity"]] = rz @ v0
        obs[STATE_LAYOUT.slices["rotation"]] = (rz @ r0).reshape(-1)
        obs[STATE_LAYOUT.slices["body_rate"]] = [0.1, 0.2, 0.3]
        ad = Adapter(AdapterConfig(fields=fields, platform_estimate=False,
                                   heading_frame=heading), env)
        return ad.observe(obs.astype(np.float32))

    for yaw in (0.7, -2.0, 3.0):
        np.testing.assert_allclose(features(yaw, True), features(0.0, True), atol=1e-5)
        assert not np.allclose(features(yaw, False), features(0.0, False), atol=1e-3)
    env.close()


def test_labeller_in_gusts_anchors_loosely():
    """In turbulence the labelling reference re-anchors its generator only 1 m off the child:
    at the still-air 0.2 m gusts trigger it all the time and the reference flying alone
    loses the platform. Over seeds 500000-500009 (commit ada0bf3, the windy default inverting
    the rotor drag at the commanded attitude) at 0.2 m none landed (2 out of bounds, 5 on the
    ground, 3 timeouts), at 1 m 8 of 10 landed (2 hard landings); this seed flies out of
    bounds at 0.2 m and lands at 1 m. (At 00a4336 2, 2 and 6 at 0.2 m and 10 landings at
    1 m, seed 500004 the example; at 21eb15b 4, 3 and 3 and 7 landings, seed 500000.)"""
    from baselines.reference import LABEL_ANCHOR

    env = gym.make("AerialRecovery-v0", scenario="circling-gusty", observation="state",
                   time_limit=60.0, **FAST)
    assert run_episode(env, labeller(env, anchor=LABEL_ANCHOR), 500009).outcome == (
        "out_of_bounds")
    assert run_episode(env, labeller(env), 500009).outcome == "captured"
    # the anchor as a setting (what ``imitation.labeller`` passes) is the anchor
    named = labeller(env, **{"mpc.anchor_distance": LABEL_ANCHOR})
    assert named.config.mpc.anchor_distance == LABEL_ANCHOR
    with pytest.raises(ValueError, match="anchor given twice"):
        labeller(env, anchor=0.5, **{"mpc.anchor_distance": LABEL_ANCHOR})
    env.close()


def test_labeller_settings_reach_the_expert():
    """``imitation.labeller`` settings configure the labelling reference: one that must be
    steady for longer than the episode never commands the landing."""
    from agents.imitation import CollectJob, collect

    job = dict(scenario="hover-terminal", observation="state",
               overrides={**FAST, "time_limit": 6.0},
               adapter=imitation_adapter("state").to_dict(), seeds=(3,))
    plain = collect([CollectJob(**job)])
    never = collect([CollectJob(**job, labeller={"steady_time": 1000.0})])
    assert PHASES.index("land") in plain.phase
    assert PHASES.index("land") not in never.phase and len(never) > 0
