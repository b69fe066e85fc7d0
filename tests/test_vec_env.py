"""SB3's views of the vector environments: in this process (SB3VectorEnv) and in worker
processes (GroupedVecEnv); the episodes are those of single environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import aerial_recovery_env  # noqa: E402


def _assert_same_episodes(ours, theirs, n: int, steps: int = 70) -> None:
    """Two SB3 vector environments of ``n`` seeded alike give the same observations,
    rewards, dones, terminal observations, time-limit flags and outcomes for ``steps`` steps
    of random actions, through at least ``n`` auto-resets."""
    ours.seed(7)
    theirs.seed(7)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(1)
    dones = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(a)
        o2, r2, d2, i2 = theirs.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for i in np.flatnonzero(d1):
            dones += 1
            np.testing.assert_array_equal(i1[i]["terminal_observation"],
                                          i2[i]["terminal_observation"])
            assert i1[i]["TimeLimit.truncated"] == i2[i]["TimeLimit.truncated"]
            assert i1[i]["outcome"] == i2[i]["outcome"]
    assert dones >= n


def test_grouped_vec_env_gives_the_in_process_episodes():
    """Five environments split over two worker processes (2 + 3) give what one in-process
    vector environment of five gives on the same seed, step for step through auto-resets;
    attribute and method calls reach the right environment, through its wrappers; a
    failing worker's error reaches the caller with its message."""
    import functools

    from agents.vec_env import GroupedVecEnv
    from train.training import _batched

    kw = dict(scenario="hover-terminal", camera=False, time_limit=0.3)
    fns = [functools.partial(aerial_recovery_env.make_time_limited, **kw) for _ in range(5)]
    ours = GroupedVecEnv([functools.partial(_batched, fns[:2]),
                          functools.partial(_batched, fns[2:])])
    theirs = _batched(fns)
    try:
        assert ours.num_envs == 5 and ours.observation_space == theirs.observation_space
        _assert_same_episodes(ours, theirs, 5)
        ours.step(np.zeros((5, 4), dtype=np.float32))  # env 3 takes one more step ...
        theirs.step(np.zeros((5, 4), dtype=np.float32))
        assert (ours.env_method("get_wrapper_attr", "steps", indices=[1, 3, 4])
                == theirs.env_method("get_wrapper_attr", "steps", indices=[1, 3, 4]))
        # attributes and methods of the environment under its wrappers, by name
        assert ours.get_attr("steps", indices=[3]) == theirs.get_attr("steps", indices=[3])
        t1, t2 = (v.env_method("truth", indices=[3])[0] for v in (ours, theirs))
        np.testing.assert_array_equal(t1.position, t2.position)
        ours.set_attr("marker", 5, indices=[3])
        assert ours.get_attr("marker", indices=[3]) == [5]
        with pytest.raises(RuntimeError, match="worker failed: AttributeError.*no_such"):
            ours.get_attr("no_such", indices=[4])
    finally:
        ours.close()
        theirs.close()


@pytest.mark.parametrize("wrapped", [False, True])
def test_sb3_vector_env_is_sb3s_own_in_process_vec_env(wrapped):
    """SB3VectorEnv over the vector entry point hands SB3 what SB3's DummyVecEnv over
    single environments does: observations, rewards, dones, terminal observations and the
    time-limit flag, step for step through several auto-resets; both the way it steps the
    entry point's environments itself and, behind a vector wrapper, through Gymnasium's
    batched step and infos."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.vec_env import SB3VectorEnv

    kw = dict(scenario="hover-terminal", camera=False, time_limit=0.3)
    n = 3
    venv = gym.make_vec("AerialRecovery-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep", **kw)
    ours = SB3VectorEnv(gym.vector.VectorWrapper(venv) if wrapped else venv)
    assert isinstance(ours.venv, gym.vector.SyncVectorEnv) != wrapped  # the two ways
    theirs = DummyVecEnv([lambda: gym.make("AerialRecovery-v0", **kw) for _ in range(n)])
    try:
        _assert_same_episodes(ours, theirs, n)
    finally:
        ours.close()
        theirs.close()
    with pytest.raises(ValueError, match="autoreset_mode"):
        SB3VectorEnv(gym.make_vec("AerialRecovery-v0", num_envs=1,
                                  vectorization_mode="vector_entry_point", **kw))
