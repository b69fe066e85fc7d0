"""``aerial-recovery sweep FILE``: training runs over seeds and a grid or a random search of
hyperparameters, from a versioned sweep file, one trial per task on a backend
(:mod:`train.backend`: one after another here, or Ray tasks on a cluster).

A sweep file (JSON)::

    {"format": "aerial-recovery-sweep", "version": 1,
     "train": {"algo": "ppo", "scenario": "hover-terminal", "timesteps": 200000,
               "envs": 2, "eval_episodes": 10, "overrides": {"camera": false}},
     "config": null,
     "seeds": [0, 1],
     "grid": {"hyperparameters.learning_rate": [1e-4, 3e-4]},
     "cpus_per_trial": 2}

``train``: the settings of ``aerial-recovery train`` (:class:`train.training.TrainSettings`
for ppo/sac, :class:`train.imitate.ImitationSettings` for bc/dagger), except ``seed``, ``out``,
``config`` and ``resume``, which the sweep sets. ``config``: the agent configuration the
trials start from (default: the shipped one for the algorithm and observation). A parameter
is a dotted path into that configuration (``hyperparameters.learning_rate``,
``policy.net_arch``, ``imitation.phase_weights``). Instead of ``grid`` (every combination,
in the file's order), ``random`` draws ``trials`` points from a seeded generator::

    "random": {"trials": 8, "seed": 0,
               "space": {"hyperparameters.learning_rate": {"log_uniform": [1e-5, 1e-3]},
                         "policy.net_arch": {"choice": [[64, 64], [256, 256]]},
                         "hyperparameters.n_epochs": {"int": [3, 10]},
                         "hyperparameters.clip_range": {"uniform": [0.1, 0.3]}}}

Every point is trained once per seed. Output folder::

    sweep.json                  the sweep file and its trials (checked on --resume)
    trials/<NNN>-s<seed>/       a trial's usual run folder, plus config.json and trial.json
    trials.csv, trials.md       the trials ranked by final evaluation success

``--resume`` skips the finished trials and continues an interrupted PPO/SAC trial from its
latest checkpoint (an interrupted BC/DAgger trial starts again).
"""

from __future__ import annotations

import copy
import csv
import itertools
import json
import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

SWEEP_FORMAT = "aerial-recovery-sweep"
SWEEP_VERSION = 1
SWEEP_KEYS = {"format", "version", "train", "config", "seeds", "grid", "random",
              "cpus_per_trial"}
SPACES = ("uniform", "log_uniform", "int", "choice")
_SET_BY_SWEEP = {"seed", "out", "config", "resume", "progress"}


@dataclass(frozen=True)
class Trial:
    name: str
    index: int
    """The point's index (trials of one point on several seeds share it)."""
    seed: int
    params: dict[str, Any]


def _settings_class(algo: str) -> Any:
    if algo in ("bc", "dagger"):
        from .imitate import ImitationSettings

        return ImitationSettings
    from .training import TrainSettings

    return TrainSettings


def load_sweep(path: str | Path) -> dict[str, Any]:
    """Read and check a sweep file (clear errors naming the key and what it allows)."""
    from agents.factory import read_json

    return check_sweep(read_json(path, "sweep file"), str(path))


def check_sweep(spec: Any, where: str = "sweep") -> dict[str, Any]:
    from agents.factory import ALGORITHMS

    if not isinstance(spec, dict) or spec.get("format") != SWEEP_FORMAT:
        raise ValueError(f"{where}: not a sweep file (format must be {SWEEP_FORMAT!r})")
    if spec.get("version") != SWEEP_VERSION:
        raise ValueError(f"{where}: sweep version {spec.get('version')!r} is not supported; "
                         f"this release reads version {SWEEP_VERSION}")
    unknown = sorted(set(spec) - SWEEP_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: "
                         f"{', '.join(sorted(SWEEP_KEYS))}")
    tr = spec.get("train")
    if not isinstance(tr, dict):
        raise ValueError(f"{where}: 'train' must be an object of training settings")
    algos = (*ALGORITHMS, "bc", "dagger")
    if tr.get("algo") not in algos:
        raise ValueError(f"{where}: train.algo must be one of {', '.join(algos)}, "
                         f"got {tr.get('algo')!r}")
    allowed = {f.name for f in fields(_settings_class(tr["algo"]))} - _SET_BY_SWEEP
    bad = sorted(set(tr) - allowed)
    if bad:
        raise ValueError(f"{where}: train: unknown or sweep-set setting(s) {', '.join(bad)}; "
                         f"allowed for {tr['algo']}: {', '.join(sorted(allowed))}")
    seeds = spec.get("seeds", [0])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and s >= 0 for s in seeds)
            or len(set(seeds)) != len(seeds)):
        raise ValueError(f"{where}: seeds must be a non-empty list of distinct integers >= 0, "
                         f"got {seeds!r}")
    if "grid" in spec and "random" in spec:
        raise ValueError(f"{where}: give 'grid' or 'random', not both")
    grid = spec.get("grid", {})
    if not isinstance(grid, dict) or not all(isinstance(v, list) and v for v in grid.values()):
        raise ValueError(f"{where}: grid must map parameters to non-empty lists of values")
    if "random" in spec:
        _check_random(spec["random"], where)
    cpus = spec.get("cpus_per_trial", 1)
    if not isinstance(cpus, (int, float)) or not 0 < cpus <= 256:
        raise ValueError(f"{where}: cpus_per_trial must lie in (0, 256], got {cpus!r}")
    return spec


