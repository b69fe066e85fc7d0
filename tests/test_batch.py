"""The vector entry point's batched step (``aerial_recovery_env.batch``) against the same
environments stepped one by one: the same observations, rewards, flags and infos bit for bit,
through contact phases finished by PyBullet, episode ends and autoresets, and with
environments the compiled step does not cover mixed in; its random streams against NumPy's;
its ``hypot`` against CPython's; and the cache stamp that covers a kernel's callees."""

from __future__ import annotations

import importlib.util
import math
import sys
from collections import Counter

import numpy as np
import pytest
from numba import njit

from aerial_recovery_env import batch_step, numerics
from aerial_recovery_env.kernel_cache import cache_with
from aerial_recovery_env.vector import AerialRecoveryVectorEnv
from tests.test_vector import _assert_same


def _pair(n: int, mode: str = "NextStep",
          **kw) -> tuple[AerialRecoveryVectorEnv, AerialRecoveryVectorEnv]:
    batched = AerialRecoveryVectorEnv(n, autoreset_mode=mode, camera=False, **kw)
    in_turn = AerialRecoveryVectorEnv(n, autoreset_mode=mode, batched=False, camera=False,
                                      **kw)
    assert batched.batch is not None and in_turn.batch is None
    return batched, in_turn


def _count_statuses(monkeypatch) -> Counter:
    """What the compiled step made of each environment it was given, counted."""
    counts: Counter = Counter()
    step = batch_step.step_many

    def counting(status, *args):
        given = status == batch_step.DONE
        step(status, *args)
        counts.update(status[given].tolist())

    monkeypatch.setattr(batch_step, "step_many", counting)
    return counts


@pytest.mark.parametrize("scenario, action, steps, limit, mode", [
    ("hover", "ctbr", 700, 2.5, "NextStep"),    # take-off from the ground: contact phases
    ("circling-terminal", "ctbr", 700, 30.0, "NextStep"),  # the circling mother, episode ends
    ("randomized", "ctbr", 600, 3.0, "NextStep"),  # turbulence, her gust response, drawn
    ("circling-gusty", "ctbr", 500, 2.0, "NextStep"),    # turbulence, her gust response
    ("hover-terminal", "motors", 400, 30.0, "NextStep"),   # rotor-speed commands
    ("hover-terminal", "ctbr", 400, 1.0, "SameStep"),      # the other autoreset mode
])
def test_the_batched_step_flies_the_episodes_of_the_step_in_turn(monkeypatch, scenario,
                                                                 action, steps, limit, mode):
    counts = _count_statuses(monkeypatch)
    n = 4
    ours, theirs = _pair(n, mode, scenario=scenario, action=action, time_limit=limit)
    _assert_same(ours.reset(seed=11), theirs.reset(seed=11), "reset")
    rng = np.random.default_rng(2)
    hover = ours.envs[0].unwrapped.hover_action if action == "ctbr" else np.zeros(4)
    ends = 0
    for k in range(steps):
        a = (hover + 0.3 * rng.standard_normal((n, 4))).astype(np.float32)
        got, want = ours.step(a), theirs.step(a)
        _assert_same(got, want, f"step {k}")
        for x, y in zip(got[:4], want[:4]):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes(), f"step {k}"
        ends += int((got[2] | got[3]).sum())
        if k % 97 == 0:  # the environments themselves, read mid-episode, agree too
            for e, f in zip(ours.envs, theirs.envs):
                assert e.unwrapped.truth().position.tobytes() == \
                    f.unwrapped.truth().position.tobytes()
    assert ends >= 2
    assert counts[batch_step.DONE] > steps  # the compiled step did the bulk of the work
    if scenario == "hover":
        assert counts[batch_step.FINISH_IN_PYTHON] > 0  # and handed contact phases over
    ours.close()
    theirs.close()


def test_environments_the_batch_does_not_cover_step_themselves_beside_it(monkeypatch):
    """An environment the compiled step does not cover (here marked so by hand) is stepped
    by its own ``step`` among ones the batch steps, and every episode is the same."""
    from aerial_recovery_env import batch

    ours, theirs = _pair(3, scenario="circling-terminal", time_limit=1.0)
    target = ours.envs[1].unwrapped
    real = batch.covered
    monkeypatch.setattr(batch, "covered", lambda env, n: real(env, n) and env is not target)
    _assert_same(ours.reset(seed=8), theirs.reset(seed=8), "reset")
    rng = np.random.default_rng(5)
    hover = target.hover_action
    for k in range(250):
        a = (hover + 0.2 * rng.standard_normal((3, 4))).astype(np.float32)
        _assert_same(ours.step(a), theirs.step(a), f"step {k}")
    assert not ours.batch.covered[1] and ours.batch.covered[[0, 2]].all()
    ours.close()
    theirs.close()


def test_make_vec_takes_the_batched_switch():
    """``gym.make_vec(..., batched=False)`` reaches the entry point; the batch is the default
    only for the autoreset modes it implements."""
    import gymnasium as gym

    kw = dict(num_envs=2, vectorization_mode="vector_entry_point", camera=False)
    for batched, mode, has in ((True, "NextStep", True), (False, "NextStep", False),
                               (True, "SameStep", True), (True, "Disabled", False)):
        venv = gym.make_vec("AerialRecovery-v0", batched=batched, autoreset_mode=mode, **kw)
        assert (venv.unwrapped.batch is not None) == has, (batched, mode)
        venv.close()
    venv = gym.make_vec("AerialRecovery-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        observation="vision")  # a Dict space
    assert venv.unwrapped.batch is None
    venv.close()


def test_a_bad_action_steps_no_environment():
    venv = AerialRecoveryVectorEnv(3, scenario="hover-terminal", camera=False)
    venv.reset(seed=0)
    venv.step(np.zeros((3, 4), dtype=np.float32))
    before = [e.unwrapped.truth().time for e in venv.envs]
    bad = np.zeros((3, 4), dtype=np.float32)
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"environment 1 must be finite.*\[-1, 1\]"):
        venv.step(bad)
    with pytest.raises(ValueError, match=r"shape \(3, 4\)"):
        venv.step(np.zeros((2, 4)))
    assert [e.unwrapped.truth().time for e in venv.envs] == before
    venv.close()


