"""``aerial-recovery``: the command line.

    aerial-recovery demo [--scenario circling] [--seed 0] [--out runs/demo]
    aerial-recovery evaluate --policy reference|random|hover|PATH.zip [--controller se3_drag]
        [--scenario NAME] [--observation state|vision] [--episodes N] [--seed S]
        [--set KEY=VALUE ...] [--ideal] [--reference-set KEY=VALUE ...] [--jobs J] [--out DIR]
        [--plot] [--plot-episode K] [--video] [--diagnose]
    aerial-recovery reproduce [--only table4,table5,hover,circling,robustness] [--seed S]
        [--jobs J] [--out DIR] [--preset paper]
    aerial-recovery train --algo ppo|sac|bc|dagger [--scenario NAME] [--observation state|vision]
        [--residual] [--timesteps N] [--envs K] [--seed S] [--out DIR] [--config FILE]
        [--resume CKPT.zip | --init-from CKPT.zip [--critic-warmup N]] [--curriculum]
        [--eval-freq N] [--eval-episodes N]
        [--checkpoint-freq N] [--device auto|cpu|cuda] [--set KEY=VALUE ...]
        [--demos N] [--rounds R] [--jobs J]     (bc, dagger: train.imitate)
    aerial-recovery curve RUN_DIR [--out PNG]
    aerial-recovery compare --policy P [--policy P ...] [--scenario NAME] [--episodes N]
        [--seed S] [--jobs J] [--set KEY=VALUE ...] [--ideal] [--reference-set KEY=VALUE ...]
        [--out DIR]

``demo`` is the main job: the reference pipeline recovers the child on a circling mother,
prints its score and writes the paper's mission plots. Every bad input stops with one line on
stderr and exit status 2 before any episode runs.
"""

from __future__ import annotations

import argparse
import ast
import sys
import time
from pathlib import Path
from typing import Any

from aerial_recovery_env import OBSERVATION_MODES, SCENARIOS, make_scenario
from aerial_recovery_env.config import IDEAL_LOOP
from agents.factory import ALGORITHMS
from baselines.control import CONTROLLERS
from baselines.settings import PRESETS


class CLIError(Exception):
    pass


