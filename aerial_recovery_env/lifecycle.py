"""How an environment leaves its process and meets the wall clock.

* :class:`PicklesByArguments`: an environment pickles as the arguments it was built with
  (PyBullet's client and the detector cannot be pickled), so spawn-based vector
  environments and Ray can ship it. Unpickling builds a fresh environment: it must be reset,
  and the episode under way, its seed and step count are not carried.
* :class:`RealTimeClock`: holds a ``render_mode="human"`` episode to real time.
"""

from __future__ import annotations

import time
from typing import Any


class PicklesByArguments:
    _init_args: dict[str, Any]

    def __getstate__(self) -> dict[str, Any]:
        return {"init_args": self._init_args}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["init_args"])  # type: ignore[misc]


class RealTimeClock:
    """``hold(t)`` sleeps until ``t`` seconds of wall time have passed since the last
    ``hold(0)`` (an episode's start); it never sleeps to catch up a late simulation."""

    def __init__(self) -> None:
        self.start = time.perf_counter()

    def hold(self, t: float) -> None:
        if t <= 0.0:
            self.start = time.perf_counter()
            return
        ahead = self.start + t - time.perf_counter()
        if ahead > 0.0:
            time.sleep(ahead)
