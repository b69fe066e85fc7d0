"""``aerial-recovery agents`` and ``aerial-recovery scenarios``: what ships, from the same
tables the code validates against."""

from __future__ import annotations

import argparse
from typing import Any


def cmd_agents(args: argparse.Namespace) -> int:
    from agents.shipped import format_shipped

    print(format_shipped())
    print("\nUse a name as --policy (evaluate, compare) or agents.load(name, env).")
    return 0


def scenario_table() -> str:
    from aerial_recovery_env import SCENARIOS

    rows = ["| scenario | mother | speed m/s | start | time limit s | air |",
            "|---|---|---|---|---|---|"]
    for name, sc in SCENARIOS.items():
        mother = "randomised" if sc.randomize else sc.mother_mode
        speed = ("drawn" if sc.randomize else "-" if sc.mother_mode == "hover"
                 else f"{sc.mother_speed:g}")
        start = "on the ground" if sc.start_mode == "ground" else "over the platform"
        air = ("drawn" if sc.randomize else f"wind {sc.wind_speed:g} m/s, {sc.turbulence} "
               "turbulence" if sc.wind_speed or sc.turbulence != "none" else "calm")
        rows.append(f"| {name} | {mother} | {speed} | {start} | {sc.time_limit:g} | {air} |")
    return "\n".join(rows)


def cmd_scenarios(args: argparse.Namespace) -> int:
    from aerial_recovery_env.names import settings_table

    print(scenario_table())
    if args.settings:
        print("\nSettings (--set KEY=VALUE, or keyword arguments of gymnasium.make):\n")
        print(settings_table())
    else:
        print("\n--settings lists every setting with its unit, range and default.")
    return 0


def add_info_parsers(sub: Any) -> None:
    ag = sub.add_parser("agents", help="list the shipped agents")
    ag.set_defaults(func=cmd_agents)
    sc = sub.add_parser("scenarios", help="list the scenarios (and --settings)")
    sc.add_argument("--settings", action="store_true",
                    help="also every scenario setting with its unit, range and default")
    sc.set_defaults(func=cmd_scenarios)
