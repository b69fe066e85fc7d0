"""Shared fixtures. Environments are closed after each test so no PyBullet client leaks.

The tests pin OpenBLAS's kernels to its generic x86-64 ones (``OPENBLAS_CORETYPE``, read
when NumPy loads, before any test module imports it): the reference pipeline's small matrix
products and solves run through NumPy's BLAS, whose kernels OpenBLAS picks by CPU and which
round differently (the golden episodes recorded on an Intel AVX-512 machine differed in the
fifth digit on an AMD one). Pinned, the golden episodes are bit for bit on any x86-64
machine with NumPy's OpenBLAS; a NumPy on another BLAS ignores it."""

from __future__ import annotations

import os

os.environ["OPENBLAS_CORETYPE"] = "Prescott"

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from aerial_recovery_env import AerialRecoveryEnv  # noqa: E402
from aerial_recovery_env.config import IDEAL_LOOP  # noqa: E402


@pytest.fixture
def make_env():
    """Environments of the ideal loop (``IDEAL_LOOP``: no lag, the nominal vehicle, the
    lenient rule) unless a test names an effect: the physics and rule tests measure one thing
    at a time. ``realistic=True`` keeps the realistic defaults."""
    made: list[AerialRecoveryEnv] = []

    def _make(realistic: bool = False, **kwargs) -> AerialRecoveryEnv:
        env = AerialRecoveryEnv(**(kwargs if realistic else {**IDEAL_LOOP, **kwargs}))
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()


def hover_thrust_action(env: AerialRecoveryEnv, fraction: float = 1.0) -> np.ndarray:
    """ctbr action with collective ``fraction`` x weight and zero rates."""
    cp = env.child_params
    a = np.zeros(4, dtype=np.float32)
    a[0] = 2.0 * fraction * cp.mass * 9.81 / cp.max_thrust - 1.0
    return a


def tiny_student(folder):
    """A behaviour-cloning student of one short ``hover-terminal`` demonstration in
    ``folder``, its PPO settings shrunk (64-step rollouts) for fine-tuning tests; returns
    its ``final_model.zip``."""
    import json

    from train.imitate import ImitationSettings, imitate

    imitate(ImitationSettings(algo="bc", scenario="hover-terminal", demos=1, eval_episodes=1,
                              out=str(folder), progress=False, overrides={"time_limit": 3.0}))
    meta = json.loads((folder / "agent.json").read_text())
    meta["config"]["hyperparameters"].update({"n_steps": 64, "batch_size": 32})
    (folder / "agent.json").write_text(json.dumps(meta))
    return folder / "final_model.zip"


def imitation_adapter(observation: str):
    """The adapter configuration of the shipped ``imitation-{observation}.json``."""
    from agents.adapter import AdapterConfig
    from agents.factory import CONFIG_DIR, load_config

    return AdapterConfig.from_dict(
        load_config(CONFIG_DIR / f"imitation-{observation}.json")["adapter"])
