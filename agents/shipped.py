"""The agents that ship with the package (``agents/trained/<name>/``), by name.

Each folder holds ``best_model.zip`` (+ ``best_model.vecnormalize.pkl``), ``agent.json`` (the
configuration, adapter, settings, command and training record), the learning curve and a
README. They are package data, so an installed package can name them:
``aerial-recovery evaluate --policy dagger-hover``, ``aerial-recovery agents`` (the list),
``agents.load("dagger-hover", env)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aerial_recovery_env.names import did_you_mean

TRAINED_DIR = Path(__file__).resolve().parent / "trained"
CHECKPOINT = "best_model.zip"


@dataclass(frozen=True)
class ShippedAgent:
    name: str
    checkpoint: Path
    algo: str
    observation: str
    scenario: str
    residual: bool
    summary: str
    """What it is: the head of its README's first sentence."""


def shipped() -> dict[str, ShippedAgent]:
    """Every shipped agent, by name (sorted)."""
    out = {}
    for folder in sorted(TRAINED_DIR.glob("*/")):
        ckpt, meta_path = folder / CHECKPOINT, folder / "agent.json"
        if not (ckpt.is_file() and meta_path.is_file()):
            continue
        s = json.loads(meta_path.read_text())["settings"]
        readme = folder / "README.md"
        summary = ""
        if readme.is_file():
            text = " ".join(line.strip() for line in readme.read_text().splitlines()
                            if line.strip() and not line.startswith("#"))
            summary = text.split(". ")[0].split(" (")[0].rstrip(".:")
        out[folder.name] = ShippedAgent(folder.name, ckpt, s["algo"], s.get(
            "observation", "state"), s["scenario"], bool(s.get("residual", False)), summary)
    return out


def checkpoint_of(name: str) -> Path:
    """The checkpoint of the shipped agent ``name`` (a clear error, with the nearest names,
    for one that does not exist)."""
    agents = shipped()
    if name in agents:
        return agents[name].checkpoint
    raise ValueError(f"no shipped agent {name!r}{did_you_mean(name, agents)} (shipped: "
                     f"{', '.join(agents)}; or give the path of a .zip checkpoint)")


def load(name: str, env: Any) -> Any:
    """The shipped agent ``name`` (or a checkpoint path) as a policy for ``env``
    (:class:`~agents.checkpoint.SB3Policy`: ``predict``, ``reset``)."""
    from .checkpoint import load_policy

    path = Path(name) if name.endswith(".zip") else checkpoint_of(name)
    return load_policy(str(path), env)


def format_shipped() -> str:
    rows = ["| name | algorithm | observation | trained on | what it is |",
            "|---|---|---|---|---|"]
    for a in shipped().values():
        algo = f"{a.algo} (residual)" if a.residual else a.algo
        rows.append(f"| {a.name} | {algo} | {a.observation} | {a.scenario} | {a.summary} |")
    return "\n".join(rows)
