"""``aerial-recovery train --algo bc|dagger``: a student cloned from the reference pipeline.

``bc`` records ``demos`` reference episodes and regresses the student on them; ``dagger``
then runs ``rounds`` rounds in which the student flies ``round_episodes`` episodes (the
reference taking each decision with probability ``beta * beta_decay ** (round - 1)``), the
reference in its labelling mode labels every state visited, the rows join the data set and
the student is trained further on all of it (:mod:`agents.imitation`). The settings come from
the configuration's ``imitation`` section (``agents/configs/imitation-{observation}.json``)
and the command line.

Several scenarios (``--scenario hover,circling``) share the episodes in turn. Seeds:
demonstration ``k`` flies seed ``DEMO_SEED + 100000 * seed + k`` and the rounds continue the
count, so no training episode meets the README's seeds (2000-2099) or the evaluations'
(``EVAL_SEED ..``).

Output folder (``--out DIR``)::

    agent.json                     configuration, adapter, settings and the training record
    demonstrations.npz / .json     every labelled row, with each episode's seed and round
    checkpoints/round_<r>.zip (+ .vecnormalize.pkl)
    best_model.zip / final_model.zip (+ .vecnormalize.pkl)
    evaluations.csv, learning_curve.png   success after each round
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aerial_recovery_env import SCENARIOS, make_scenario
from agents.adapter import AdapterConfig
from agents.checkpoint import AGENT_FILE, versions
from agents.factory import CONFIG_DIR, imitation_settings, load_config, make_model
from baselines.mission import PHASES

from .evaluate import PolicySpec, evaluate
from .training import EVAL_SEED

DEMO_SEED = 500_000
IMITATION_ALGOS = ("bc", "dagger")
RECORDING = ("labeller", "demo_noise", "label_landed")
"""The ``imitation`` settings that shape the demonstrations' rows (``--demos-from`` checks
them; the others, e.g. the epochs, apply to the learning)."""


@dataclass
class ImitationSettings:
    algo: str = "dagger"
    scenario: str = "hover"
    """A scenario, or several separated by commas."""
    observation: str = "state"
    seed: int = 0
    out: str = "runs/imitate"
    config: str | None = None
    demos: int | None = None
    demos_from: str | list[str] | None = None
    """Saved ``demonstrations.npz`` sets (one path, or a list pooled in order) whose
    demonstrations (round 0's rows) replace the recording: each set's scenario,
    observation, overrides, adapter and recording settings (:data:`RECORDING`) must be this
    run's, and no episode (scenario and seed) may be in two of them."""
    rounds: int | None = None
    """None: the configuration's (``bc``: always 0)."""
    ensemble: int = 1
    """``bc``: students fitted on the demonstrations (seeds ``seed``, ``seed + 1``, ...),
    merged into one policy that flies their mean command (:mod:`agents.ensemble`)."""
    jobs: int = 1
    eval_episodes: int = 10
    """Per scenario, after the demonstrations and after every round."""
    overrides: dict[str, Any] = field(default_factory=dict)
    progress: bool = True

    @property
    def scenarios(self) -> list[str]:
        return [s.strip() for s in self.scenario.split(",") if s.strip()]

    def check(self) -> None:
        if self.algo not in IMITATION_ALGOS:
            raise ValueError(f"imitation algo must be bc or dagger, got {self.algo!r}")
        if not self.scenarios:
            raise ValueError("--scenario names no scenario")
        for name in self.scenarios:
            if name not in SCENARIOS:
                raise ValueError(f"unknown scenario {name!r}; choose one of "
                                 f"{', '.join(SCENARIOS)}")
            make_scenario(name, **self.overrides)
        if self.observation not in ("state", "vision"):
            raise ValueError(f"--observation must be state or vision, got "
                             f"{self.observation!r}")
        for name, lo in (("demos", 1), ("rounds", 0)):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int) or v < lo):
                raise ValueError(f"--{name} must be an integer >= {lo}, got {v!r}")
        from agents.ensemble import MAX_MEMBERS

        if isinstance(self.ensemble, bool) or not isinstance(self.ensemble, int) \
                or not 1 <= self.ensemble <= MAX_MEMBERS:
            raise ValueError(f"--ensemble must be an integer in [1, {MAX_MEMBERS}], got "
                             f"{self.ensemble!r}")
        if self.ensemble > 1 and (self.algo != "bc" or self.observation != "state"):
            raise ValueError("--ensemble applies to --algo bc with state observations")
        if self.demos_from is not None and self.demos is not None:
            raise ValueError("--demos and --demos-from: give one (the saved set fixes how "
                             "many demonstrations there are)")
        for name in ("jobs", "eval_episodes"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= 1, "
                                 f"got {v!r}")