def _check_random(rnd: Any, where: str) -> None:
    if not isinstance(rnd, dict) or set(rnd) - {"trials", "seed", "space"}:
        raise ValueError(f"{where}: random takes trials, seed and space")
    if not isinstance(rnd.get("trials"), int) or not 1 <= rnd["trials"] <= 10_000:
        raise ValueError(f"{where}: random.trials must be an integer in [1, 10000], "
                         f"got {rnd.get('trials')!r}")
    space = rnd.get("space")
    if not isinstance(space, dict) or not space:
        raise ValueError(f"{where}: random.space must map parameters to distributions")
    for key, dist in space.items():
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in SPACES:
            raise ValueError(f"{where}: random.space.{key} must be one of "
                             f"{{{', '.join(f'{s!r}: ...' for s in SPACES)}}}, got {dist!r}")
        kind, arg = next(iter(dist.items()))
        if kind == "choice":
            if not isinstance(arg, list) or not arg:
                raise ValueError(f"{where}: random.space.{key}.choice must be a non-empty list")
        elif (not isinstance(arg, list) or len(arg) != 2
              or not all(isinstance(a, (int, float)) for a in arg) or arg[0] > arg[1]
              or (kind == "log_uniform" and arg[0] <= 0)):
            raise ValueError(f"{where}: random.space.{key}.{kind} must be [low, high] with "
                             f"low <= high{' and low > 0' if kind == 'log_uniform' else ''}, "
                             f"got {arg!r}")


def points(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The parameter points of a (checked) sweep, in order."""
    if "random" in spec:
        rnd = spec["random"]
        rng = np.random.default_rng(rnd.get("seed", 0))
        out = []
        for _ in range(rnd["trials"]):
            p: dict[str, Any] = {}
            for key, dist in rnd["space"].items():
                kind, arg = next(iter(dist.items()))
                if kind == "choice":
                    p[key] = copy.deepcopy(arg[int(rng.integers(len(arg)))])
                elif kind == "int":
                    p[key] = int(rng.integers(int(arg[0]), int(arg[1]) + 1))
                elif kind == "uniform":
                    p[key] = float(rng.uniform(arg[0], arg[1]))
                else:
                    p[key] = float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))
            out.append(p)
        return out
    grid = spec.get("grid", {})
    keys = list(grid)
    return [dict(zip(keys, values)) for values in itertools.product(*grid.values())]


def trials(spec: dict[str, Any]) -> list[Trial]:
    return [Trial(f"{i:03d}-s{seed}", i, seed, p)
            for i, p in enumerate(points(spec)) for seed in spec.get("seeds", [0])]


def trial_config(spec: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    """The agent configuration of a trial: the sweep's base with ``params`` set, checked."""
    from agents.factory import CONFIG_DIR, check_config, default_config_path, load_config

    algo, observation = spec["train"]["algo"], spec["train"].get("observation", "state")
    if spec.get("config"):
        base = Path(spec["config"])
    elif algo in ("bc", "dagger"):
        base = CONFIG_DIR / f"imitation-{observation}.json"
    else:
        base = default_config_path(algo, observation)
    cfg = copy.deepcopy(load_config(base))
    for key, value in params.items():
        node = cfg
        parts = key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part, {}), dict):
                raise ValueError(f"sweep parameter {key!r}: {part!r} is not a section")
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return check_config(cfg, f"sweep trial config ({', '.join(params) or 'base'})")


