"""One scoring harness for every policy: seeded episodes, per-episode metrics, a summary.

Episode ``k`` of a run with ``seed=S`` is reset with seed ``S + k``, so two policies scored
with the same seed meet the same episodes (the same mother motion, sensor noise and start).
Episodes are independent, so ``jobs > 1`` runs them in worker processes, and a Ray backend
(:mod:`train.backend`) as tasks on a cluster, with identical per-episode results.

Metrics of an episode: ``outcome``, ``success``, ``first_attempt`` (the reference counts its
landing attempts; elsewhere a success is a first attempt), ``time_to_land_s``,
``landing_error_m``, ``touchdown_speed_mps``, ``max_rotor_speed`` (after the first
``SATURATION_GRACE_S`` s) and ``saturated_fraction`` (of those steps, with a rotor at its
limit)."""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import aerial_recovery_env  # noqa: F401  (registers the environment)
from aerial_recovery_env.names import did_you_mean
from aerial_recovery_env.policy import DiagnosablePolicy, Policy, PolicyDiagnostics
from baselines.control import CONTROLLERS
from baselines.reference import PRESETS, ReferencePolicy
from baselines.settings import NESTED, PolicyConfig, setting_names

from .backend import Backend
from .handover import HandoverPolicy, check_handover
from .report import breakdown, episode_cause

SATURATION_GRACE_S = 5.0
"""The chase's first seconds, where the paper also sees the rotors at their limit."""
SATURATION_LEVEL = 0.995
"""A rotor above this fraction of its maximum speed counts as saturated."""


@dataclass(frozen=True)
class PolicySpec:
    """What to evaluate: ``reference`` (with ``controller``), ``random``, ``hover``, a shipped
    agent by name (:mod:`agents.shipped`) or the path of a Stable-Baselines3 checkpoint."""

    kind: str
    controller: str = "se3_drag"
    path: str | None = None
    settings: tuple[tuple[str, Any], ...] = ()
    """The reference's :class:`~baselines.settings.PolicyConfig` overrides (name, value), and
    ``preset``: a name in :data:`~baselines.presets.PRESETS` instead of the one the
    scenario calls for."""
    name: str | None = None
    """A shipped agent's name (its label)."""
    handover: str | None = None
    """The reference flies until it enters this phase, then the policy (train.handover)."""

    @staticmethod
    def parse(text: str, controller: str = "se3_drag", settings: dict[str, Any] | None = None,
              handover: str | None = None) -> PolicySpec:
        if handover is not None:  # the policy's own spec, flown after the reference's phase
            check_handover(handover, text)
            return replace(PolicySpec.parse(text, controller, settings), handover=handover)
        settings = settings or {}
        if settings and text != "reference":
            raise ValueError("reference settings apply to --policy reference only")
        if text in ("reference", "random", "hover"):
            if text == "reference" and controller not in CONTROLLERS:
                raise ValueError(f"unknown controller {controller!r}; choose one of "
                                 f"{', '.join(CONTROLLERS)}")
            allowed = setting_names() | {"preset"}
            unknown = sorted(set(settings) - allowed)
            if unknown:
                raise ValueError(f"unknown reference setting(s) {', '.join(unknown)}; "
                                 f"allowed: {', '.join(sorted(allowed))}")
            for key, value in settings.items():
                part, dot, name = key.partition(".")
                if dot:
                    NESTED[part](**{name: value})   # a nested setting's own checks
                elif key != "preset":
                    PolicyConfig(**{key: value})   # and a setting of its own
            preset = settings.get("preset")
            if preset is not None and preset not in PRESETS:
                raise ValueError(f"unknown reference preset {preset!r}; choose one of "
                                 f"{', '.join(PRESETS)}")
            return PolicySpec(text, controller, settings=tuple(sorted(settings.items())))
        p = Path(text)
        if p.suffix == ".zip":
            if not p.is_file():
                raise ValueError(f"checkpoint {text!r} does not exist")
            return PolicySpec("sb3", controller, str(p))
        from agents.shipped import shipped

        agents = shipped()
        if text in agents:
            return PolicySpec("sb3", controller, str(agents[text].checkpoint), name=text)
        names = ("reference", "random", "hover", *agents)
        hint = did_you_mean(text, names) or "."
        raise ValueError(f"unknown policy {text!r}{hint} Use reference, "
                         f"random, hover, a shipped agent ({', '.join(agents)}; "
                         "aerial-recovery agents lists them) or the path of a "
                         "Stable-Baselines3 .zip checkpoint")

    @property
    def label(self) -> str:
        if self.handover is not None:
            return f"{replace(self, handover=None).label} from {self.handover}"
        if self.kind == "reference":
            extra = "".join(f", {k}={v}" for k, v in self.settings)
            return f"reference[{self.controller}{extra}]"
        if self.kind != "sb3":
            return self.kind
        if self.name:
            return self.name
        p = Path(str(self.path))  # the run folder and the file: "ppo-run/best_model"
        return f"{p.parent.name}/{p.stem}" if p.parent.name else p.stem


