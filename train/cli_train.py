"""``aerial-recovery train``: PPO and SAC (:mod:`train.training`), behaviour cloning and
DAgger (:mod:`train.imitate`); ``aerial-recovery sweep``: many training runs
(:mod:`train.sweep`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from agents.factory import ALGORITHMS

from .cliutil import CLIError, parse_overrides
from .handover import HANDOVER_PHASES


def _cmd_imitate(args: argparse.Namespace) -> int:
    from .imitate import ImitationSettings, imitate

    for flag, given in (("--residual", args.residual), ("--resume", args.resume),
                        ("--curriculum", args.curriculum)):
        if given:
            raise CLIError(f"{flag} does not apply to --algo {args.algo}")
    settings = ImitationSettings(
        algo=args.algo, scenario=args.scenario, observation=args.observation, seed=args.seed,
        out=args.out, config=args.config, demos=args.demos, rounds=args.rounds,
        demos_from=args.demos_from, ensemble=args.ensemble, jobs=args.jobs,
        eval_episodes=args.eval_episodes, progress=not args.quiet,
        overrides=parse_overrides(args.set))
    return _run_training(imitate, settings, args.out, lambda r, ev: (
        f"{args.algo}: {r['rows']} labelled decisions in {r['wall_time_s']:.0f} s; final "
        f"evaluation (round {ev['stage']}): success {ev['success_rate']:.0%} "
        f"({ev['by_scenario']})"))


def _run_training(run: Any, settings: Any, out: str, line: Any) -> int:
    """Run ``run(settings)``, print ``line(record, final evaluation)`` and the outputs."""
    try:
        record = run(settings)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(line(record, record["final_evaluation"]))
    print(f"wrote {Path(out) / 'best_model.zip'}, {Path(out) / 'final_model.zip'} "
          f"and {Path(out) / 'evaluations.csv'}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise CLIError("training needs the rl extra: pip install '.[rl]'") from None
    if args.algo in ("bc", "dagger"):
        return _cmd_imitate(args)
    if args.demos is not None or args.rounds is not None or args.demos_from is not None \
            or args.ensemble != 1:
        raise CLIError("--demos, --demos-from, --ensemble and --rounds apply to --algo bc "
                       "or dagger")
    from .training import TrainSettings, train

    settings = TrainSettings(
        algo=args.algo, scenario=args.scenario, observation=args.observation,
        residual=args.residual, timesteps=args.timesteps, envs=args.envs, vector=args.vector,
        workers=args.workers, seed=args.seed,
        out=args.out, config=args.config, resume=args.resume, curriculum=args.curriculum,
        curriculum_threshold=args.curriculum_threshold, eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes, checkpoint_freq=args.checkpoint_freq,
        device=args.device, progress=not args.quiet, overrides=parse_overrides(args.set),
        init_from=args.init_from, critic_warmup=args.critic_warmup, init_std=args.init_std,
        student_coef=args.student_coef, jump_start=args.jump_start,
        privileged_critic=args.privileged_critic,
        jump_start_steps=args.jump_start_steps, jump_start_phase=args.jump_start_phase)
    return _run_training(train, settings, args.out, lambda r, ev: (
        f"trained {r['timesteps']} steps in {r['wall_time_s']:.0f} s; final evaluation on "
        f"{ev['scenario']} (stage {ev['stage']}): success {ev['success_rate']:.0%}, mean "
        f"reward {ev['mean_reward']:.1f}"))


def add_train_parser(sub: Any) -> None:
    tr = sub.add_parser("train", help="train a PPO or SAC agent, or clone the reference "
                        "(bc, dagger)")
    tr.add_argument("--algo", required=True, choices=(*ALGORITHMS, "bc", "dagger"))
    tr.add_argument("--scenario", default="hover-terminal")
    tr.add_argument("--observation", default="state", choices=("state", "vision"))
    tr.add_argument("--residual", action="store_true",
                    help="learn a bounded correction on top of the reference pipeline")
    tr.add_argument("--timesteps", type=int, default=1_000_000,
                    help="agent decisions in total (a resumed run counts from its checkpoint)")
    tr.add_argument("--envs", type=int, default=4, help="environments")
    tr.add_argument("--vector", default="subproc", choices=("subproc", "batched"),
                    help="subproc: one process per environment; batched: all in this process "
                         "(or in --workers processes)")
    tr.add_argument("--workers", type=int, default=1,
                    help="--vector batched: processes the environments are split over "
                         "(1: this one; use the machine's cores)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", default="runs/train")
    tr.add_argument("--config", default=None, help="agent config file (default: the shipped "
                    "agents/configs/ALGO-OBSERVATION.json)")
    tr.add_argument("--resume", default=None, metavar="CKPT.zip")
    tr.add_argument("--init-from", default=None, metavar="CKPT.zip",
                    help="ppo: start from a cloned student's weights (train.finetune)")
    tr.add_argument("--critic-warmup", type=int, default=0,
                    help="ppo --init-from: timesteps in which only the critic learns")
    tr.add_argument("--init-std", type=float, default=None,
                    help="ppo --init-from: the actor's starting action noise, in (0, 1] of "
                         "the action range (default: the student's)")
    tr.add_argument("--student-coef", type=float, default=0.0,
                    help="ppo --init-from: weight of the pull towards the student after each "
                         "update, in [0, 1000]")
    tr.add_argument("--privileged-critic", action="store_true",
                    help="ppo, state: the critic also reads the true state, the actor does "
                         "not (asymmetric actor-critic, agents.asymmetric)")
    tr.add_argument("--jump-start", type=float, default=0.0, metavar="SECONDS",
                    help="the reference flies up to this much of each training episode "
                         "before the agent takes over, annealed to 0 (train.jumpstart)")
    tr.add_argument("--jump-start-steps", type=int, default=None,
                    help="timesteps over which the jump-start falls to 0 (default: half of "
                         "--timesteps)")
    tr.add_argument("--jump-start-phase", default=None, choices=HANDOVER_PHASES, metavar="PHASE",
                    help="the jump-start counts from the reference's first entry into this "
                         f"phase ({', '.join(HANDOVER_PHASES)}; land: train on touchdowns)")
    tr.add_argument("--curriculum", action="store_true")
    tr.add_argument("--curriculum-threshold", type=float, default=0.8)
    tr.add_argument("--eval-freq", type=int, default=50_000)
    tr.add_argument("--eval-episodes", type=int, default=20)
    tr.add_argument("--checkpoint-freq", type=int, default=200_000)
    tr.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.add_argument("--demos", type=int, default=None,
                    help="bc/dagger: reference episodes recorded (default: the config's)")
    tr.add_argument("--demos-from", default=None, nargs="+", metavar="DEMOS.npz",
                    help="bc/dagger: learn from saved runs' demonstrations (one or more "
                         "sets, pooled) instead of recording them (the same scenario, "
                         "overrides and adapter)")
    tr.add_argument("--ensemble", type=int, default=1, metavar="K",
                    help="bc: K students fitted on the demonstrations, flown as their mean "
                         "command (agents.ensemble)")
    tr.add_argument("--rounds", type=int, default=None,
                    help="dagger: rounds of student flights (default: the config's)")
    tr.add_argument("--jobs", type=int, default=1,
                    help="bc/dagger: worker processes for the episodes")
    tr.set_defaults(func=cmd_train)


def cmd_sweep(args: argparse.Namespace) -> int:
    from .backend import Backend
    from .sweep import sweep

    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise CLIError("sweep needs the rl extra: pip install '.[rl]'") from None
    try:
        with Backend(args.backend, 1, args.address) as backend:
            rows = sweep(args.file, args.out, backend, resume=args.resume)
    except ValueError as e:
        raise CLIError(str(e)) from None
    from .sweep import format_trials

    print(format_trials(rows))
    print(f"wrote {Path(args.out) / 'trials.md'} and {Path(args.out) / 'trials.csv'}")
    return 0


def add_sweep_parser(sub: Any) -> None:
    from .backend import BACKENDS

    sw = sub.add_parser("sweep", help="training runs over seeds and hyperparameters, from a "
                        "sweep file (train.sweep)")
    sw.add_argument("file", help="the sweep file (JSON; see train/sweep.py or sweeps/)")
    sw.add_argument("--out", default="runs/sweep")
    sw.add_argument("--backend", default="local", choices=BACKENDS,
                    help="local: the trials one after another here; ray: Ray tasks")
    sw.add_argument("--address", default=None,
                    help="--backend ray: an existing cluster's address (default: start one)")
    sw.add_argument("--resume", action="store_true",
                    help="skip finished trials, continue interrupted ones")
    sw.set_defaults(func=cmd_sweep)