def test_the_bit_generator_draws_numpys_stream():
    """Normals drawn through a Generator's bit generator are its own next ones, and NumPy
    carries on from where the compiled draws stopped."""
    ours, theirs = np.random.default_rng(123), np.random.default_rng(123)
    addrs = np.array(numerics.bit_generator(ours), dtype=np.uintp)
    got = np.empty((5, 6))
    numerics.draw_normals(addrs, got)
    np.testing.assert_array_equal(got, theirs.standard_normal((5, 6)))
    assert ours.random() == theirs.random()
    numerics.draw_normals(addrs, got)
    np.testing.assert_array_equal(got, theirs.standard_normal((5, 6)))


def test_py_hypot_is_cpythons_math_hypot():
    rng = np.random.default_rng(4)
    m = 200_000
    x = rng.standard_normal(m) * 10.0 ** rng.uniform(-6, 4, m)
    y = rng.standard_normal(m) * 10.0 ** rng.uniform(-6, 4, m)
    x[:100], y[100:200], y[200:300] = 0.0, 0.0, x[200:300]

    @njit
    def many(a, b, out):
        for i in range(a.size):
            out[i] = numerics.py_hypot(a[i], b[i])

    got = np.empty(m)
    many(x, y, got)
    want = np.array([math.hypot(a, b) for a, b in zip(x.tolist(), y.tolist())])
    assert np.array_equal(got, want)
    libm = np.hypot(x, y)  # the C library's differs, so the test can tell them apart
    assert np.count_nonzero(libm != want) > 0


def test_py_hypot3_is_cpythons_three_argument_math_hypot():
    rng = np.random.default_rng(6)
    m = 200_000
    x, y, z = (rng.standard_normal(m) * 10.0 ** rng.uniform(-6, 4, m) for _ in range(3))
    x[:100], y[100:200], z[200:300] = 0.0, 0.0, 0.0

    @njit
    def many(a, b, c, out):
        for i in range(a.size):
            out[i] = numerics.py_hypot3(a[i], b[i], c[i])

    got = np.empty(m)
    many(x, y, z, got)
    want = np.array([math.hypot(a, b, c) for a, b, c in zip(x.tolist(), y.tolist(),
                                                            z.tolist())])
    assert np.array_equal(got, want)
    naive = np.sqrt((x * x + y * y) + z * z)  # the plain root differs, so the test can tell
    assert np.count_nonzero(naive != want) > 0


def test_py_pow_is_cpythons_float_power_and_a_literal_square_is_not():
    """CPython's ``x ** 2`` is the C library's pow; a kernel's ``x ** 2`` (or pow with a
    literal 2) is LLVM's ``x * x``, which this machine's C library differs from in the last
    bit now and then (where a C library's pow is correctly rounded, the two agree)."""
    rng = np.random.default_rng(5)
    x = rng.standard_normal(200_000) * 10.0 ** rng.uniform(-6, 4, 200_000)
    two = np.array([2.0])

    @njit
    def squares(a, e, out, folded):
        for i in range(a.size):
            out[i] = numerics.py_pow(a[i], e[0])
            folded[i] = a[i] ** 2

    got, folded = np.empty_like(x), np.empty_like(x)
    squares(x, two, got, folded)
    want = np.array([v ** 2 for v in x.tolist()])
    assert np.array_equal(got, want)
    if not np.array_equal(folded, want):   # (here: the C library's pow is not x * x)
        assert np.count_nonzero(folded != want) < 0.01 * x.size


def test_the_cache_stamp_covers_the_callees_files(tmp_path):
    caller, callee = tmp_path / "caller_mod.py", tmp_path / "callee_mod.py"
    caller.write_text("def f(x):\n    return x + 1.0\n")
    callee.write_text("# one\n")
    assert cache_with(str(caller), str(callee))
    spec = importlib.util.spec_from_file_location("caller_mod", caller)
    module = importlib.util.module_from_spec(spec)
    sys.modules["caller_mod"] = module
    try:
        spec.loader.exec_module(module)
        kernel = njit(cache=True)(module.f)
        assert kernel(1.0) == 2.0
        locator = kernel._cache._impl.locator
        before = locator.get_source_stamp()
        callee.write_text("# two, a different size\n")
        assert locator.get_source_stamp() != before
    finally:
        del sys.modules["caller_mod"]


def test_an_environment_changed_directly_is_taken_up_by_the_batch():
    """Moving one environment's child by hand between steps (``set_child_state``, a user's
    intervention) reaches the batched step as it reaches the step in turn."""
    ours, theirs = _pair(3, scenario="hover-terminal")
    ours.reset(seed=3)
    theirs.reset(seed=3)
    a = np.tile(ours.envs[0].unwrapped.hover_action, (3, 1))
    for k in range(60):
        if k == 20:
            for venv in (ours, theirs):
                e = venv.envs[1].unwrapped
                e.set_child_state(e.truth().position + np.array([0.5, 0.0, 1.0]),
                                  velocity=(1.0, 0.0, 0.0))
        _assert_same(ours.step(a), theirs.step(a), f"step {k}")
    ours.close()
    theirs.close()