@dataclass
class EpisodeResult:
    seed: int
    outcome: str
    success: bool
    first_attempt: bool
    attempts: int
    time_s: float
    time_to_land_s: float
    landing_error_m: float
    touchdown_speed_mps: float
    max_rotor_speed: float
    saturated_fraction: float
    mpc_failures: int
    reward: float
    cause: str = ""
    """Why it ended (:data:`train.report.CAUSES`)."""
    mother_mode: str = ""
    mother_speed: float = math.nan
    turbulence: str = ""
    """The mission flown (the episode's draw in a randomised scenario)."""


@dataclass
class Trace:
    """Time series of one episode, for the plots (all in W, SI)."""

    t: list[float] = field(default_factory=list)
    child: list[list[float]] = field(default_factory=list)
    platform: list[list[float]] = field(default_factory=list)
    reference: list[list[float]] = field(default_factory=list)
    child_v: list[list[float]] = field(default_factory=list)
    platform_v: list[list[float]] = field(default_factory=list)
    rotors: list[list[float]] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    max_rotor_speed: float = 0.0
    frames: list[Any] = field(default_factory=list)


def make_policy(spec: PolicySpec, env: gym.Env) -> Policy:
    """An object with SB3's ``predict`` for ``spec`` on ``env``."""
    if spec.handover is not None:
        return HandoverPolicy(make_policy(replace(spec, handover=None), env), env,
                              spec.handover)
    if spec.kind == "reference":
        settings = dict(spec.settings)
        return ReferencePolicy.from_env(env, controller=spec.controller,
                                        preset=settings.pop("preset", None), **settings)
    if spec.kind == "random":
        return _RandomPolicy(env)
    if spec.kind == "hover":
        return _HoverPolicy(env)
    from agents.checkpoint import load_policy  # needs the rl extra

    return load_policy(spec.path, env)


class _RandomPolicy:
    def __init__(self, env: gym.Env) -> None:
        self.space = env.action_space
        self.rng = np.random.default_rng(0)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        a = self.rng.uniform(self.space.low, self.space.high).astype(np.float32)
        return a, None


class _HoverPolicy:
    def __init__(self, env: gym.Env) -> None:
        u = env.unwrapped
        if u.action_mode != "ctbr":
            raise ValueError("the hover policy needs action='ctbr'")
        self.action = u.hover_action.copy()

    def reset(self) -> None:
        pass

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.action.copy(), None


def make_env(scenario: str, observation: str, overrides: dict[str, Any],
             render: bool = False) -> gym.Env:
    return gym.make("AerialRecovery-v0", scenario=scenario, observation=observation,
                    render_mode="rgb_array" if render else None, **overrides)


def run_episode(env: gym.Env, policy: Policy, seed: int, trace: Trace | None = None,
                video_every: int = 0) -> EpisodeResult:
    """One seeded episode; the metrics come from the environment's truth snapshot and the
    policy's :class:`~aerial_recovery_env.policy.PolicyDiagnostics` (if it has any)."""
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset()
    limit = u.child_params.max_rotor_speed
    steps_after, saturated, max_rotor, total = 0, 0, 0.0, 0.0
    start = True
    info: dict[str, Any] = {}
    k = 0
    truth = u.truth()
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        before = truth
        obs, r, term, trunc, info = env.step(action)
        total += float(r)
        k += 1
        truth = u.truth()
        rotors = truth.rotor_speeds
        if truth.time > SATURATION_GRACE_S:
            steps_after += 1
            top = max(rotors)
            max_rotor = max(max_rotor, top)
            saturated += top >= SATURATION_LEVEL * limit
        if trace is not None:
            _record(trace, u, truth, policy)
            if video_every and k % video_every == 0:
                trace.frames.append(env.render())
        if term or trunc:
            break
    diag = diagnostics(policy)
    attempts = diag.attempts
    success = bool(info.get("is_success", False))
    if trace is not None:
        trace.max_rotor_speed = max_rotor
    t_end = float(u.truth().time)
    outcome = str(info.get("outcome", "timeout"))
    sc = u.scenario
    return EpisodeResult(
        seed=seed, outcome=outcome, success=success,
        first_attempt=success and attempts <= 1, attempts=attempts, time_s=t_end,
        time_to_land_s=t_end if success else math.nan,
        landing_error_m=float(info.get("landing_error_m", math.nan)),
        touchdown_speed_mps=float(info.get("touchdown_speed_mps", math.nan)),
        max_rotor_speed=max_rotor,
        saturated_fraction=saturated / steps_after if steps_after else 0.0,
        mpc_failures=diag.solver_failures, reward=total,
        cause=episode_cause(outcome, diag, before.velocity, before.mother.platform_velocity),
        mother_mode=sc.mother_mode, turbulence=sc.turbulence,
        mother_speed=0.0 if sc.mother_mode == "hover" else float(sc.mother_speed))


def diagnostics(policy: Policy) -> PolicyDiagnostics:
    """The policy's own report of its episode, or the defaults for one without any."""
    if isinstance(policy, DiagnosablePolicy):
        return policy.diagnostics()
    return PolicyDiagnostics()


