"""An evaluation's report: its tables, why episodes fail (one cause per episode) and the
breakdowns by cause and by the mission drawn.

:func:`episode_cause` names the first cause that explains a failure, from the outcome, the
policy's own report (:class:`~aerial_recovery_env.policy.PolicyDiagnostics`: whether it
acquired the platform, how many landings it began, why it broke them off) and the relative
motion just before the first contact:

* ``never_acquired``: timed out without acquiring the platform (the reference never reached
  ``track``);
* ``never_commanded``: acquired it but never began a landing (the steady condition was never
  met);
* ``tag_lost`` / ``drifted``: timed out after its last landing was broken off because the tag
  was lost, or because it drifted off the platform;
* ``landing_timeout``: timed out during a landing (holding its height while off centre);
* ``hard_touchdown_sink``, ``hard_touchdown_heave``, ``hard_touchdown_lateral``: the first
  contact above the speed limit, mostly vertical with the child moving more (it sank too
  fast), mostly vertical with the platform moving more (she heaved into it), or mostly
  horizontal (a sliding, off-pace contact);
* ``off_zone``: touched the platform but not inside the capture zone (off centre, a rotor on
  the rim, or no capture within the contact timeout);
* ``crashed_ground``, ``crashed_mother``, ``out_of_bounds``: as the outcome says;
* ``timeout``: a policy without the reference's notions that ran out of time.

A failure with a rotor at its limit for more than :data:`SATURATION_SHARE` of the steps after
the grace period is also counted as ``saturated`` (beside its cause, not instead of it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from aerial_recovery_env.policy import PolicyDiagnostics

CAUSES = ("captured", "never_acquired", "never_commanded", "tag_lost", "drifted",
          "landing_timeout", "hard_touchdown_sink", "hard_touchdown_heave",
          "hard_touchdown_lateral", "off_zone", "crashed_ground", "crashed_mother",
          "out_of_bounds", "timeout")
SATURATION_SHARE = 0.05
"""Share of the steps after the grace period with a rotor at its limit that marks a failed
episode as saturated."""
SPEED_BANDS = ((0.0, 0.5, "hover"), (0.5, 10.0, "< 10 m/s"), (10.0, 13.0, "10-13 m/s"),
               (13.0, math.inf, ">= 13 m/s"))
"""Bands of the mother's speed for the breakdown of a randomised suite."""


def episode_cause(outcome: str, diag: PolicyDiagnostics, child_velocity: Sequence[float],
                  platform_velocity: Sequence[float]) -> str:
    """The cause of an episode's end (``captured`` for a success); the velocities (m/s, W)
    are those of the last step before it ended."""
    if outcome == "captured":
        return "captured"
    if outcome == "hard_landing":
        rel = np.asarray(child_velocity, float) - np.asarray(platform_velocity, float)
        if math.hypot(rel[0], rel[1]) > abs(rel[2]):
            return "hard_touchdown_lateral"
        heave = abs(float(platform_velocity[2])) > abs(float(child_velocity[2]))
        return "hard_touchdown_heave" if heave else "hard_touchdown_sink"
    if outcome == "crashed_platform":
        return "off_zone"
    if outcome != "timeout":
        return outcome
    if diag.tracked is None:
        return "timeout"
    if not diag.tracked:
        return "never_acquired"
    if diag.attempts == 0:
        return "never_commanded"
    if len(diag.aborts) >= diag.attempts:
        return diag.aborts[-1]
    return "landing_timeout"


def speed_band(speed: float) -> str:
    for lo, hi, name in SPEED_BANDS:
        if lo <= speed < hi:
            return name
    return SPEED_BANDS[-1][2]


def breakdown(results: Sequence[Any]) -> dict[str, Any]:
    """Counts of the episodes' causes, failures saturated, and (for every grouping that
    varies over the episodes: the mother's mode, her speed band, the turbulence) successes
    out of episodes per group."""
    causes: dict[str, int] = {}
    for r in results:
        causes[r.cause] = causes.get(r.cause, 0) + 1
    out: dict[str, Any] = {
        "causes": {c: causes[c] for c in CAUSES if c in causes},
        "failures_saturated": sum(1 for r in results if not r.success
                                  and r.saturated_fraction > SATURATION_SHARE),
    }
    groups = {"mother_mode": lambda r: r.mother_mode,
              "speed_band": lambda r: speed_band(r.mother_speed),
              "turbulence": lambda r: r.turbulence}
    for name, key in groups.items():
        table: dict[str, list[int]] = {}
        for r in results:
            row = table.setdefault(key(r), [0, 0])
            row[0] += int(r.success)
            row[1] += 1
        if len(table) > 1:
            order = [b[2] for b in SPEED_BANDS] if name == "speed_band" else sorted(table)
            out[f"by_{name}"] = {k: {"success": table[k][0], "episodes": table[k][1]}
                                 for k in order if k in table}
    return out


