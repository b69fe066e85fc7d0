"""``aerial-recovery``: the command line.

    aerial-recovery demo [--scenario circling] [--seed 0] [--out runs/demo]
    aerial-recovery evaluate --policy reference|random|hover|PATH.zip [--controller se3_drag]
        [--scenario NAME] [--observation state|vision] [--episodes N] [--seed S]
        [--set KEY=VALUE ...] [--ideal] [--reference-set KEY=VALUE ...] [--jobs J]
        [--backend local|ray [--address ADDR]] [--out DIR] [--plot] [--plot-episode K]
        [--video] [--diagnose]
    aerial-recovery reproduce [--only table4,table5,hover,circling,robustness] [--seed S]
        [--jobs J] [--out DIR] [--preset paper]
    aerial-recovery train --algo ppo|sac|bc|dagger [--scenario NAME] [--observation state|vision]
        [--residual] [--timesteps N] [--envs K] [--seed S] [--out DIR] [--config FILE]
        [--resume CKPT.zip | --init-from CKPT.zip [--critic-warmup N] [--init-std S]
        [--student-coef C]] [--jump-start SECONDS [--jump-start-steps N]]
        [--jump-start-phase PHASE] [--curriculum] [--eval-freq N] [--eval-episodes N]
        [--checkpoint-freq N] [--device auto|cpu|cuda] [--set KEY=VALUE ...]
        [--demos N] [--rounds R] [--jobs J]     (bc, dagger: train.imitate)
    aerial-recovery sweep FILE [--out DIR] [--backend local|ray [--address ADDR]] [--resume]
    aerial-recovery curve RUN_DIR [--out PNG]
    aerial-recovery compare --policy P [--policy P ...] [--scenario NAME] [--episodes N]
        [--seed S] [--jobs J] [--backend local|ray [--address ADDR]] [--set KEY=VALUE ...]
        [--ideal] [--reference-set KEY=VALUE ...] [--out DIR]

``demo`` is the main job: the reference pipeline recovers the child on a circling mother,
prints its score and writes the paper's mission plots. Every bad input stops with one line on
stderr and exit status 2 before any episode runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from aerial_recovery_env import SCENARIOS, make_scenario
from aerial_recovery_env.config import IDEAL_LOOP
from baselines.control import CONTROLLERS
from baselines.settings import PRESETS

from .backend import BACKENDS, Backend
from .cli_info import add_info_parsers
from .cli_train import add_sweep_parser, add_train_parser
from .cliutil import CLIError, parse_overrides
from .handover import HANDOVER_PHASES

__all__ = ["CLIError", "build_parser", "main", "parse_overrides"]


def _check(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    from .evaluate import PolicySpec

    if args.observation not in ("state", "vision"):
        raise CLIError(f"--observation must be state or vision, got {args.observation!r}")
    if args.episodes < 1:
        raise CLIError(f"--episodes must be at least 1, got {args.episodes}")
    if args.jobs < 1:
        raise CLIError(f"--jobs must be at least 1, got {args.jobs}")
    try:
        Backend(args.backend, args.jobs, args.address)
    except ValueError as e:
        raise CLIError(str(e)) from None
    overrides = parse_overrides(args.set)
    if args.ideal:
        overrides = {**IDEAL_LOOP, **overrides}
    try:
        make_scenario(args.scenario, **overrides)
        spec = PolicySpec.parse(args.policy, args.controller,
                                parse_overrides(args.reference_set), args.handover_phase)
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


@contextmanager
def _backend(args: argparse.Namespace) -> Iterator[Backend]:
    """The backend the options name, entered (a Ray instance started), as a CLI error."""
    try:
        backend = Backend(args.backend, args.jobs, args.address)
        backend.__enter__()
    except ValueError as e:
        raise CLIError(str(e)) from None
    try:
        yield backend
    finally:
        backend.__exit__(None, None, None)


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
    before = None
    # read first: a bad run fails before any episode flies (demo has no --against)
    if getattr(args, "against", None) is not None:
        from .paired import load_run

        try:
            before = load_run(args.against, args.scenario, args.observation)
        except ValueError as e:
            raise CLIError(str(e)) from None
        if not set(before) & set(range(args.seed, args.seed + args.episodes)):
            raise CLIError(f"--against: {args.against} shares no seed with seeds "
                           f"{args.seed}..{args.seed + args.episodes - 1}: nothing to pair")
    out = Path(args.out)
    from tqdm import tqdm

    k = args.plot_episode or 0
    trace = Trace() if args.plot and args.jobs == 1 and args.backend == "local" else None
    t0 = time.perf_counter()
    with tqdm(total=args.episodes, desc=f"{spec.label} on {args.scenario}", unit="ep",
              file=sys.stderr, disable=args.quiet) as bar, _backend(args) as backend:
        results = evaluate(spec, args.scenario, args.observation, args.episodes, args.seed,
                           overrides, progress=bar.update, trace=trace, trace_episode=k,
                           backend=backend)
    wall = time.perf_counter() - t0
    summary = summarise(results, spec, args.scenario, args.observation, args.seed, wall,
                        overrides)
    if before is not None:
        from .paired import format_paired, paired

        summary["paired"] = {"against": str(args.against),
                             **paired({r.seed: r.success for r in results}, before)}
    write_outputs(out, summary, results)
    print(format_table(summary))
    if args.diagnose:
        print(format_breakdown(summary))
    if before is not None:
        print("\n" + format_paired(summary["paired"], spec.label, str(args.against)))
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
    args.backend, args.address = "local", None
    args.ideal, args.reference_set, args.diagnose = False, [], False
    args.handover_phase = None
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
    from .paired import format_paired, paired
    from .report import format_comparison

    specs = []
    for text in args.policy:
        ns = argparse.Namespace(**{**vars(args), "policy": text, "plot_episode": None,
                                   "reference_set": args.reference_set
                                   if text == "reference" else []})
        spec, overrides = _check(ns)
        specs.append(spec)
    summaries, successes = [], []
    with _backend(args) as backend:
        for spec in specs:
            t0 = time.perf_counter()
            res = evaluate(spec, args.scenario, args.observation, args.episodes, args.seed,
                           overrides, backend=backend)
            summaries.append(summarise(res, spec, args.scenario, args.observation, args.seed,
                                       time.perf_counter() - t0, overrides))
            successes.append({r.seed: r.success for r in res})
    table = format_comparison(summaries)
    for s, landed in zip(summaries[1:], successes[1:]):  # each against the first, by seed
        s["paired"] = {"against": summaries[0]["policy"], **paired(landed, successes[0])}
        table += "\n\n" + format_paired(s["paired"], s["policy"], summaries[0]["policy"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "comparison.json").write_text(json.dumps(summaries, indent=2, allow_nan=False))
    (out / "comparison.md").write_text(table + "\n")
    print(table)
    print(f"wrote {out / 'comparison.md'} and {out / 'comparison.json'}")
    return 0


def _scoring_options(p: argparse.ArgumentParser, scenario: str, episodes: int) -> None:
    """The options ``evaluate`` and ``compare`` share."""
    p.add_argument("--controller", default="se3_drag", choices=CONTROLLERS,
                   help="the reference's tracking controller")
    p.add_argument("--scenario", default=scenario, help=SCENARIO_HELP)
    p.add_argument("--observation", default="state", choices=("state", "vision"),
                   help="what the policy is given (vision: the camera image too)")
    p.add_argument("--episodes", type=int, default=episodes, help="episodes per policy")
    p.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    p.add_argument("--ideal", action="store_true",
                   help="switch every imperfection of a real loop off (IDEAL_LOOP)")
    p.add_argument("--reference-set", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of the reference pipeline (baselines.settings.PolicyConfig)")
    p.add_argument("--handover-phase", default=None, choices=HANDOVER_PHASES, metavar="PHASE",
                   help="the reference flies each episode until it enters this phase, then "
                        f"the policy ({', '.join(HANDOVER_PHASES)}; land: touchdowns only)")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes")
    p.add_argument("--backend", default="local", choices=BACKENDS,
                   help="local: this machine; ray: Ray tasks (pip install '.[ray]')")
    p.add_argument("--address", default=None,
                   help="--backend ray: an existing cluster's address (default: start one)")


class _Help(argparse.HelpFormatter):
    """Help with each option's default (where it has one worth saying)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (default is None or default is False or default == [] or "default" in text
                or default is argparse.SUPPRESS or not action.option_strings):
            return text
        return f"{text} (default: {default})" if text else f"default: {default}"


