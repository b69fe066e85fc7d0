"""The paper's experiments (design document, "The paper's results") beside its numbers.

* ``table4``: the 10 m/s circle ``x = 10 sin t, y = 10 cos t`` at 5 m tracked by ``pid``,
  ``se3`` and ``se3_drag``: MAE and E_max per axis of the true position over t > 5 s of a
  30 s run, the controller fed by the child's navigation solution (as the paper's ran on
  PX4's estimator) and, beside it, by the simulator's true state (the controller alone).
* ``table5``: the same circle through the MPC generator (its reference is the circle itself)
  and the SE(3) controller with drag: the generator's error (its output against the circle)
  and the tracking error (the child against the circle).
* ``hover`` and ``circling``: one full recovery each with the reference policy's ``paper``
  preset unless another is named (state observation, default sensors): time to land,
  horizontal error after it first stays under 1 m, touchdown relative speed, peak rotor
  speed after the first 5 s.
* ``robustness``: 20 circling recoveries (seeds S..S+19): landed at the first attempt, after
  a second landing, failed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from aerial_recovery_env import AerialRecoveryEnv
from baselines.control import Reference, flat_attitude, make_controller
from baselines.mpc import MPCGenerator
from baselines.settings import PRESETS

from .evaluate import PolicySpec, Trace, evaluate, make_env, make_policy, run_episode

EXPERIMENTS = ("table4", "table5", "hover", "circling", "robustness")

PAPER = {
    "table4": {"pid": {"mae": [4.070, 4.207, 0.060], "emax": [7.024, 7.510, 0.181]},
               "se3": {"mae": [0.452, 0.338, 0.052], "emax": [0.865, 0.667, 0.164]},
               "se3_drag": {"mae": [0.176, 0.113, 0.042], "emax": [0.391, 0.303, 0.142]}},
    "table5": {"mpc": {"mae": [0.148, 0.143, 0.0]}, "tracking": {"mae": [0.248, 0.212, 0.049]}},
    "hover": {"time_to_land_s": 36.0, "error_below_1m_after_s": 25.0,
              "touchdown_speed_mps": "< 0.5", "peak_rotor_speed": "~500 (never saturated)"},
    "circling": {"time_to_land_s": 48.0, "error_below_1m_after_s": 40.0,
                 "touchdown_speed_mps": "< 0.5", "peak_rotor_speed": "~1000 of 1100"},
    "robustness": {"runs": 20, "first_attempt": 16, "second_attempt": 4, "failed": 0},
}
DRAG = (0.45, 0.35, 0.0)


def circle(t: float, radius: float = 10.0, omega: float = 1.0, z: float = 5.0) -> Reference:
    s, c = math.sin(omega * t), math.cos(omega * t)
    r, w = radius, omega
    return Reference(np.array([r * s, r * c, z]), np.array([r * w * c, -r * w * s, 0.0]),
                     np.array([-r * w * w * s, -r * w * w * c, 0.0]),
                     np.array([-r * w**3 * c, r * w**3 * s, 0.0]), 0.0, 0.0)


def _circle_env(seconds: float, seed: int = 0) -> AerialRecoveryEnv:
    # the mother hovers well clear of the circle (at her default point a controller that
    # falls metres behind would meet her platform)
    env = AerialRecoveryEnv(scenario="hover", camera=False, child_start=(0.0, 10.0, 5.0),
                            time_limit=seconds + 1.0, max_separation=1000.0,
                            mother_position=(60.0, 60.0, 4.0))
    env.reset(seed=seed)
    ref = circle(0.0)
    env.set_child_state(ref.position, ref.velocity,
                        flat_attitude(ref.acceleration, ref.velocity, 0.0, DRAG)[0])
    return env


FEEDBACK = ("navigation", "truth")


def track_circle(controller: Any, seconds: float = 30.0, settle: float = 5.0,
                 through_mpc: bool = False, feedback: str = "truth",
                 seed: int = 0) -> dict[str, Any]:
    """MAE and E_max (x, y, z) of the true position tracking the Table 4 circle by
    ``controller`` (a name in :data:`~baselines.control.CONTROLLERS` or an instance), fed
    by ``feedback``: the child's ``navigation`` solution or the simulator's ``truth``; with
    ``through_mpc`` also the MPC generator's own error. ``seed`` draws the sensor errors.
    ``crashed`` is True if the run ended early."""
    if feedback not in FEEDBACK:
        raise ValueError(f"unknown feedback {feedback!r}; choose one of {', '.join(FEEDBACK)}")
    env = _circle_env(seconds, seed)
    ctrl = make_controller(controller, env.child_params.mass, DRAG)
    # the paper's generator, as the ``paper`` preset solves it (OSQP)
    mpc = MPCGenerator(PRESETS["paper"]["mpc"]) if through_mpc else None
    if mpc is not None:
        r0 = circle(0.0)
        mpc.sync(r0.position, r0.velocity, r0.acceleration, r0.jerk)
    taus = 0.01 * np.arange(1, 41)
    err_track, err_mpc = [], []
    crashed = False
    for _ in range(int(seconds * env.scenario.control_hz)):
        truth = env.truth()
        t = truth.time
        ref = circle(t)
        fb = truth if feedback == "truth" else env.sensors["navigation"].solution
        if mpc is not None:
            window = [circle(t + x) for x in taus]
            out = mpc.step(np.array([w.position for w in window]),
                           np.array([w.velocity for w in window]),
                           np.array([w.acceleration for w in window]),
                           fb.position, fb.velocity, np.zeros(3))
            ref = Reference(out.position, out.velocity, out.acceleration, out.jerk, 0.0, 0.0)
            if t + 0.01 > settle:
                err_mpc.append(np.abs(out.position - circle(t + 0.01).position))
        cmd = ctrl(fb.position, fb.velocity, fb.rotation, ref)
        _, _, term, _, _ = env.step(env.scaling.encode(cmd.thrust, cmd.body_rate, np.float64))
        if term:
            crashed = True
            break
        truth = env.truth()
        if truth.time > settle:
            err_track.append(np.abs(truth.position - circle(truth.time).position))
    env.close()
    e = np.array(err_track) if err_track else np.full((1, 3), math.nan)
    res = {"mae": e.mean(axis=0).tolist(), "emax": e.max(axis=0).tolist(), "crashed": crashed}
    if mpc is not None:
        m = np.array(err_mpc)
        res["mpc"] = {"mae": m.mean(axis=0).tolist(), "emax": m.max(axis=0).tolist()}
        res["mpc_failures"] = mpc.failures
    return res


NAV_SEEDS = (0, 1, 2, 3, 4)
"""Draws the tables average over (MAE: mean; E_max: max): the sensor errors, and under the
realistic defaults the vehicle flown, its gyro and its command link, which the true-state
runs depend on too."""


def _pooled(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out = {"mae": np.mean([r["mae"] for r in runs], axis=0).tolist(),
           "emax": np.max([r["emax"] for r in runs], axis=0).tolist(),
           "crashed": any(r["crashed"] for r in runs), "runs": len(runs)}
    if "mpc" in runs[0]:
        out["mpc"] = {"mae": np.mean([r["mpc"]["mae"] for r in runs], axis=0).tolist(),
                      "emax": np.max([r["mpc"]["emax"] for r in runs], axis=0).tolist()}
        out["mpc_failures"] = sum(r["mpc_failures"] for r in runs)
    return out


def _seeds(feedback: str, seeds: tuple[int, ...] | None) -> tuple[int, ...]:
    return seeds if seeds is not None else NAV_SEEDS


def table4(seconds: float = 30.0, feedback: str = "truth",
           seeds: tuple[int, ...] | None = None) -> dict[str, Any]:
    return {name: _pooled([track_circle(name, seconds, feedback=feedback, seed=s)
                           for s in _seeds(feedback, seeds)])
            for name in ("pid", "se3", "se3_drag")}


def table5(seconds: float = 30.0, feedback: str = "truth",
           seeds: tuple[int, ...] | None = None) -> dict[str, Any]:
    r = _pooled([track_circle("se3_drag", seconds, through_mpc=True, feedback=feedback,
                              seed=s) for s in _seeds(feedback, seeds)])
    return {"mpc": r["mpc"], "tracking": {"mae": r["mae"], "emax": r["emax"]},
            "mpc_failures": r["mpc_failures"]}


def _spec(preset: str) -> PolicySpec:
    return PolicySpec.parse("reference", settings={"preset": preset})


def mission(scenario: str, seed: int, preset: str = "paper") -> tuple[dict[str, Any], Trace]:
    spec = _spec(preset)
    env = make_env(scenario, "state", {})
    policy = make_policy(spec, env)
    trace = Trace()
    res = run_episode(env, policy, seed, trace)
    env.close()
    c, p = np.asarray(trace.child), np.asarray(trace.platform)
    err = np.hypot(*(c - p)[:, :2].T)
    t = np.asarray(trace.t)
    above = np.flatnonzero(err >= 1.0)
    settle_idx = above[-1] + 1 if above.size else 0
    settled = settle_idx < len(t)
    return {"seed": seed, "outcome": res.outcome, "time_to_land_s": res.time_to_land_s,
            "error_below_1m_after_s": float(t[settle_idx]) if settled else math.nan,
            "error_after_convergence_max_m": float(err[settle_idx:].max()) if settled
            else math.nan,
            "landing_error_m": res.landing_error_m,
            "touchdown_speed_mps": res.touchdown_speed_mps,
            "peak_rotor_speed_after_5s": trace.max_rotor_speed,
            "rotor_limit": 1100.0, "attempts": res.attempts}, trace


def robustness(runs: int, seed: int, jobs: int, preset: str = "paper") -> dict[str, Any]:
    res = evaluate(_spec(preset), "circling", episodes=runs, seed=seed, jobs=jobs)
    first = sum(r.success and r.attempts <= 1 for r in res)
    second = sum(r.success and r.attempts > 1 for r in res)
    return {"runs": runs, "seed": seed, "first_attempt": first, "second_attempt": second,
            "failed": runs - first - second,
            "outcomes": {o: sum(r.outcome == o for r in res) for o in {r.outcome for r in res}}}


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.3f}"
    if isinstance(v, list):
        return " / ".join(_fmt(x) for x in v)
    return str(v)


def report(results: dict[str, Any]) -> str:
    lines = ["# Reproduction of Du et al. (2023)", ""]
    if "preset" in results:
        lines += [f"The missions fly the reference's `{results['preset']}` preset.", ""]
    if "table4" in results:
        lines += ["## Table 4: 10 m/s circle (x / y / z, m; the true position's error, the "
                  "controller fed by the navigation solution, and by the true state)", "",
                  "| controller | MAE ours (nav) | MAE ours (truth) | MAE paper | E_max ours (nav) "
                  "| E_max ours (truth) | E_max paper |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for name in ("pid", "se3", "se3_drag"):
            n, o = results["table4"]["navigation"][name], results["table4"]["truth"][name]
            p = PAPER["table4"][name]
            lines.append(f"| {name} | {_fmt(n['mae'])} | {_fmt(o['mae'])} | {_fmt(p['mae'])} "
                         f"| {_fmt(n['emax'])} | {_fmt(o['emax'])} | {_fmt(p['emax'])} |")
        lines.append("")
    if "table5" in results:
        n, o, p = results["table5"]["navigation"], results["table5"]["truth"], PAPER["table5"]
        lines += ["## Table 5: the circle through the MPC generator (MAE x / y / z, m)", "",
                  "| | ours (nav) | ours (truth) | paper |", "| --- | --- | --- | --- |",
                  f"| MPC output | {_fmt(n['mpc']['mae'])} | {_fmt(o['mpc']['mae'])} "
                  f"| {_fmt(p['mpc']['mae'])} |",
                  f"| tracking | {_fmt(n['tracking']['mae'])} | {_fmt(o['tracking']['mae'])} "
                  f"| {_fmt(p['tracking']['mae'])} |", ""]
    for name in ("hover", "circling"):
        if name in results:
            o, p = results[name], PAPER[name]
            lines += [f"## Recovery, mother {name} (seed {o['seed']})", "",
                      "| metric | ours | paper |", "| --- | --- | --- |"]
            for key in ("time_to_land_s", "error_below_1m_after_s", "touchdown_speed_mps"):
                lines.append(f"| {key} | {_fmt(o[key])} | {p[key]} |")
            lines.append(f"| peak rotor speed (rad/s) | {o['peak_rotor_speed_after_5s']:.0f} of "
                         f"1100 | {p['peak_rotor_speed']} |")
            lines.append(f"| outcome | {o['outcome']} (error {_fmt(o['landing_error_m'])} m) "
                         f"| landed |")
            lines.append("")
    if "robustness" in results:
        o, p = results["robustness"], PAPER["robustness"]
        lines += [f"## Robustness: {o['runs']} circling recoveries (seeds {o['seed']}..)", "",
                  "| | ours | paper |", "| --- | --- | --- |"]
        for key in ("first_attempt", "second_attempt", "failed"):
            lines.append(f"| {key} | {o[key]} | {p[key]} |")
        lines.append("")
    return "\n".join(lines)


def reproduce(only: list[str], out: Path, seed: int = 0, jobs: int = 1,
              robustness_runs: int = 20, preset: str = "paper") -> dict[str, Any]:
    """The experiments named in ``only``; the missions fly the reference's ``preset``
    (the paper's pipeline by default)."""
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    if {"hover", "circling", "robustness"} & set(only):
        results["preset"] = preset
    if "table4" in only:
        results["table4"] = {fb: table4(feedback=fb) for fb in FEEDBACK}
    if "table5" in only:
        results["table5"] = {fb: table5(feedback=fb) for fb in FEEDBACK}
    for name in ("hover", "circling"):
        if name in only:
            results[name], trace = mission(name, seed, preset)
            from .plots import plot_episode

            plot_episode(trace, out / name, f"reference - {name} - seed {seed}", 1100.0)
    if "robustness" in only:
        results["robustness"] = robustness(robustness_runs, seed, jobs, preset)
    (out / "results.json").write_text(json.dumps(_clean(results), indent=2))
    (out / "report.md").write_text(report(results))
    return results


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    if isinstance(x, float) and math.isnan(x):
        return None
    return x
