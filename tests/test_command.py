"""The reference pipeline's compiled step (baselines/command.py, the tracker's step_vector)
against the Python it stands for: whole episodes flown both ways give the same actions and
logs to the bit (under the tests' pinned BLAS kernels, whose order the kernels follow)."""

from __future__ import annotations

import numpy as np
import pytest

from aerial_recovery_env import AerialRecoveryEnv
from baselines.command import CompiledStep
from baselines.lead import commands_in_flight
from baselines.reference import ReferencePolicy
from baselines.settings import PolicyConfig
from baselines.tracker import POSE_HISTORY, PoseHistory, _pose_slot


def _flight(scenario: str, seed: int, compiled: bool, steps: int, preset: str | None = None,
            camera: bool = False):
    env = AerialRecoveryEnv(scenario=scenario, camera=camera)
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


@pytest.mark.parametrize("scenario,seed,steps,preset,camera", [
    ("hover-terminal", 3, 3000, None, False),  # the default's features, to the blind descent
    ("circling-gusty", 5, 1500, None, False),  # the windy ones: the heave feedforward, the hold
    ("circling-terminal", 1, 400, "paper", False),  # no feature, Table 2's weights, OSQP
    ("circling-terminal", 2, 300, None, True),  # tag fixes: the delayed poses, R t and |R t|
])
def test_compiled_step_flies_the_python_step_bit_for_bit(scenario, seed, steps, preset, camera):
    a_c, logs_c, phases, outcome, pipe = _flight(scenario, seed, True, steps, preset, camera)
    a_p, logs_p, _, outcome_p, _ = _flight(scenario, seed, False, steps, preset, camera)
    assert pipe.compiled is not None
    assert a_c.shape == a_p.shape and a_c.view(np.uint32).tolist() == a_p.view(np.uint32).tolist()
    assert outcome == outcome_p
    for x, y in zip(logs_c, logs_p):
        assert (x is None) == (y is None)
        if x is not None:
            assert x.view(np.uint64).tolist() == y.view(np.uint64).tolist()
    if scenario == "hover-terminal":   # the blind descent (direct touchdown) was flown too
        assert outcome == "captured" and "land" in phases
    if camera:
        assert pipe.kf.vision_seen and "track" in phases


def test_the_pose_ring_finds_the_nearest_pose_as_the_deque_did():
    """PoseHistory.at and the kernel's slot against a plain search over the last 101 poses:
    the nearest time, the earlier of two as near, across the ring's wrap."""
    rng = np.random.default_rng(4)
    ring = PoseHistory()
    kept: list[tuple[float, np.ndarray]] = []
    t = 0.0
    for _ in range(250):
        t += 0.01 * rng.integers(1, 3)
        p = rng.standard_normal(3)
        ring.append(t, p, np.eye(3) * p[0])
        kept = (kept + [(t, p)])[-POSE_HISTORY:]
        for query in (t - rng.uniform(0.0, 1.2), kept[0][0] - 1.0, t + 1.0,
                      0.5 * (kept[-1][0] + kept[-2][0]) if len(kept) > 1 else t):
            best = min(range(len(kept)), key=lambda i: (abs(kept[i][0] - query), i))
            got_p, got_r = ring.at(query)
            assert got_p.tolist() == kept[best][1].tolist()
            assert got_r.tolist() == (np.eye(3) * kept[best][1][0]).tolist()
            slot = _pose_slot(ring.times, ring.count, query)
            assert ring.positions[slot].tolist() == kept[best][1].tolist()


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
