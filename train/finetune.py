"""Fine-tuning a cloned student with PPO (``aerial-recovery train --algo ppo --init-from``).

The run takes the student's configuration, adapter, weights and observation statistics; the
statistics stay frozen (the inputs keep the scale the student was cloned with), and for the
first ``critic_warmup`` timesteps only the critic learns, so that the first policy updates
use advantages from a value function fitted to the student's own returns rather than a
random one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from agents.checkpoint import AGENT_FILE, FrozenRunningMeanStd, read_agent_file
from agents.imitation import actor_parameters

__all__ = ["actor_parameters", "frozen_statistics", "init_meta"]


def init_meta(path: str, observation: str) -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--init-from: checkpoint {p} does not exist")
    meta = read_agent_file(p)
    if meta is None or "config" not in meta:
        raise ValueError(f"--init-from: no {AGENT_FILE} with a config beside {p} or one "
                         f"folder up")
    if meta["config"].get("observation") != observation:
        raise ValueError(f"--init-from: the checkpoint reads {meta['config'].get('observation')}"
                         f" observations, not {observation}")
    return meta


def frozen_statistics(rms: Any) -> Any:
    """Observation statistics that no longer update (the student's inputs keep the scale it
    was cloned with); a dict of them for ``vision``."""
    if isinstance(rms, dict):
        return {k: FrozenRunningMeanStd.of(v) for k, v in rms.items()}
    return FrozenRunningMeanStd.of(rms)
