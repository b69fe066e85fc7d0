"""The vector entry point's own step against Gymnasium's ``SyncVectorEnv.step``: the same
observations, rewards, flags and infos (keys in order, dtypes, values and masks) in every
autoreset mode, and its info batching against Gymnasium's ``_add_info`` on odd infos."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from aerial_recovery_env import make_time_limited
from aerial_recovery_env.vector import AerialRecoveryVectorEnv, batch_infos


def _assert_same(a: Any, b: Any, where: str = "info") -> None:
    """Equal as batched infos: dicts with the same keys in the same order, arrays of the
    same dtype and shape holding equal values (object arrays compared entry by entry)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), f"{where}: {list(a)} != {list(b)}"
        for key in a:
            _assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, where
        if a.dtype == object:
            for x, y in zip(a, b):
                _assert_same(x, y, where)
        else:
            np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert type(a) is type(b) and (a == b or (a != a and b != b)), f"{where}: {a} {b}"


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("observation", ["state", "vision"])
def test_the_vector_step_is_gymnasiums_own(mode, observation):
    steps = 260 if observation == "state" else 160
    kw = dict(scenario="hover-terminal", observation=observation,
              camera=observation == "vision")
    limits = (0.3, 0.45, 5.0)       # truncations, and room to fall to the ground
    fns = [lambda t=t: make_time_limited(time_limit=t, **kw) for t in limits]
    ours = AerialRecoveryVectorEnv(env_fns=fns, autoreset_mode=mode)
    theirs = SyncVectorEnv(fns, autoreset_mode=mode)
    n = len(fns)
    _assert_same(ours.reset(seed=5), theirs.reset(seed=5), "reset")
    rng = np.random.default_rng(3)
    ends = crashes = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        a[2] = (-1.0, 0.0, 0.0, 0.0)    # the third child without thrust: it drops
        got, want = ours.step(a), theirs.step(a)
        _assert_same(got, want, "step")
        done = got[2] | got[3]
        ends += int(done.sum())
        crashes += int(got[2].sum())
        if mode == AutoresetMode.DISABLED and done.any():
            _assert_same(ours.reset(options={"reset_mask": done}),
                         theirs.reset(options={"reset_mask": done}), "masked reset")
    assert ends >= 4 and crashes >= 1, f"{ends} ends, {crashes} crashes: too few to test"
    refused = []                    # an action short: as Gymnasium's step takes it
    for venv in (ours, theirs):
        try:
            venv.step(np.zeros((n - 1, 4), dtype=np.float32))
            refused.append(None)
        except ValueError as e:
            refused.append(str(e))
    assert refused[0] == refused[1]
    ours.close()
    theirs.close()


class _Scripted(gym.Env):
    """An environment whose steps return the infos it is given (the last one ends it)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, step_infos: list[dict], reset_info: dict) -> None:
        self.step_infos, self.reset_info = step_infos, reset_info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(2, dtype=np.float32), dict(self.reset_info)

    def step(self, action):
        info = self.step_infos[self.k % len(self.step_infos)]
        self.k += 1
        return (np.full(2, 0.5 * self.k, dtype=np.float32), 1.0, self.k == len(self.step_infos),
                False, dict(info))


def test_batched_infos_are_gymnasiums_on_odd_infos():
    """Keys some environments lack, an int then a float (cast as Gymnasium casts), arrays,
    objects, nested dicts, a final observation and the reset info of the same environment
    (``same-step``); and a key that is a dict for one environment and a number for another,
    left to Gymnasium's own way (:func:`batch_infos` declines it)."""
    scripts = [
        ([{"a": 1, "arr": np.arange(3.0), "nest": {"x": 1.5, "deep": {"y": True}}}] * 2, {}),
        ([{"nest": {"x": 9.0, "deep": {"y": False}}, "a": 7}] * 2, {}),
        ([{"a": 2.7, "obj": "text", "nest": {"z": np.float32(2.0)}}] * 2, {}),
        ([{"a": 0}, {"outcome": "captured", "t": 3.0}], {"a": -4, "arr": np.ones(3),
                                                          "new": None}),
    ]
    for mode in AutoresetMode:
        fns = [lambda s=s: _Scripted(*s) for s in scripts]
        ours = AerialRecoveryVectorEnv(env_fns=fns, autoreset_mode=mode)
        theirs = SyncVectorEnv(fns, autoreset_mode=mode)
        _assert_same(ours.reset(seed=0), theirs.reset(seed=0), "reset")
        for _ in range(3 if mode != AutoresetMode.DISABLED else 2):
            a = np.zeros((4, 1), dtype=np.float32)
            _assert_same(ours.step(a), theirs.step(a), f"step ({mode})")
    odd = [(0, {"k": {"x": 1.0}}), (1, {"k": 2.0}), (2, {"k": 3.0})]
    assert batch_infos(odd, 3) is None
    fns = [lambda info=info: _Scripted([info, info], {}) for _, info in odd]
    ours, theirs = AerialRecoveryVectorEnv(env_fns=fns), SyncVectorEnv(fns)
    _assert_same(ours.reset(seed=0), theirs.reset(seed=0), "reset")
    a = np.zeros((3, 1), dtype=np.float32)
    _assert_same(ours.step(a), theirs.step(a), "step (declined)")