def parse_overrides(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise CLIError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def _check(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    from .evaluate import PolicySpec

    if args.scenario not in SCENARIOS:
        raise CLIError(f"unknown scenario {args.scenario!r}; choose one of "
                       f"{', '.join(SCENARIOS)}")
    if args.observation not in ("state", "vision"):
        raise CLIError(f"--observation must be state or vision, got {args.observation!r}")
    if args.episodes < 1:
        raise CLIError(f"--episodes must be at least 1, got {args.episodes}")
    if args.jobs < 1:
        raise CLIError(f"--jobs must be at least 1, got {args.jobs}")
    overrides = parse_overrides(args.set)
    if args.ideal:
        overrides = {**IDEAL_LOOP, **overrides}
    try:
        make_scenario(args.scenario, **overrides)
        spec = PolicySpec.parse(args.policy, args.controller,
                                parse_overrides(args.reference_set))
    except ValueError as e:
        raise CLIError(str(e)) from None
    if spec.kind == "sb3":
        # load once now, so a bad checkpoint fails before any episode
        from .evaluate import make_env, make_policy

        env = make_env(args.scenario, args.observation, overrides)
        try:
            make_policy(spec, env)
        except (ValueError, ImportError) as e:
            raise CLIError(str(e)) from None
        finally:
            env.close()
    if args.plot_episode is not None and not 0 <= args.plot_episode < args.episodes:
        raise CLIError(f"--plot-episode must be in [0, {args.episodes - 1}], got "
                       f"{args.plot_episode}")
    return spec, overrides


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluate import (
        Trace,
        evaluate,
        make_env,
        make_policy,
        run_episode,
        summarise,
        write_outputs,
    )
    from .report import format_breakdown, format_table

    spec, overrides = _check(args)
    out = Path(args.out)
    from tqdm import tqdm

    k = args.plot_episode or 0
    trace = Trace() if args.plot and args.jobs == 1 else None
    t0 = time.perf_counter()
    with tqdm(total=args.episodes, desc=f"{spec.label} on {args.scenario}", unit="ep",
              file=sys.stderr, disable=args.quiet) as bar:
        results = evaluate(spec, args.scenario, args.observation, args.episodes, args.seed,
                           overrides, args.jobs, progress=bar.update, trace=trace,
                           trace_episode=k)
    wall = time.perf_counter() - t0
    summary = summarise(results, spec, args.scenario, args.observation, args.seed, wall,
                        overrides)
    write_outputs(out, summary, results)
    print(format_table(summary))
    if args.diagnose:
        print(format_breakdown(summary))
    if args.plot or args.video:
        env = make_env(args.scenario, args.observation, overrides, render=args.video)
        fps = 20
        if trace is None or args.video:  # the episode is replayed (same seed, same episode)
            policy = make_policy(spec, env)
            trace = Trace()
            every = max(1, int(round(env.unwrapped.scenario.control_hz / fps)))
            run_episode(env, policy, args.seed + k, trace,
                        video_every=every if args.video else 0)
        title = f"{spec.label} - {args.scenario} - seed {args.seed + k}"
        if args.plot:
            from .plots import plot_episode

            for p in plot_episode(trace, out, title, env.unwrapped.child_params.max_rotor_speed):
                print(f"wrote {p}")
        if args.video and trace.frames:
            from .plots import write_video

            print(f"wrote {write_video(trace.frames, out / 'episode.mp4', fps)}")
        env.close()
    print(f"wrote {out / 'summary.json'} and {out / 'episodes.csv'}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    args.policy, args.controller, args.observation = "reference", "se3_drag", "state"
    args.set, args.jobs, args.plot, args.video, args.plot_episode = [], 1, True, False, None
    args.ideal, args.reference_set, args.diagnose = False, [], False
    return cmd_evaluate(args)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import EXPERIMENTS, reproduce

    only = [x.strip() for x in args.only.split(",") if x.strip()]
    bad = [x for x in only if x not in EXPERIMENTS]
    if bad or not only:
        raise CLIError(f"--only takes a comma-separated subset of {', '.join(EXPERIMENTS)}; "
                       f"got {args.only!r}")
    if args.jobs < 1:
        raise CLIError(f"--jobs must be at least 1, got {args.jobs}")
    out = Path(args.out)
    reproduce(only, out, seed=args.seed, jobs=args.jobs, preset=args.preset)
    print((out / "report.md").read_text())
    print(f"wrote {out / 'results.json'} and {out / 'report.md'}")
    return 0


def _cmd_imitate(args: argparse.Namespace) -> int:
    from .imitate import ImitationSettings, imitate

    for flag, given in (("--residual", args.residual), ("--resume", args.resume),
                        ("--curriculum", args.curriculum)):
        if given:
            raise CLIError(f"{flag} does not apply to --algo {args.algo}")
    settings = ImitationSettings(
        algo=args.algo, scenario=args.scenario, observation=args.observation, seed=args.seed,
        out=args.out, config=args.config, demos=args.demos, rounds=args.rounds,
        jobs=args.jobs, eval_episodes=args.eval_episodes, progress=not args.quiet,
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
    if args.demos is not None or args.rounds is not None:
        raise CLIError("--demos and --rounds apply to --algo bc or dagger")
    from .training import TrainSettings, train

    settings = TrainSettings(
        algo=args.algo, scenario=args.scenario, observation=args.observation,
        residual=args.residual, timesteps=args.timesteps, envs=args.envs, vector=args.vector,
        seed=args.seed,
        out=args.out, config=args.config, resume=args.resume, curriculum=args.curriculum,
        curriculum_threshold=args.curriculum_threshold, eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes, checkpoint_freq=args.checkpoint_freq,
        device=args.device, progress=not args.quiet, overrides=parse_overrides(args.set),
        init_from=args.init_from, critic_warmup=args.critic_warmup)
    return _run_training(train, settings, args.out, lambda r, ev: (
        f"trained {r['timesteps']} steps in {r['wall_time_s']:.0f} s; final evaluation on "
        f"{ev['scenario']} (stage {ev['stage']}): success {ev['success_rate']:.0%}, mean "
        f"reward {ev['mean_reward']:.1f}"))


def cmd_curve(args: argparse.Namespace) -> int:
    from .plots import plot_learning_curve

    run = Path(args.run)
    csv_path = run / "evaluations.csv"
    if not csv_path.is_file():
        raise CLIError(f"{csv_path} does not exist (is {run} a training folder?)")
    try:
        out = plot_learning_curve(csv_path, Path(args.out) if args.out else
                                  run / "learning_curve.png", args.title or str(run))
    except (ValueError, KeyError) as e:
        raise CLIError(f"{csv_path}: {e}") from None
    print(f"wrote {out}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    import json

    from .evaluate import evaluate, summarise
    from .report import format_comparison

    specs = []
    for text in args.policy:
        ns = argparse.Namespace(**{**vars(args), "policy": text, "plot_episode": None,
                                   "reference_set": args.reference_set
                                   if text == "reference" else []})
        spec, overrides = _check(ns)
        specs.append(spec)
    summaries = []
    for spec in specs:
        t0 = time.perf_counter()
        res = evaluate(spec, args.scenario, args.observation, args.episodes, args.seed,
                       overrides, args.jobs)
        summaries.append(summarise(res, spec, args.scenario, args.observation, args.seed,
                                   time.perf_counter() - t0, overrides))
    table = format_comparison(summaries)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "comparison.json").write_text(json.dumps(summaries, indent=2, allow_nan=False))
    (out / "comparison.md").write_text(table + "\n")
    print(table)
    print(f"wrote {out / 'comparison.md'} and {out / 'comparison.json'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="aerial-recovery", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the reference pipeline lands on a circling mother")
    demo.add_argument("--scenario", default="circling")
    demo.add_argument("--episodes", type=int, default=1)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--out", default="runs/demo")
    demo.add_argument("--quiet", action="store_true")
    demo.set_defaults(func=cmd_demo)

    ev = sub.add_parser("evaluate", help="score a policy on seeded episodes")
    ev.add_argument("--policy", required=True)
    ev.add_argument("--controller", default="se3_drag", choices=CONTROLLERS)
    ev.add_argument("--scenario", default="circling")
    ev.add_argument("--observation", default="state",
                    choices=[m for m in OBSERVATION_MODES if m != "privileged"])
    ev.add_argument("--episodes", type=int, default=10)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ev.add_argument("--ideal", action="store_true",
                    help="switch every imperfection of a real loop off (IDEAL_LOOP)")
    ev.add_argument("--reference-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting of the reference pipeline (baselines.settings.PolicyConfig)")
    ev.add_argument("--jobs", type=int, default=1)
    ev.add_argument("--out", default="runs/eval")
    ev.add_argument("--plot", action="store_true")
    ev.add_argument("--plot-episode", type=int, default=None)
    ev.add_argument("--video", action="store_true")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.add_argument("--diagnose", action="store_true",
                    help="print the failures by cause (and by mission drawn, when it varies)")
    ev.set_defaults(func=cmd_evaluate)

    rp = sub.add_parser("reproduce", help="the paper's experiments beside its numbers")
    rp.add_argument("--only", default="table4,table5,hover,circling,robustness")
    rp.add_argument("--seed", type=int, default=0)
    rp.add_argument("--jobs", type=int, default=1)
    rp.add_argument("--out", default="runs/reproduce")
    rp.add_argument("--preset", default="paper", choices=tuple(PRESETS),
                    help="the reference's preset the missions fly (default: the paper's)")
    rp.set_defaults(func=cmd_reproduce)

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
                    help="subproc: one process per environment; batched: all in this process")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--out", default="runs/train")
    tr.add_argument("--config", default=None, help="agent config file (default: the shipped "
                    "agents/configs/ALGO-OBSERVATION.json)")
    tr.add_argument("--resume", default=None, metavar="CKPT.zip")
    tr.add_argument("--init-from", default=None, metavar="CKPT.zip",
                    help="ppo: start from a cloned student's weights (train.finetune)")
    tr.add_argument("--critic-warmup", type=int, default=0,
                    help="ppo --init-from: timesteps in which only the critic learns")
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
    tr.add_argument("--rounds", type=int, default=None,
                    help="dagger: rounds of student flights (default: the config's)")
    tr.add_argument("--jobs", type=int, default=1,
                    help="bc/dagger: worker processes for the episodes")
    tr.set_defaults(func=cmd_train)

    cv = sub.add_parser("curve", help="plot a training run's learning curve")
    cv.add_argument("run", help="the training folder (holds evaluations.csv)")
    cv.add_argument("--out", default=None, help="PNG path (default RUN/learning_curve.png)")
    cv.add_argument("--title", default=None)
    cv.set_defaults(func=cmd_curve)

    cp = sub.add_parser("compare", help="several policies on the same seeded episodes")
    cp.add_argument("--policy", action="append", required=True)
    cp.add_argument("--controller", default="se3_drag", choices=CONTROLLERS)
    cp.add_argument("--scenario", default="hover-terminal")
    cp.add_argument("--observation", default="state", choices=("state", "vision"))
    cp.add_argument("--episodes", type=int, default=20)
    cp.add_argument("--seed", type=int, default=0)
    cp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    cp.add_argument("--ideal", action="store_true",
                    help="switch every imperfection of a real loop off (IDEAL_LOOP)")
    cp.add_argument("--reference-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting of the reference pipeline (baselines.settings.PolicyConfig)")
    cp.add_argument("--jobs", type=int, default=1)
    cp.add_argument("--out", default="runs/compare")
    cp.set_defaults(func=cmd_compare)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args))
    except CLIError as e:
        print(f"aerial-recovery: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
