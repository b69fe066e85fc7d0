"""Golden episodes: fingerprints of whole seeded episodes that guard behaviour bit for bit.

Each case flies one episode and hashes, step by step, the observation bytes (state vector,
and the image in ``vision`` mode), the action the policy took, the reward and its named
terms, and the end flags; the outcome and its metrics are kept in clear text so a mismatch
says what changed. A restructuring must reproduce them exactly; a change meant to alter
behaviour re-records them (``python -m tests.golden --record``) and says why in its commit.

The fingerprints depend on the floating-point libraries: NumPy's BLAS kernels are pinned to
OpenBLAS's generic x86-64 ones (``OPENBLAS_CORETYPE``, as ``tests/conftest.py`` does), since
OpenBLAS otherwise picks them by CPU and they round differently.
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_CORETYPE"] = "Prescott"   # before NumPy loads; see the docstring

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import aerial_recovery_env  # noqa: F401, E402  (registers the environment)

GOLDEN_FILE = Path(__file__).with_name("golden_episodes.json")


@dataclass(frozen=True)
class Case:
    name: str
    scenario: str
    policy: str
    """``reference`` or ``random``."""
    seed: int
    observation: str = "state"
    action: str = "ctbr"
    max_steps: int | None = None
    """Stop after this many steps (None: to the episode's end)."""


CASES = (
    Case("reference-hover", "hover", "reference", 2000),
    Case("reference-circling", "circling", "reference", 2000),
    Case("reference-circling-gusty", "circling-gusty", "reference", 2000),
    Case("reference-randomized", "randomized", "reference", 2002),
    Case("random-motors-hover-terminal", "hover-terminal", "random", 7, action="motors"),
    Case("reference-vision-circling-terminal", "circling-terminal", "reference", 2003,
         observation="vision", max_steps=600),
)


def _policy(case: Case, env: gym.Env) -> Any:
    if case.policy == "reference":
        from baselines.reference import ReferencePolicy

        return ReferencePolicy.from_env(env)
    space = env.action_space
    rng = np.random.default_rng(case.seed)

    class _Random:
        def predict(self, obs: Any, **_: Any) -> tuple[np.ndarray, None]:
            return rng.uniform(space.low, space.high).astype(np.float32), None

    return _Random()


def _num(x: Any) -> float | None:
    x = float(x)
    return None if math.isnan(x) else x


def fly(case: Case) -> dict[str, Any]:
    """The fingerprint of one case."""
    env = gym.make("AerialRecovery-v0", scenario=case.scenario, observation=case.observation,
                   action=case.action)
    try:
        policy = _policy(case, env)
        obs, _ = env.reset(seed=case.seed)
        h_obs, h_act, h_rew = hashlib.sha256(), hashlib.sha256(), hashlib.sha256()

        def eat(o: Any) -> None:
            if isinstance(o, dict):
                for key in sorted(o):
                    h_obs.update(np.ascontiguousarray(o[key]).tobytes())
            else:
                h_obs.update(np.ascontiguousarray(o).tobytes())

        eat(obs)
        steps, total, info = 0, 0.0, {}
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            steps += 1
            total += float(r)
            eat(obs)
            h_act.update(np.asarray(action, dtype=np.float32).tobytes())
            terms = info["reward_terms"]
            h_rew.update(np.array([r] + [terms[k] for k in sorted(terms)]
                                  + [float(term), float(trunc)], dtype=np.float64).tobytes())
            if term or trunc or (case.max_steps is not None and steps >= case.max_steps):
                break
        return {
            "steps": steps,
            "outcome": info.get("outcome", "running"),
            "return": total,
            "landing_error_m": _num(info.get("landing_error_m", math.nan)),
            "touchdown_speed_mps": _num(info.get("touchdown_speed_mps", math.nan)),
            "observations_sha256": h_obs.hexdigest(),
            "actions_sha256": h_act.hexdigest(),
            "rewards_sha256": h_rew.hexdigest(),
        }
    finally:
        env.close()


def record(path: Path = GOLDEN_FILE) -> dict[str, Any]:
    out = {c.name: fly(c) for c in CASES}
    path.write_text(json.dumps(out, indent=2) + "\n")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description="Record or check the golden episodes.")
    ap.add_argument("--record", action="store_true",
                    help=f"overwrite {GOLDEN_FILE.name} with the episodes flown now")
    args = ap.parse_args()
    if args.record:
        for name, fp in record().items():
            print(name, fp["outcome"], fp["steps"])
        return
    golden = json.loads(GOLDEN_FILE.read_text())
    bad = 0
    for c in CASES:
        fp = fly(c)
        same = fp == golden.get(c.name)
        bad += not same
        print(f"{c.name}: {'same' if same else 'DIFFERENT'} ({fp['outcome']}, {fp['steps']})")
    raise SystemExit(1 if bad else 0)


if __name__ == "__main__":
    main()
