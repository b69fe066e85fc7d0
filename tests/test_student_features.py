"""What imitation adds to a recipe: noise in the demonstrations (``imitation.demo_noise``),
fine features of the platform estimate near the platform (``estimate_near``) and the rows
after the land detector (``imitation.label_landed``), the demonstrations the expert landed
(``imitation.demo_success_only``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from conftest import imitation_adapter  # noqa: E402

from agents.adapter import Adapter, AdapterConfig  # noqa: E402
from agents.factory import CONFIG_DIR, load_config  # noqa: E402
from agents.imitation import rollout  # noqa: E402
from baselines.reference import labeller  # noqa: E402

FAST = {"camera": False}


def test_noisy_demonstrations_fly_perturbed_advice_and_keep_clean_labels():
    """demo_noise: the expert's decisions fly with a seeded perturbation, the labels are its
    advice on the states the perturbation leads to (and the same seed repeats the episode)."""
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    adapter = Adapter(imitation_adapter("state"), env)
    expert = labeller(env)
    clean, _, _, _ = rollout(env, adapter, expert, 7)
    runs = []
    for _ in range(2):
        feats, labels, _, rec = rollout(env, adapter, expert, 7,
                                        rng=np.random.default_rng(1), noise=0.2)
        runs.append((np.asarray(feats), np.asarray(labels), rec))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    feats, labels, rec = runs[0]
    n = min(len(feats), len(clean))
    assert not np.allclose(feats[1:n], np.asarray(clean)[1:n])  # the flight was perturbed
    # what flew at each decision is the label plus that decision's draw, held
    flown: list[np.ndarray] = []

    class Log(gym.Wrapper):
        def step(self, action):
            flown.append(np.asarray(action, np.float64))
            return self.env.step(action)

    logged = Log(env)
    rollout(logged, Adapter(imitation_adapter("state"), logged), labeller(logged), 7,
            rng=np.random.default_rng(1), noise=0.2)
    draws = np.random.default_rng(1).standard_normal((len(labels), 4))
    repeat = adapter.config.action_repeat
    want = np.clip(adapter.hover + adapter.scale * np.clip(labels + 0.2 * draws, -1, 1), -1, 1)
    np.testing.assert_allclose(np.asarray(flown)[:len(labels) * repeat:repeat], want,
                               atol=1e-6)
    np.testing.assert_array_equal(flown[1], flown[0])  # held over the decision
    with pytest.raises(ValueError, match="needs rng"):
        rollout(env, adapter, expert, 7, noise=0.1)
    env.close()


def test_near_features_are_the_estimate_squashed():
    """estimate_near: tanh of the estimate's heading-frame offset and relative velocity
    over the scale, beside the plain features."""
    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    plain = Adapter(AdapterConfig(fields=(), heading_frame=True), env)
    near = Adapter(AdapterConfig(fields=(), heading_frame=True, estimate_near=0.5), env)
    assert near.config.feature_size == plain.config.feature_size + 6
    obs, _ = env.reset(seed=1)
    for _ in range(20):
        fp, fn = plain.observe(obs), near.observe(obs)
        np.testing.assert_array_equal(fn[:7], fp)
        if fp[6]:  # the filter has started
            want = np.tanh(fp[:6] * 5.0 / 0.5)  # the plain features are the offset / 5 m
            np.testing.assert_allclose(fn[7:], want, atol=1e-5)
        obs, *_ = env.step(env.unwrapped.hover_action)
    assert fp[6] == 1.0 and np.any(np.abs(fn[7:]) > 0.05)
    for bad in (-1.0, 11.0, True):
        with pytest.raises(ValueError, match="estimate_near must lie"):
            AdapterConfig(estimate_near=bad)
    with pytest.raises(ValueError, match="need platform_estimate"):
        AdapterConfig(platform_estimate=False, estimate_near=1.0)
    env.close()


def test_landed_rows_are_the_advice_to_idle():
    """label_landed: the rows after the land detector has fired are kept, and their advice
    is the idle command (the lowest thrust); by default they are dropped."""
    from agents.factory import imitation_settings
    from baselines.mission import PHASES

    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state", **FAST)
    adapter = Adapter(imitation_adapter("state"), env)
    _, labels, phases, rec = rollout(env, adapter, labeller(env), 7)
    _, labels_all, phases_all, rec_all = rollout(env, adapter, labeller(env), 7,
                                                 label_landed=True)
    assert rec_all["outcome"] == rec["outcome"] == "captured"
    landed = np.asarray(phases_all) == PHASES.index("landed")
    assert PHASES.index("landed") not in phases and landed.sum() > 0
    assert rec_all["rows"] == rec["rows"] + landed.sum()
    np.testing.assert_array_equal(np.asarray(labels_all)[~landed], labels)
    idle = np.asarray(labels_all)[landed]
    assert np.all(idle[:, 0] < labels[-1][0])  # less thrust than the last advice in the air
    env.close()
    cfg = load_config(CONFIG_DIR / "imitation-state.json")
    cfg["imitation"]["label_landed"] = "yes"
    with pytest.raises(ValueError, match="label_landed must be true or false"):
        imitation_settings(cfg)


def test_successful_demonstrations_keep_only_the_landed_episodes():
    """demo_success_only: the rows of failed demonstrations go, the rest are kept whole
    and in order, with their episode indices renumbered; a bad setting is named."""
    from agents.factory import imitation_settings
    from agents.imitation import Demonstrations

    rng = np.random.default_rng(0)
    episode = np.repeat(np.arange(4), [3, 2, 4, 1])
    data = Demonstrations(rng.normal(size=(10, 5)).astype(np.float32),
                          rng.normal(size=(10, 4)).astype(np.float32), episode,
                          [{"seed": k, "success": k in (1, 2)} for k in range(4)],
                          phase=np.arange(10, dtype=np.int8))
    kept = data.successful()
    rows = (episode == 1) | (episode == 2)
    np.testing.assert_array_equal(kept.obs, data.obs[rows])
    np.testing.assert_array_equal(kept.labels, data.labels[rows])
    np.testing.assert_array_equal(kept.phase, data.phase[rows])
    np.testing.assert_array_equal(kept.episode, [0, 0, 1, 1, 1, 1])
    assert [e["seed"] for e in kept.episodes] == [1, 2] and len(data) == 10
    cfg = load_config(CONFIG_DIR / "imitation-state.json")
    cfg["imitation"]["demo_success_only"] = 1
    with pytest.raises(ValueError, match="demo_success_only must be true or false"):
        imitation_settings(cfg)


def test_no_landed_demonstration_is_a_clear_error(tmp_path):
    """With demo_success_only and an expert that lands none (a 1 s episode), the run stops
    naming the setting instead of fitting on nothing."""
    import json

    from train.imitate import ImitationSettings, imitate

    cfg = load_config(CONFIG_DIR / "imitation-state.json")
    cfg["imitation"]["demo_success_only"] = True
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    with pytest.raises(RuntimeError, match="demo_success_only: the expert landed none of "
                                           "the 1 demonstrations"):
        imitate(ImitationSettings(algo="bc", scenario="hover-terminal", demos=1,
                                  eval_episodes=1, out=str(tmp_path / "run"), progress=False,
                                  config=str(tmp_path / "cfg.json"),
                                  overrides={"time_limit": 1.0, "camera": False}))


def test_round_labeller_settings_apply_to_the_dagger_rounds_only(tmp_path):
    """imitation.round_labeller: the demonstrations' labeller keeps ``labeller``'s settings,
    a DAgger round's takes ``round_labeller``'s on top; an unknown setting is named."""
    import json

    from agents.factory import imitation_settings
    from train.imitate import ImitationSettings, _Run

    cfg = load_config(CONFIG_DIR / "imitation-state.json")
    cfg["imitation"]["labeller"] = {"steady_time": 0.5}
    cfg["imitation"]["round_labeller"] = {"mpc.anchor_distance": 0.5}
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    run = _Run(ImitationSettings(scenario="hover-terminal", out=str(tmp_path / "run"),
                                 config=str(tmp_path / "cfg.json"), progress=False,
                                 overrides=FAST))
    demo = run.jobs_for(1, 1.0, None, 0)[0]
    rnd = run.jobs_for(1, 0.5, "student.zip", 1)[0]
    assert demo.labeller == {"steady_time": 0.5}
    assert rnd.labeller == {"steady_time": 0.5, "mpc.anchor_distance": 0.5}
    run.venv.close()
    cfg["imitation"]["round_labeller"] = {"anchor": 0.5}
    with pytest.raises(ValueError, match="imitation.round_labeller: unknown reference"):
        imitation_settings(cfg)


def test_disturbance_feature_is_the_reference_observer():
    """disturbance: the reference's disturbance observer, run on the child's own velocity,
    attitude and last action's thrust, in the heading frame and over its limit. Flown by the
    reference in wind it follows the reference's own estimate (the two start apart: the
    reference's waits for its filter's first fix), to the float32 rounding of the action it
    reads, and it only appends."""
    from baselines.gust import DisturbanceObserver
    from baselines.reference import ReferencePolicy

    env = gym.make("AerialRecovery-v0", scenario="hover-terminal", observation="state",
                   wind_speed=4.0, **FAST)
    policy = ReferencePolicy.from_env(env)
    plain = Adapter(AdapterConfig(heading_frame=True), env)
    dist = Adapter(AdapterConfig(heading_frame=True, disturbance=True), env)
    assert dist.config.feature_size == plain.config.feature_size + 3
    obs, _ = env.reset(seed=2)
    gaps, sizes = [], []
    for k in range(400):
        fp, fd = plain.observe(obs), dist.observe(obs)
        np.testing.assert_array_equal(fd[:-3], fp)
        action, _ = policy.predict(obs)
        own = next(f for f in policy.pipeline(0).features if isinstance(f, DisturbanceObserver))
        yaw = np.arctan2(*obs_rotation(env, obs)[[1, 0], [0, 0]])
        turn = np.array([[np.cos(yaw), np.sin(yaw), 0.0], [-np.sin(yaw), np.cos(yaw), 0.0],
                         [0.0, 0.0, 1.0]])
        if k >= 250:
            gaps.append(np.abs(fd[-3:] - turn @ own.d_hat / own.limit).max())
            sizes.append(np.abs(own.d_hat).max())
        obs, _, term, trunc, _ = env.step(action)
        assert not (term or trunc)
    assert np.median(sizes) > 0.3            # the wind's drag: a feature worth reading
    assert max(gaps) < 1e-5                  # the reference's estimate, over its 3 m/s^2
    env.close()


def obs_rotation(env: gym.Env, obs: np.ndarray) -> np.ndarray:
    """The child's attitude R_WB in a ``state`` observation."""
    return env.unwrapped.layout.decode(np.asarray(obs, np.float64))["rotation"].reshape(3, 3)
