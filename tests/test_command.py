"""The reference pipeline's compiled step (baselines/command.py, the tracker's step_vector,
the whole step in one call: baselines/whole.py and baselines/machine.py) against the Python
it stands for: whole episodes flown both ways give the same actions and
logs to the bit (under the tests' pinned BLAS kernels, whose order the kernels follow)."""

from __future__ import annotations

import numpy as np
import pytest

from aerial_recovery_env import AerialRecoveryEnv
from baselines.command import CompiledStep
from baselines.lead import commands_in_flight
from baselines.mpc import MPCConfig
from baselines.reference import ObservationFields, ReferencePolicy, labeller
from baselines.settings import PolicyConfig
from baselines.tracker import POSE_HISTORY, PoseHistory, _pose_slot


def _flight(scenario: str, seed: int, compiled: bool, steps: int, preset: str | None = None,
            camera: bool = False, student: float = 0.0, **overrides):
    """One flight; ``student``: the actions flown are the reference's with this much noise
    (as a student's in imitation, with the labelling mode: the preset ``labeller``)."""
    env = AerialRecoveryEnv(scenario=scenario, camera=camera)
    policy = (labeller(env) if preset == "labeller"
              else ReferencePolicy.from_env(env, preset=preset, **overrides))
    rng = np.random.default_rng(seed)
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
        if student:
            a = np.clip(a + student * rng.standard_normal(4), -1.0, 1.0).astype(np.float32)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    env.close()
    return np.array(actions), logs, phases, info.get("outcome"), pipe


CASES = {
    "default": ("hover-terminal", 3, 3000, None, False, 0.0, {}),  # down to the blind descent
    "windy": ("circling-gusty", 5, 1500, None, False, 0.0, {}),  # the heave feedforward, the hold
    "paper": ("circling-terminal", 1, 400, "paper", False, 0.0, {}),  # no feature, OSQP
    "tags": ("circling-terminal", 2, 300, None, True, 0.0, {}),  # delayed poses, R t, |R t|
    # the generator's fallback on its last plan: solves cut off after three iterations
    "failures": ("hover-terminal", 3, 600, None, False, 0.0,
                 {"mpc": MPCConfig(jerk_reference=True, max_iter=3)}),
    # the labelling mode under a student's actions: anchors, the thrust that flew, restarts
    "labeller": ("hover-terminal", 7, 1500, "labeller", False, 0.15, {}),
    # a noisy child drifts off in the landing: the machine breaks it off (the whole step's
    # abort) and climbs back
    "abort": ("hover-terminal", 1, 2500, None, False, 0.3, {}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_step_flies_the_python_step_bit_for_bit(case):
    scenario, seed, steps, preset, camera, student, overrides = CASES[case]
    a_c, logs_c, phases, outcome, pipe = _flight(scenario, seed, True, steps, preset, camera,
                                                 student, **overrides)
    a_p, logs_p, _, outcome_p, pipe_p = _flight(scenario, seed, False, steps, preset, camera,
                                                student, **overrides)
    assert pipe.compiled is not None
    assert a_c.shape == a_p.shape and a_c.view(np.uint32).tolist() == a_p.view(np.uint32).tolist()
    assert outcome == outcome_p
    for x, y in zip(logs_c, logs_p):
        assert (x is None) == (y is None)
        if x is not None:
            assert x.view(np.uint64).tolist() == y.view(np.uint64).tolist()
    assert (pipe.fused is not None) == (preset != "paper")
    counters = [(m.solves, m.failures, m.relaxed, m.restarts, m.last_status, m.last_iterations)
                for m in (pipe.mpc, pipe_p.mpc)]
    assert counters[0] == counters[1]
    if case == "default":   # the blind descent (direct touchdown) was flown too
        assert outcome == "captured" and "land" in phases
    if camera:
        assert pipe.kf.vision_seen and "track" in phases
    if case == "failures":
        assert pipe.mpc.failures > 100
    if case == "labeller":
        assert pipe.mpc.restarts > 10
    if case == "abort":
        assert pipe.mission.aborts == pipe_p.mission.aborts == ["drifted"]
        assert "climb" in phases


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


def test_the_whole_step_on_a_vector_in_si_units_flies_as_on_the_observation():
    """``step_vector`` (a vector already in SI units) and the policy's ``predict`` (the
    environment's vector, scaled inside the compiled call) give the same actions."""
    flown = []
    for direct in (False, True):
        env = AerialRecoveryEnv(scenario="circling-terminal", camera=False)
        policy = ReferencePolicy.from_env(env)
        obs, _ = env.reset(seed=6)
        actions = []
        for k in range(300):
            if direct and k > 0:            # (the first step makes the pipeline)
                a = policy.pipeline(0).step_vector(env.unwrapped.layout.si(obs),
                                                   ObservationFields.of(env.unwrapped.layout))
            else:
                a, _ = policy.predict(obs)
            actions.append(a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        flown.append(np.array(actions))
        assert policy.pipeline(0).whole is not None
        env.close()
    np.testing.assert_array_equal(flown[0], flown[1])