class _Run:
    def __init__(self, s: ImitationSettings) -> None:
        import gymnasium as gym
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize, VecTransposeImage

        from agents.adapter import AgentEnv

        self.s = s
        self.out = Path(s.out)
        (self.out / "checkpoints").mkdir(parents=True, exist_ok=True)
        self.cfg = load_config(s.config or CONFIG_DIR / f"imitation-{s.observation}.json")
        if self.cfg["algo"] != "ppo" or self.cfg["observation"] != s.observation:
            raise ValueError(f"an imitation config must be for ppo/{s.observation} (the "
                             f"student's policy class), not {self.cfg['algo']}/"
                             f"{self.cfg['observation']}")
        self.im = imitation_settings(self.cfg)
        if s.demos is not None:
            self.im["demos"] = s.demos
        if s.algo == "bc":
            self.im["rounds"] = 0
        elif s.rounds is not None:
            self.im["rounds"] = s.rounds
        self.adapter = AdapterConfig.from_dict(self.cfg.get("adapter", {}))
        if self.adapter.residual:
            raise ValueError("an imitation student acts alone: adapter.residual must be false")
        self.overrides = {**self.cfg.get("train_overrides", {}), **s.overrides}
        first = s.scenarios[0]

        def make() -> gym.Env:
            return AgentEnv(gym.make("AerialRecovery-v0", scenario=first,
                                     observation=s.observation, **self.overrides),
                            self.adapter)

        norm = self.cfg.get("normalize", {})
        vision = s.observation == "vision"
        venv = VecTransposeImage(DummyVecEnv([make])) if vision else DummyVecEnv([make])
        self.venv = VecNormalize(venv, norm_obs=True,
                                 norm_reward=bool(norm.get("reward", True)),
                                 clip_obs=float(norm.get("clip", 10.0)),
                                 gamma=float(self.cfg["hyperparameters"].get("gamma", 0.99)),
                                 norm_obs_keys=["state"] if vision else None)
        self.obs_rms = self.venv.obs_rms["state"] if vision else self.venv.obs_rms
        self.model = make_model(self.cfg, self.venv, s.seed, "cpu")
        self.next_seed = DEMO_SEED + 100_000 * s.seed
        self.record: dict[str, Any] = {"rounds": [], "wall_time_s": 0.0,
                                       "imitation": dict(self.im)}
        self.t0 = time.perf_counter()
        self.best: tuple[float, int] = (-1.0, -1)

    def jobs_for(self, episodes: int, beta: float, student: str | None, rnd: int) -> list:
        from agents.imitation import CollectJob

        seeds = list(range(self.next_seed, self.next_seed + episodes))
        self.next_seed += episodes
        names = self.s.scenarios
        by_scenario = {n: [sd for k, sd in enumerate(seeds) if k % len(names) == i]
                       for i, n in enumerate(names)}
        jobs = []
        for name, ss in by_scenario.items():
            # one job per seed: the pool keeps both cores busy, the order stays fixed
            jobs += [CollectJob(name, self.s.observation, self.overrides,
                                self.adapter.to_dict(), (sd,), beta, student,
                                rng_seed=1000 * self.s.seed + rnd,
                                labeller=(self.im["labeller"] if student is None else
                                          {**self.im["labeller"],
                                           **self.im["round_labeller"]}),
                                noise=self.im["demo_noise"] if student is None else 0.0,
                                label_landed=self.im["label_landed"])
                     for sd in ss]
        return jobs

    def fit_students(self, mean: Any, std: Any, data: Any, rnd: int) -> list[float]:
        """Fit the student; with ``ensemble`` K > 1, K students (member k a new one, seeded
        as a run with ``--seed`` + k would be, saved as ``checkpoints/member_<k>.zip``)
        merged into the run's model (:mod:`agents.ensemble`). Returns the epochs' losses
        (an ensemble: the mean of the members' last)."""
        from agents.imitation import fit

        im, k_all = self.im, self.s.ensemble
        finals, members = [], []
        for member in range(k_all):
            seed = self.s.seed + member
            model = self.model if member == 0 else make_model(self.cfg, self.venv, seed, "cpu")
            losses = fit(model.policy, mean, std, data,
                         im["epochs"] if rnd == 0 else im["round_epochs"], im["batch_size"],
                         im["learning_rate"], seed=1000 * seed + rnd,
                         clip=float(self.venv.clip_obs), phase_weights=im["phase_weights"])
            if k_all == 1:
                return losses
            path = self.out / "checkpoints" / f"member_{member}.zip"
            model.save(str(path))
            self.venv.save(str(path.with_name(f"{path.stem}.vecnormalize.pkl")))
            members.append(model.policy.state_dict())
            finals.append(losses[-1])
        from agents.ensemble import merge_weights

        self.cfg = {**self.cfg, "policy": {**self.cfg.get("policy", {}), "ensemble": k_all}}
        self.model = make_model(self.cfg, self.venv, self.s.seed, "cpu")
        self.model.policy.load_state_dict(merge_weights(members,
                                                        self.model.policy.state_dict()))
        return [float(np.mean(finals))]

    def saved_demonstrations(self, paths: str | list[str]) -> Any:
        """The demonstrations of saved sets, pooled in the order given, each checked by
        :meth:`saved_set`; an episode (scenario and seed) in two sets is refused, since it
        would be learnt twice."""
        pooled, seen = None, {}
        for path in [paths] if isinstance(paths, str) else list(paths):
            part = self.saved_set(path)
            for e in part.episodes:
                key = (e.get("scenario"), e.get("seed"))
                if key in seen:
                    raise ValueError(f"--demos-from {path}: its {key[0]} episode on seed "
                                     f"{key[1]} is also in {seen[key]}: pool sets recorded "
                                     f"with different --seed")
                seen[key] = path
            if pooled is None:
                pooled = part
            else:
                pooled.extend(part)
        if pooled is None:
            raise ValueError("--demos-from: give at least one demonstration set")
        return pooled

    def saved_set(self, path: str) -> Any:
        """The demonstrations of a saved set (:meth:`agents.imitation.Demonstrations.load`),
        checked to be this run's: the rows' features are the adapter's, so a set recorded
        for another adapter, scenario, observation or overrides is refused."""
        from agents.imitation import Demonstrations

        data = Demonstrations.load(path)
        recorded = data.meta.get("imitation", {})
        mine = {"scenarios": (self.s.scenarios, data.meta.get("scenarios")),
                "observation": (self.s.observation, data.meta.get("observation")),
                "overrides": (self.overrides, data.meta.get("overrides")),
                "adapter": (self.adapter.to_dict(), data.meta.get("adapter")),
                **{f"imitation.{k}": (self.im[k], recorded.get(k)) for k in RECORDING}}
        for key, (want, got) in mine.items():
            if json.loads(json.dumps(got)) != json.loads(json.dumps(want)):
                raise ValueError(f"--demos-from {path}: its {key} ({got!r}) is not this "
                                 f"run's ({want!r})")
        return data.demonstrations_only()

    def save(self, path: Path) -> None:
        self.model.save(str(path))
        self.venv.save(str(path.with_name(f"{path.stem}.vecnormalize.pkl")))
        (self.out / AGENT_FILE).write_text(json.dumps(self.meta(), indent=2))

    def meta(self) -> dict[str, Any]:
        self.record["wall_time_s"] = time.perf_counter() - self.t0
        return {"config": self.cfg, "adapter": self.adapter.to_dict(),
                "settings": {**asdict(self.s), "residual": False}, "command": sys.argv,
                "record": self.record, "versions": versions()}

    def evaluate(self, path: Path, rnd: int, rows: int, beta: float, loss: float,
                 collected: dict[str, float]) -> dict[str, Any]:
        results = []
        per: dict[str, float] = {}
        for name in self.s.scenarios:
            res = evaluate(PolicySpec.parse(str(path)), name, self.s.observation,
                           self.s.eval_episodes, EVAL_SEED, self.overrides, self.s.jobs)
            per[name] = sum(r.success for r in res) / len(res)
            results += res
        ok = [r for r in results if r.success]

        def med(xs: list[float]) -> float:
            return float(np.median(xs)) if xs else math.nan

        row = {"timesteps": rows, "wall_time_s": time.perf_counter() - self.t0,
               "stage": rnd, "scenario": self.s.scenario, "beta": beta,
               "success_rate": len(ok) / len(results),
               "mean_reward": float(np.mean([r.reward for r in results])),
               "landing_error_m": med([r.landing_error_m for r in ok]),
               "touchdown_speed_mps": med([r.touchdown_speed_mps for r in ok]),
               "train_loss": loss,
               "collected_success": collected.get("success", math.nan),
               "by_scenario": ";".join(f"{k}={v:.2f}" for k, v in per.items()),
               "outcomes": ";".join(sorted({r.outcome for r in results}))}
        path_csv = self.out / "evaluations.csv"
        new = not path_csv.is_file()
        with open(path_csv, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)
        self.record["rounds"].append(row)
        return row


