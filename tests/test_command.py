"""The compiled end of the reference pipeline's step (baselines/command.py) against the Python
it stands for: whole episodes flown both ways give the same actions and logs to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from aerial_recovery_env import AerialRecoveryEnv
from baselines.command import CompiledStep
from baselines.lead import commands_in_flight
from baselines.reference import ReferencePolicy
from baselines.settings import PolicyConfig


def _flight(scenario: str, seed: int, compiled: bool, steps: int, preset: str | None = None):
    env = AerialRecoveryEnv(scenario=scenario, camera=False)
    policy = ReferencePolicy.from_env(env, preset=preset)
    obs, _ = env.reset(seed=seed)
    policy.predict(obs)
    policy.reset()
    pipe = policy.pipeline(0)
    if not compiled:
        pipe.compiled = None
    actions, logs, phases = [], [], set()
    for _ in range(steps):
        a, _ = policy.predict(obs)
        actions.append(a)
        log = pipe.log
        logs.append(None if log is None else np.concatenate([
            log.reference.position, log.reference.velocity, log.reference.acceleration,
            log.reference.jerk, [log.reference.yaw, log.reference.yaw_rate], log.target]))
        phases.add(pipe.phase)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    env.close()
    return np.array(actions), logs, phases, info.get("outcome"), pipe


@pytest.mark.parametrize("scenario,seed,steps,preset", [
    ("hover-terminal", 3, 3000, None),      # the default's features, down to the blind descent
    ("circling-gusty", 5, 1500, None),      # and the windy ones: the heave feedforward, the hold
    ("circling-terminal", 1, 400, "paper"),  # no feature, Table 2's weights only, OSQP
])
def test_compiled_step_flies_the_python_step_bit_for_bit(scenario, seed, steps, preset):
    a_c, logs_c, phases, outcome, pipe = _flight(scenario, seed, True, steps, preset)
    a_p, logs_p, _, outcome_p, _ = _flight(scenario, seed, False, steps, preset)
    assert pipe.compiled is not None
    assert a_c.shape == a_p.shape and a_c.view(np.uint32).tolist() == a_p.view(np.uint32).tolist()
    assert outcome == outcome_p
    for x, y in zip(logs_c, logs_p):
        assert (x is None) == (y is None)
        if x is not None:
            assert x.view(np.uint64).tolist() == y.view(np.uint64).tolist()
    if scenario == "hover-terminal":   # the blind descent (direct touchdown) was flown too
        assert outcome == "captured" and "land" in phases


def test_the_compiled_step_covers_only_its_configuration():
    cfg = PolicyConfig()
    env = AerialRecoveryEnv(scenario="hover", camera=False)
    policy = ReferencePolicy.from_env(env, controller="pid")
    obs, _ = env.reset(seed=0)
    policy.predict(obs)
    assert policy.pipeline(0).compiled is None                       # another controller
    policy = ReferencePolicy.from_env(env)
    policy.predict(obs)
    pipe = policy.pipeline(0)
    assert pipe.compiled is not None
    assert CompiledStep.of(cfg, pipe.controller, pipe.features,
                           commands_in_flight(PolicyConfig(link_latency=0.08,
                                                          lead_min_latency=0.04), 0.01)) is None
    assert CompiledStep.of(cfg, pipe.controller, pipe.features + pipe.features[-1:],
                           None) is None                       # a feature twice
    env.close()


def test_a_replaced_controller_takes_the_python_step():
    env = AerialRecoveryEnv(scenario="hover-terminal", camera=False)
    policy = ReferencePolicy.from_env(env)
    obs, _ = env.reset(seed=1)
    policy.predict(obs)
    pipe = policy.pipeline(0)
    calls = []
    inner = pipe.controller

    def spy(*args):
        calls.append(1)
        return inner(*args)

    pipe.controller = spy
    for _ in range(50):
        obs, *_ = env.step(policy.predict(obs)[0])
    assert len(calls) >= 40   # every step after the filter's first radio message
    env.close()
