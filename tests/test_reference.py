"""The reference policy end to end (the 50-episode acceptance runs are marked slow)."""

from __future__ import annotations

import numpy as np
import pytest

from aerial_recovery_env import AerialRecoveryEnv
from baselines.reference import PolicyConfig, ReferencePolicy
from train.evaluate import PolicySpec, evaluate, summarise


def test_policy_reads_only_the_documented_configuration(make_env):
    env = make_env(scenario="circling", safe_height=3.0)
    pol = ReferencePolicy.from_env(env)
    assert pol.config.safe_height == 3.0
    assert pol.config.platform_height == env.scenario.platform_height
    with pytest.raises(ValueError, match="privileged"):
        ReferencePolicy.from_env(make_env(observation="privileged"))
    with pytest.raises(ValueError, match="ctbr"):
        ReferencePolicy.from_env(make_env(action="motors"))
    with pytest.raises(ValueError, match="unknown controller"):
        ReferencePolicy(PolicyConfig(), controller="lqr")


def test_batched_predict_matches_single(make_env):
    env = make_env(scenario="hover-terminal")
    obs, _ = env.reset(seed=0)
    single, batched = ReferencePolicy.from_env(env), ReferencePolicy.from_env(env)
    for _ in range(50):
        a1, _ = single.predict(obs)
        a2, _ = batched.predict(obs[None], episode_start=np.array([False]))
        np.testing.assert_array_equal(a1, a2[0])
        obs, *_ = env.step(a1)


@pytest.mark.parametrize("scenario", ["hover-terminal"])
def test_reference_lands_from_the_terminal_start(scenario):
    res = evaluate(PolicySpec("reference"), scenario, episodes=1, seed=7)[0]
    assert res.outcome == "captured", res
    assert res.landing_error_m < 0.5 and res.touchdown_speed_mps < 0.5
    assert res.mpc_failures == 0


def test_vision_observation_works_with_the_reference():
    env = AerialRecoveryEnv(scenario="hover-terminal", observation="vision")
    pol = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=3)
    a, _ = pol.predict(obs)
    assert a.shape == (4,) and env.action_space.contains(a)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("scenario,rate", [("hover", 0.95), ("circling", 0.90)])
def test_acceptance_50_episodes(scenario, rate):
    """Issue 4's closed-loop acceptance on seeds 2000-2049 (not used for tuning)."""
    spec = PolicySpec("reference")
    res = evaluate(spec, scenario, episodes=50, seed=2000, jobs=2)
    s = summarise(res, spec, scenario, "state", 2000, 0.0)
    assert s["success_rate"] >= rate
    assert s["landing_error_m"]["median"] <= 0.3
    assert s["touchdown_speed_mps"]["p95"] <= 0.5
    if scenario == "circling":
        assert s["episodes_with_saturation_after_grace"] == 0