def format_breakdown(summary: dict[str, Any]) -> str:
    """The breakdown of a summary (:func:`breakdown`, under ``diagnosis``) as Markdown."""
    d = summary["diagnosis"]
    lines = ["", "| cause | episodes |", "| --- | --- |"]
    lines += [f"| {c} | {n} |" for c, n in d["causes"].items()]
    lines.append(f"| (failures with a rotor saturated > {SATURATION_SHARE:.0%} of the time) "
                 f"| {d['failures_saturated']} |")
    for key in ("by_mother_mode", "by_speed_band", "by_turbulence"):
        if key in d:
            lines += ["", f"| {key[3:].replace('_', ' ')} | success / episodes |",
                      "| --- | --- |"]
            lines += [f"| {k} | {v['success']} / {v['episodes']} |" for k, v in d[key].items()]
    return "\n".join(lines)


def format_table(summary: dict[str, Any]) -> str:
    def f(stat: dict | None, key: str, fmt: str = "{:.3f}") -> str:
        return "-" if stat is None else fmt.format(stat[key])

    lo, hi = summary["success_rate_ci95"]
    rows = [
        ("policy", summary["policy"]),
        ("scenario", summary["scenario"]),
        ("episodes (seeds)", f"{summary['episodes']} ({summary['seed']}.."
                             f"{summary['seed'] + summary['episodes'] - 1})"),
        ("success rate [95% CI]", f"{summary['success_rate']:.2%} [{lo:.2%}, {hi:.2%}]"),
        ("first-attempt success", f"{summary['first_attempt_success_rate']:.2%}"),
        ("outcomes", ", ".join(f"{k} {v}" for k, v in sorted(summary["outcomes"].items()))),
        ("landing error m (median / p95 / max)",
         " / ".join(f(summary["landing_error_m"], k) for k in ("median", "p95", "max"))),
        ("touchdown speed m/s (median / p95 / max)",
         " / ".join(f(summary["touchdown_speed_mps"], k) for k in ("median", "p95", "max"))),
        ("time to land s (median / max)",
         " / ".join(f(summary["time_to_land_s"], k, "{:.1f}") for k in ("median", "max"))),
        ("peak rotor speed after 5 s, rad/s", f"{summary['max_rotor_speed_after_grace']:.0f}"),
        ("episodes saturated after 5 s", str(summary["episodes_with_saturation_after_grace"])),
        ("wall time s", f"{summary['wall_time_s']:.1f}"),
    ]
    width = max(len(k) for k, _ in rows)
    lines = ["| metric | value |", "| --- | --- |"]
    lines += [f"| {k:<{width}} | {v} |" for k, v in rows]
    return "\n".join(lines)


def format_comparison(summaries: list[dict[str, Any]]) -> str:
    """One Markdown table of several policies' summaries (same scenario and seeds)."""
    def f(stat: dict | None, key: str) -> str:
        return "-" if stat is None else f"{stat[key]:.3f}"

    lines = ["| policy | scenario | episodes (seeds) | success [95% CI] | landing error m "
             "(median / p95) | touchdown m/s (median / p95) | time to land s (median) | "
             "outcomes |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for s in summaries:
        lo, hi = s["success_rate_ci95"]
        t = s["time_to_land_s"]
        t_land = "-" if t is None else f"{t['median']:.1f}"
        lines.append(
            f"| {s['policy']} | {s['scenario']} | {s['episodes']} ({s['seed']}.."
            f"{s['seed'] + s['episodes'] - 1}) | {s['success_rate']:.0%} [{lo:.0%}, {hi:.0%}] "
            f"| {f(s['landing_error_m'], 'median')} / {f(s['landing_error_m'], 'p95')} "
            f"| {f(s['touchdown_speed_mps'], 'median')} / {f(s['touchdown_speed_mps'], 'p95')} "
            f"| {t_land} | {', '.join(f'{k} {n}' for k, n in sorted(s['outcomes'].items()))} |")
    return "\n".join(lines)