def run_trial(args: tuple[dict[str, Any], Trial, str, bool]) -> dict[str, Any]:
    """Train one trial into its folder (a task of :class:`~train.backend.Backend`); returns
    its row of the summary table."""
    spec, trial, folder, resume = args
    out = Path(folder)
    row = {"trial": trial.name, "point": trial.index, "seed": trial.seed,
           "params": json.dumps(trial.params, sort_keys=True)}
    done = _finished(out)
    if resume and done is not None:
        return {**row, **done, "status": "done before"}
    out.mkdir(parents=True, exist_ok=True)
    cfg = trial_config(spec, trial.params)
    (out / "config.json").write_text(json.dumps(cfg, indent=2))
    (out / "trial.json").write_text(json.dumps({"name": trial.name, "seed": trial.seed,
                                                "params": trial.params}, indent=2))
    algo = spec["train"]["algo"]
    kwargs = _settings(spec, trial.seed, str(out), str(out / "config.json"))
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    if algo in ("bc", "dagger"):
        from .imitate import imitate as run
    else:
        from .training import train as run

        ckpts = sorted((out / "checkpoints").glob("model_*.zip"),
                       key=lambda p: int(p.stem.split("_")[1]))
        if resume and ckpts:
            kwargs.resume = str(ckpts[-1])
    run(kwargs)
    done = _finished(out)
    if done is None:
        raise RuntimeError(f"trial {trial.name} ended without a final evaluation")
    return {**row, **done, "status": "trained"}


def _settings(spec: dict[str, Any], seed: int, out: str, config: str | None) -> Any:
    """A trial's training settings (:class:`~train.training.TrainSettings` or
    :class:`~train.imitate.ImitationSettings`)."""
    tr = spec["train"]
    return _settings_class(tr["algo"])(**{**tr, "seed": seed, "out": out, "config": config,
                                          "progress": False})


def _finished(out: Path) -> dict[str, Any] | None:
    """The final evaluation of a finished trial folder (None: not finished)."""
    try:
        meta = json.loads((out / "agent.json").read_text())
        ev = meta["record"]["final_evaluation"]
        wall = float(meta["record"].get("wall_time_s", math.nan))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return {"success_rate": float(ev["success_rate"]),
            "mean_reward": float(ev.get("mean_reward", math.nan)),
            "landing_error_m": float(ev.get("landing_error_m", math.nan)),
            "wall_time_s": wall}


COLUMNS = ("rank", "trial", "seed", "params", "success_rate", "mean_reward",
           "landing_error_m", "wall_time_s", "status")


def rank(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows ranked by final success, then mean reward (higher first), then trial name."""
    def key(r: dict[str, Any]) -> tuple:
        reward = r["mean_reward"] if not math.isnan(r["mean_reward"]) else -math.inf
        return (-r["success_rate"], -reward, r["trial"])
    return [{"rank": i + 1, **r} for i, r in enumerate(sorted(rows, key=key))]


def format_trials(rows: list[dict[str, Any]]) -> str:
    head = "| rank | trial | params | success | mean reward | landing error (m) | wall (s) |"
    lines = [head, "|" + "---|" * 7]
    for r in rows:
        lines.append(f"| {r['rank']} | {r['trial']} | `{r['params']}` | "
                     f"{r['success_rate']:.0%} | {r['mean_reward']:.1f} | "
                     f"{r['landing_error_m']:.3f} | {r['wall_time_s']:.0f} |")
    return "\n".join(lines)


def sweep(path: str | Path, out: str | Path, backend: Any, resume: bool = False,
          say: Any = None) -> list[dict[str, Any]]:
    """Run (or resume) the sweep of file ``path`` into ``out`` on ``backend`` (entered);
    returns the ranked rows (also in ``trials.csv`` and ``trials.md``)."""
    say = say or (lambda msg: print(msg, file=sys.stderr))
    spec = load_sweep(path)
    todo = trials(spec)
    for t in todo:  # every trial's configuration is checked before any training
        trial_config(spec, t.params)
    _settings(spec, 0, str(out), None).check()
    from aerial_recovery_env import make_scenario

    for name in spec["train"].get("scenario", "hover-terminal").split(","):
        make_scenario(name.strip(), **spec["train"].get("overrides", {}))
    out = Path(out)
    record = {"sweep": spec, "trials": [{"name": t.name, "seed": t.seed, "params": t.params}
                                        for t in todo]}
    head = out / "sweep.json"
    if head.exists():
        if not resume:
            raise ValueError(f"{out} already holds a sweep; pass --resume to continue it or "
                             "choose another --out")
        if json.loads(head.read_text()) != json.loads(json.dumps(record)):
            raise ValueError(f"--resume: {head} is a different sweep from {path}")
    out.mkdir(parents=True, exist_ok=True)
    head.write_text(json.dumps(record, indent=2))
    say(f"sweep: {len(todo)} trial(s) on {backend.name}")
    cpus = float(spec.get("cpus_per_trial", 1))
    rows = backend.map(run_trial, [(spec, t, str(out / "trials" / t.name), resume)
                                   for t in todo],
                       progress=lambda r: say(f"trial {r['trial']}: {r['status']}, success "
                                              f"{r['success_rate']:.0%}"),
                       describe=lambda a: f"trial {a[1].name}", cpus=cpus)
    ranked = rank(rows)
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(COLUMNS))
        w.writeheader()
        for r in ranked:
            w.writerow({k: r[k] for k in COLUMNS})
    (out / "trials.md").write_text(format_trials(ranked) + "\n")
    return ranked
