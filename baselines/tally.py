"""The MPC generator's counters and last good plan, kept in arrays (:class:`Tally`) that a
compiled pipeline step books into as well (``baselines.whole.book``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .qp import STATUS
from .stored import stored

FloatArray = NDArray[np.float64]

(SOLVES, FAILURES, RELAXED_COUNT, RESTARTS, LAST_ITERATIONS, LAST_CODE, STARTED,
 PLAN_ROWS) = range(8)
"""Entries of :attr:`Tally.tally`: the solves, failed solves, relaxed solves and
horizontal restarts counted, the last solve's iterations and status code (-1: its text is
the solver's own, :attr:`Tally.last_status`), whether the model has started, and the
rows of the last good plan kept (0: none)."""


class Tally:
    """Counters of the generator's solves (attributes over :attr:`tally`) and its last good
    input plan (:attr:`_plan`, rows of :attr:`plan_rows`)."""

    solves = stored("tally", SOLVES, int, "Solves this episode.")
    failures = stored("tally", FAILURES, int, "Solves that failed (their plan not flown).")
    relaxed = stored("tally", RELAXED_COUNT, int,
                     "Solves whose speed and acceleration bounds could not all hold, planned "
                     "without them (the active-set solver; OSQP's fail instead).")
    restarts = stored("tally", RESTARTS, int,
                      "Horizontal restarts on the reference (``MPCGenerator.restart_if_off``).")
    last_iterations = stored("tally", LAST_ITERATIONS, int, "The last solve's iterations.")
    started = stored("tally", STARTED, bool, "Whether the model has started on the vehicle.")

    def __init__(self, horizon: int) -> None:
        self.tally = np.zeros(PLAN_ROWS + 1, dtype=np.int64)
        self.plan_rows = np.zeros((horizon, 3))
        """The last good input plan's rows (the first ``tally[PLAN_ROWS]`` of them)."""
        self._status_text = "unsolved"

    @property
    def last_status(self) -> str:
        """The last solve's status (``unsolved`` before one)."""
        code = int(self.tally[LAST_CODE])
        return self._status_text if code < 0 else STATUS[code]

    @last_status.setter
    def last_status(self, text: str) -> None:
        self._status_text = text
        self.tally[LAST_CODE] = -1

    @property
    def _plan(self) -> FloatArray | None:
        """The last good input plan (T', 3), a view of :attr:`plan_rows`; None without one.
        Setting it copies the plan in."""
        rows = int(self.tally[PLAN_ROWS])
        return self.plan_rows[:rows] if rows else None

    @_plan.setter
    def _plan(self, plan: FloatArray | None) -> None:
        rows = 0 if plan is None else len(plan)
        if rows:
            self.plan_rows[:rows] = plan    # (a view of its own rows: NumPy copies first)
        self.tally[PLAN_ROWS] = rows