def imitate(s: ImitationSettings, log: Any = None) -> dict[str, Any]:
    """Run behaviour cloning (and DAgger rounds); returns the training record."""
    from agents.imitation import collect

    s.check()
    say = log or (lambda msg: print(msg, file=sys.stderr) if s.progress else None)
    run = _Run(s)
    im = run.im
    (run.out / "evaluations.csv").unlink(missing_ok=True)
    if s.demos_from is None:
        data = collect(run.jobs_for(im["demos"], 1.0, None, 0), s.jobs)
    else:
        data = run.saved_demonstrations(s.demos_from)
        im["demos"] = run.record["imitation"]["demos"] = len(data.episodes)
        run.next_seed += len(data.episodes)  # the rounds' seeds continue as if recorded
    success = np.mean([e["success"] for e in data.episodes])
    if im["demo_success_only"]:
        data = data.successful()
        if not len(data):
            raise RuntimeError(f"imitation.demo_success_only: the expert landed none of the "
                               f"{im['demos']} demonstrations, so none is left to learn from")
    say(f"demonstrations: {im['demos']} episodes, reference success {success:.2f}, "
        f"{len(data.episodes)} kept, {len(data)} rows; rows by phase: "
        + ", ".join(f"{p} {int(np.sum(data.phase == i))}" for i, p in enumerate(PHASES)))
    mean = data.obs.mean(axis=0).astype(np.float64)
    std = data.obs.std(axis=0).astype(np.float64) + 1e-3
    # the student's normalisation is fixed from the demonstrations (and saved with it)
    run.obs_rms.mean, run.obs_rms.var = mean, std**2 - 1e-8
    run.obs_rms.count = float(len(data))
    path = run.out / "checkpoints" / "round_0.zip"
    for rnd in range(im["rounds"] + 1):
        beta = 1.0 if rnd == 0 else im["beta"] * im["beta_decay"] ** (rnd - 1)
        collected: dict[str, float] = {}
        if rnd > 0:
            new = collect(run.jobs_for(im["round_episodes"], beta, str(path), rnd), s.jobs)
            collected = {"success": float(np.mean([e["success"] for e in new.episodes]))}
            for e in new.episodes:
                e["round"] = rnd
            data.extend(new)
        losses = run.fit_students(mean, std, data, rnd)
        path = run.out / "checkpoints" / f"round_{rnd}.zip"
        run.save(path)
        row = run.evaluate(path, rnd, len(data), beta, losses[-1] if losses else math.nan,
                           collected)
        say(f"round {rnd}: beta {beta:.3f}, {len(data)} rows, loss {row['train_loss']:.4f}, "
            f"success {row['success_rate']:.2f} ({row['by_scenario']})")
        if (row["success_rate"], rnd) > run.best:
            run.best = (row["success_rate"], rnd)
            _copy_checkpoint(path, run.out / "best_model.zip")
            run.record["best"] = {"round": rnd, "success_rate": row["success_rate"]}
    _copy_checkpoint(path, run.out / "final_model.zip")
    data.meta = {"scenarios": s.scenarios, "observation": s.observation,
                 "overrides": run.overrides, "adapter": run.adapter.to_dict(),
                 "seed": s.seed, "imitation": im}
    data.save(run.out / "demonstrations.npz")
    run.record["rows"] = len(data)
    run.record["final_evaluation"] = run.record["rounds"][-1]
    (run.out / AGENT_FILE).write_text(json.dumps(run.meta(), indent=2))
    run.venv.close()
    from .plots import plot_learning_curve

    plot_learning_curve(run.out / "evaluations.csv", run.out / "learning_curve.png",
                        f"{s.algo} {s.observation} on {s.scenario}",
                        xlabel="labelled decisions (demonstrations, then each round's)")
    return run.record


def _copy_checkpoint(src: Path, dst: Path) -> None:
    shutil.copyfile(src, dst)
    shutil.copyfile(src.with_name(f"{src.stem}.vecnormalize.pkl"),
                    dst.with_name(f"{dst.stem}.vecnormalize.pkl"))
