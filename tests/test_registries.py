"""The extension points: sensors, mother motions, controllers, algorithms, presets; the truth
snapshot and the policy protocol the harness types against."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from aerial_recovery_env import AerialRecoveryEnv, Truth
from aerial_recovery_env.mother import (
    MOTHER_MOTIONS,
    MotherMotion,
    MotherTrajectory,
    register_mother_motion,
)
from aerial_recovery_env.observation import ObsField
from aerial_recovery_env.policy import DiagnosablePolicy, Policy
from aerial_recovery_env.sensors import SENSORS, STATE_LAYOUT, Sensor, register_sensor
from baselines.control import CONTROLLERS, SE3Controller, make_controller
from baselines.reference import ReferencePolicy
from baselines.settings import PolicyConfig


class _Altimeter(Sensor):
    """A test sensor: true height plus its own noise."""

    name = "test_altimeter"
    stream = "test_altimeter"
    FIELDS = (ObsField("test_height", 1, 10.0, 10.0, "m", "noisy true height"),)

    def reset(self, scenario, rng, truth):
        self.rng = rng

    def sense(self, truth):
        self.height = float(truth.position[2]) + 0.01 * float(self.rng.standard_normal())

    def contribute(self, out: dict[str, Any]) -> None:
        out["test_height"] = self.height




def _episode(env: AerialRecoveryEnv, steps: int = 60) -> list[np.ndarray]:
    obs, _ = env.reset(seed=11)
    out = [obs]
    for _ in range(steps):
        out.append(env.step(env.hover_action)[0])
    return out


def test_a_registered_sensor_adds_its_field_and_leaves_every_other_draw_alone():
    plain = AerialRecoveryEnv(scenario="hover-terminal", camera=False)
    base = _episode(plain)
    plain.close()
    register_sensor(_Altimeter)
    env = AerialRecoveryEnv(scenario="hover-terminal", camera=False)
    try:
        assert env.layout.names[-1] == "test_height"
        assert env.layout.size == STATE_LAYOUT.size + 1
        ext = _episode(env)
        # the built-in fields are the same bit for bit: the new stream is appended
        np.testing.assert_array_equal(np.array([o[:-1] for o in ext]), np.array(base))
        height = env.layout.decode(ext[-1])["test_height"][0]
        assert height == pytest.approx(env.truth().position[2], abs=0.05)
        assert isinstance(env.sensors["test_altimeter"], _Altimeter)
    finally:
        env.close()
        del SENSORS[_Altimeter.name]


def test_sensor_registry_refuses_clashes():
    class Clash(_Altimeter):
        name = "test_clash"
        FIELDS = (ObsField("position", 3, 1.0, 1.0, "m", "taken"),)

    with pytest.raises(ValueError, match="position"):
        register_sensor(Clash)
    assert "test_clash" not in SENSORS


class _Figure8(MotherMotion):
    def path(self, t, dp, dv, da):
        w = 0.2
        p = np.array([20 * np.sin(w * t), 10 * np.sin(2 * w * t), 6.0])
        v = np.array([20 * w * np.cos(w * t), 20 * w * np.cos(2 * w * t), 0.0])
        a = np.array([-20 * w * w * np.sin(w * t), -40 * w * w * np.sin(2 * w * t), 0.0])
        return p, v, a, float(np.arctan2(v[1], v[0])), 0.0, 0.0


def test_a_registered_mother_motion_flies_in_the_environment():
    register_mother_motion("test-figure8", _Figure8)
    try:
        env = AerialRecoveryEnv(scenario="hover-terminal", camera=False,
                                mother_mode="test-figure8", mother_wander_position=0.0)
        env.reset(seed=0)
        for _ in range(50):
            env.step(env.hover_action)
        m = env.truth().mother
        t = env.truth().time
        np.testing.assert_allclose(m.position[:2], [20 * np.sin(0.2 * t),
                                                    10 * np.sin(0.4 * t)], atol=1e-9)
        env.close()
    finally:
        del MOTHER_MOTIONS["test-figure8"]
        from aerial_recovery_env.config import MOTHER_MODES

        MOTHER_MODES.remove("test-figure8")
    with pytest.raises(ValueError, match="mother_mode"):
        AerialRecoveryEnv(scenario="hover", mother_mode="test-figure8")


def test_mother_motions_are_the_registry():
    sc = AerialRecoveryEnv(scenario="circling", camera=False).scenario
    traj = MotherTrajectory(sc, np.random.default_rng(0))
    assert type(traj.motion) is MOTHER_MOTIONS["circling"]


def test_controllers_by_name_or_instance():
    assert set(CONTROLLERS) >= {"se3_drag", "se3", "pid"}
    mine = SE3Controller(1.0)
    made = make_controller(mine, 1.0, (0.0, 0.0, 0.0))
    assert isinstance(made, SE3Controller) and made is not mine
    with pytest.raises(ValueError, match="se3_drag"):
        make_controller("lqr", 1.0, (0.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="reset"):
        make_controller(object(), 1.0, (0.0, 0.0, 0.0))


def test_reference_presets_and_their_errors(make_env):
    env = make_env(scenario="circling-gusty", camera=False)
    windy = PolicyConfig.from_env(env)                            # tracking-gust: windy
    assert windy.heave_feedforward and windy.track_q is not None
    assert windy == PolicyConfig.from_env(env, preset="tracking-gust")
    paper = PolicyConfig.from_env(env, preset="paper")
    assert not paper.heave_feedforward and paper.track_q is None and paper.lost_std is None
    calm = PolicyConfig.from_env(make_env(scenario="circling", camera=False))
    assert calm == PolicyConfig.from_env(env, preset="tracking") and not calm.heave_feedforward
    with pytest.raises(ValueError, match="paper, real-loop, gust, tracking, tracking-gust"):
        PolicyConfig.from_env(env, preset="stormy")


def test_algorithm_registry():
    from agents.factory import ALGORITHMS, algo_class, register_algorithm

    assert set(ALGORITHMS) >= {"ppo", "sac"}
    with pytest.raises(ValueError, match="module:Class"):
        register_algorithm("x", "nocolon")
    with pytest.raises(ValueError, match="ppo"):
        algo_class("nope")


def test_truth_is_a_read_only_snapshot(make_env):
    env = make_env(scenario="hover-terminal", camera=False)
    with pytest.raises(RuntimeError, match="reset"):
        env.truth()
    env.reset(seed=0)
    t0 = env.truth()
    assert isinstance(t0, Truth) and t0.time == 0.0 and t0.outcome is None
    with pytest.raises(AttributeError):
        t0.time = 1.0
    env.step(env.hover_action)
    t1 = env.truth()
    assert t1.time == pytest.approx(0.01) and t0.time == 0.0
    assert t1.position is not t0.position
    np.testing.assert_array_equal(t1.action, env.hover_action)


def test_the_reference_is_a_policy_with_diagnostics(make_env):
    env = make_env(scenario="hover-terminal", camera=False)
    pol = ReferencePolicy.from_env(env)
    assert isinstance(pol, Policy) and isinstance(pol, DiagnosablePolicy)
    assert pol.diagnostics().attempts == 1  # defaults before the first step
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs = env.step(pol.predict(obs)[0])[0]
    d = pol.diagnostics()
    assert d.phase in ("approach", "track") and d.reference_position is not None