POLICY_HELP = ("reference, random, hover, a shipped agent (aerial-recovery agents lists them) "
               "or the path of a Stable-Baselines3 .zip checkpoint")
class _Parser(argparse.ArgumentParser):
    """A parser whose help shows the defaults (:class:`_Help`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)


SCENARIO_HELP = f"one of: {', '.join(SCENARIOS)} (aerial-recovery scenarios describes them)"
SET_HELP = ("a scenario setting, repeatable (aerial-recovery scenarios --settings lists them "
            "with units and ranges)")


def build_parser() -> argparse.ArgumentParser:
    from aerial_recovery_env import __version__

    from .reproduce import EXPERIMENTS

    ap = _Parser(prog="aerial-recovery",
                 description=__doc__.splitlines()[0].replace("``", ""))
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)  # its commands are _Parsers too

    demo = sub.add_parser("demo", help="the reference pipeline lands on a circling mother")
    demo.add_argument("--scenario", default="circling")
    demo.add_argument("--episodes", type=int, default=1, help="episodes")
    demo.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k")
    demo.add_argument("--out", default="runs/demo", help="output folder")
    demo.add_argument("--quiet", action="store_true")
    demo.set_defaults(func=cmd_demo)

    ev = sub.add_parser("evaluate", help="score a policy on seeded episodes")
    ev.add_argument("--policy", required=True, help=POLICY_HELP)
    _scoring_options(ev, "circling", 10)
    ev.add_argument("--out", default="runs/eval", help="output folder")
    ev.add_argument("--plot", action="store_true", help="the mission plots of one episode")
    ev.add_argument("--plot-episode", type=int, default=None,
                    help="which episode --plot and --video show (default: the first)")
    ev.add_argument("--video", action="store_true", help="an MP4 of that episode")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.add_argument("--diagnose", action="store_true",
                    help="print the failures by cause (and by mission drawn, when it varies)")
    ev.add_argument("--against", default=None, metavar="RUN",
                    help="a previous run's output folder (same scenario, observation and "
                         "seeds; --set is not checked): the episodes won and lost against it "
                         "and McNemar's exact p")
    ev.set_defaults(func=cmd_evaluate)

    rp = sub.add_parser("reproduce", help="the paper's experiments beside its numbers")
    rp.add_argument("--only", default=",".join(EXPERIMENTS),
                    help=f"a comma-separated subset of {', '.join(EXPERIMENTS)}")
    rp.add_argument("--seed", type=int, default=0, help="the first episode's seed")
    rp.add_argument("--jobs", type=int, default=1, help="worker processes")
    rp.add_argument("--out", default="runs/reproduce", help="output folder")
    rp.add_argument("--preset", default="paper", choices=tuple(PRESETS),
                    help="the reference's preset the missions fly (default: the paper's)")
    rp.set_defaults(func=cmd_reproduce)

    add_train_parser(sub)
    add_sweep_parser(sub)
    add_info_parsers(sub)

    cv = sub.add_parser("curve", help="plot a training run's learning curve")
    cv.add_argument("run", help="the training folder (holds evaluations.csv)")
    cv.add_argument("--out", default=None, help="PNG path (default RUN/learning_curve.png)")
    cv.add_argument("--title", default=None)
    cv.set_defaults(func=cmd_curve)

    cp = sub.add_parser("compare", help="several policies on the same seeded episodes")
    cp.add_argument("--policy", action="append", required=True,
                    help=POLICY_HELP + "; repeat for each policy")
    _scoring_options(cp, "hover-terminal", 20)
    cp.add_argument("--out", default="runs/compare", help="output folder")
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
