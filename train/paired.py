"""Paired comparison of two runs on the same seeded episodes: which episodes one lands and
the other does not, and whether the difference is more than chance.

Two runs of the same scenario on the same seeds fly the same missions (the same mother, air,
sensor noise and vehicle), so their success rates are compared episode by episode: only the
episodes where the outcomes differ (the discordant pairs) say anything about which policy is
better, and McNemar's exact test asks whether the split of those between "won" and "lost"
is more lopsided than a fair coin makes it. In turbulence a small change of the reference
re-draws a tenth of the touchdowns either way (``docs/results.md``, "The scenario suite"),
so a difference of a few successes in 100 episodes is often chance; this says how often.

    aerial-recovery evaluate ... --against runs/eval-before
    aerial-recovery compare --policy A --policy B ...   (each policy against the first)
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def mcnemar_p(won: int, lost: int) -> float:
    """Two-sided exact p-value of McNemar's test for ``won`` and ``lost`` discordant pairs:
    the chance, under a fair coin, of a split at least as lopsided (1 without any)."""
    if won < 0 or lost < 0:
        raise ValueError(f"won and lost must be counts >= 0, got {won} and {lost}")
    n, k = won + lost, min(won, lost)
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def paired(current: Mapping[int, bool], previous: Mapping[int, bool]) -> dict[str, Any]:
    """The comparison of two runs' successes by seed (``{seed: success}``) on the seeds both
    flew; ``won``: the seeds ``current`` lands and ``previous`` does not."""
    common = sorted(set(current) & set(previous))
    if not common:
        raise ValueError("the two runs share no seed: nothing to pair")
    won = [s for s in common if current[s] and not previous[s]]
    lost = [s for s in common if previous[s] and not current[s]]
    return {"episodes": len(common),
            "successes": sum(bool(current[s]) for s in common),
            "successes_before": sum(bool(previous[s]) for s in common),
            "won": won, "lost": lost, "p_value": mcnemar_p(len(won), len(lost))}


def load_run(path: str | Path, scenario: str | None = None,
             observation: str | None = None) -> dict[int, bool]:
    """A previous run's successes by seed from its folder (or its ``episodes.csv``); with
    ``scenario`` / ``observation``, checked against its ``summary.json`` where it has one."""
    p = Path(path)
    csv_path = p / "episodes.csv" if p.is_dir() else p
    if not csv_path.is_file():
        raise ValueError(f"--against: no episodes.csv at {str(path)!r} (give an evaluate "
                         f"run's output folder or its episodes.csv)")
    summary = csv_path.parent / "summary.json"
    if summary.is_file():
        try:
            s = json.loads(summary.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"--against: {summary} is not valid JSON ({e})") from None
        for key, want in (("scenario", scenario), ("observation", observation)):
            if want is not None and key in s and s[key] != want:
                raise ValueError(f"--against: that run flew {key} {s[key]!r}, this one "
                                 f"{want!r}; pair runs of the same missions")
    out: dict[int, bool] = {}
    with open(csv_path, newline="") as f:
        reader = csv.DictReader(f)
        missing = {"seed", "success"} - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"--against: {csv_path} has no {', '.join(sorted(missing))} "
                             f"column (not an evaluate run's episodes.csv)")
        for line, row in enumerate(reader, start=2):
            try:
                seed = int(row["seed"])
            except (TypeError, ValueError):
                raise ValueError(f"--against: {csv_path} line {line}: seed must be an "
                                 f"integer, got {row['seed']!r}") from None
            if row["success"] not in ("True", "False"):
                raise ValueError(f"--against: {csv_path} line {line}: success must be True "
                                 f"or False, got {row['success']!r}")
            out[seed] = row["success"] == "True"
    if not out:
        raise ValueError(f"--against: {csv_path} has no episodes")
    return out


def format_paired(result: Mapping[str, Any], label: str, before: str) -> str:
    """One Markdown table of :func:`paired`'s result, ``label`` against ``before``."""
    won, lost = result["won"], result["lost"]

    def seeds(xs: list[int]) -> str:
        shown = ", ".join(str(s) for s in xs[:12])
        return f"{len(xs)}" + (f" ({shown}{', ...' if len(xs) > 12 else ''})" if xs else "")

    return "\n".join([
        f"| paired on {result['episodes']} seeds | successes |",
        "| --- | --- |",
        f"| {label} | {result['successes']} |",
        f"| {before} | {result['successes_before']} |",
        f"| won (this lands, that does not) | {seeds(won)} |",
        f"| lost | {seeds(lost)} |",
        f"| McNemar exact p (two-sided) | {result['p_value']:.3f} |"])