def _record(trace: Trace, u: Any, truth: Any, policy: Policy) -> None:
    ms = truth.mother
    trace.t.append(truth.time)
    trace.child.append(truth.position.tolist())
    trace.platform.append(ms.platform_position.tolist())
    trace.child_v.append(truth.velocity.tolist())
    trace.platform_v.append(ms.platform_velocity.tolist())
    trace.rotors.append(list(truth.rotor_speeds))
    diag = diagnostics(policy)
    if diag.reference_position is not None:
        # the reference is flown in the child's navigation frame; shift it by the
        # navigation error so it is drawn in the true frame beside the child
        nav_err = u.sensors["navigation"].solution.position - truth.position
        trace.reference.append((diag.reference_position - nav_err).tolist())
        trace.phase.append(diag.phase)
    else:
        trace.reference.append([math.nan] * 3)
        trace.phase.append("")


# ---------------------------------------------------------------------------------------
def _worker(args: tuple) -> list[dict]:
    spec, scenario, observation, overrides, seeds = args
    env = make_env(scenario, observation, overrides)
    policy = make_policy(spec, env)
    out = [asdict(run_episode(env, policy, s)) for s in seeds]
    env.close()
    return out


def evaluate(spec: PolicySpec, scenario: str, observation: str = "state", episodes: int = 10,
             seed: int = 0, overrides: dict[str, Any] | None = None, jobs: int = 1,
             progress: Callable[[int], None] | None = None, trace: Trace | None = None,
             trace_episode: int = 0, backend: Backend | None = None,
             batch: int | None = None) -> list[EpisodeResult]:
    """Run ``episodes`` episodes (seeds ``seed .. seed + episodes - 1``), in this process
    (``jobs == 1``), in ``jobs`` worker processes or as Ray tasks (``backend``, an entered
    :class:`~train.backend.Backend`; it replaces ``jobs``), ``batch`` seeds per task (default:
    1 locally; on Ray enough for about two tasks per worker, at most 10). The results are the
    same on every backend. With ``trace`` (in this process) episode ``trace_episode`` is
    recorded into it."""
    overrides = overrides or {}
    seeds = [seed + k for k in range(episodes)]
    b = backend or Backend("local", jobs)
    if b.name == "local" and b.jobs <= 1:
        env = make_env(scenario, observation, overrides)
        policy = make_policy(spec, env)
        results = []
        for k, s in enumerate(seeds):
            results.append(run_episode(env, policy, s, trace if k == trace_episode else None))
            if progress:
                progress(1)
        env.close()
        return results
    with nullcontext(b) if backend is not None else b:
        if batch is None:
            batch = 1 if b.name == "local" else min(10, -(-episodes // (2 * b.workers)))
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        chunks = [seeds[i:i + batch] for i in range(0, episodes, batch)]
        parts = b.map(_worker, [(spec, scenario, observation, overrides, c) for c in chunks],
                      progress=(lambda part: progress(len(part))) if progress else None,
                      describe=_describe)
    return [EpisodeResult(**d) for part in parts for d in part]


def _describe(args: tuple) -> str:
    spec, scenario, _, _, seeds = args
    what = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}-{seeds[-1]}"
    return f"{spec.label} on {scenario}, {what}"


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _stats(values: list[float]) -> dict[str, float] | None:
    v = np.array([x for x in values if not math.isnan(x)])
    if v.size == 0:
        return None
    return {"mean": float(v.mean()), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def summarise(results: list[EpisodeResult], spec: PolicySpec, scenario: str,
              observation: str, seed: int, wall: float,
              overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    n = len(results)
    ok = [r for r in results if r.success]
    outcomes = dict(Counter(r.outcome for r in results))  # in order of first appearance
    lo, hi = wilson_interval(len(ok), n)
    return {
        "policy": spec.label, "scenario": scenario, "observation": observation,
        "overrides": overrides or {}, "episodes": n, "seed": seed,
        "success_rate": len(ok) / n if n else math.nan,
        "success_rate_ci95": [lo, hi],
        "first_attempt_success_rate": sum(r.first_attempt for r in results) / n if n else 0,
        "outcomes": outcomes,
        "landing_error_m": _stats([r.landing_error_m for r in ok]),
        "touchdown_speed_mps": _stats([r.touchdown_speed_mps for r in ok]),
        "time_to_land_s": _stats([r.time_to_land_s for r in ok]),
        "max_rotor_speed_after_grace": max((r.max_rotor_speed for r in results), default=0.0),
        "episodes_with_saturation_after_grace": sum(r.saturated_fraction > 0 for r in results),
        "mpc_failures": sum(r.mpc_failures for r in results),
        "diagnosis": breakdown(results),
        "wall_time_s": wall,
    }


def write_outputs(out: Path, summary: dict[str, Any], results: list[EpisodeResult]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    with open(out / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(asdict(results[0]).keys()))
        w.writeheader()
        for r in results:  # 9.700000000000001 (a sum of 0.01 s steps) written as 9.7
            w.writerow({k: round(v, 9) if isinstance(v, float) else v
                        for k, v in asdict(r).items()})
