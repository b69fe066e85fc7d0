"""The action interface's scaling, in one place: ``[-1, 1]`` actions to SI and back.

``ctbr``: ``a[0]`` collective thrust, ``-1`` = 0 N to ``+1`` = ``max_thrust``; ``a[1:4]``
body rates, ``+-1`` = ``+-max_body_rate``. ``motors``: ``-1`` = 0 to ``+1`` =
``max_rotor_speed``. The environment decodes with it; the reference pipeline, the hover
command and the learning adapter encode with it.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .config import GRAVITY


def parse_action(action: Any) -> list[float]:
    """One action's 4 entries: checked (shape ``(4,)``, finite) and clipped to [-1, 1]."""
    if type(action) is np.ndarray and action.shape == (4,) and action.dtype.kind == "f":
        al = action.tolist()  # a policy's float array: the same floats, without a copy
    else:
        shape = np.shape(action)
        if shape != (4,):
            hint = (" (one environment takes one action: pass action[0], or use a vector "
                    "environment for a batch)" if len(shape) == 2 and shape[-1] == 4 else "")
            raise ValueError(f"action must have shape (4,), got {shape}{hint}")
        al = np.asarray(action, dtype=np.float64).tolist()
    if not all(map(math.isfinite, al)):
        raise ValueError(f"action must be finite; got {al} (NaN or inf); each entry "
                         "must lie in [-1, 1] (larger finite values are clipped)")
    return clip_unit(al)


def clip_unit(values: Sequence[float]) -> list[float]:
    """``values`` clipped to [-1, 1] as plain floats (NaN passes, as with ``np.clip``)."""
    return [-1.0 if x < -1.0 else 1.0 if x > 1.0 else x for x in values]


class CtbrScaling:
    """Collective thrust (N) and body rates (rad/s) to and from a ``ctbr`` action."""

    def __init__(self, max_thrust: float, max_body_rate: Sequence[float]) -> None:
        self.max_thrust = float(max_thrust)
        self.max_body_rate = tuple(float(x) for x in max_body_rate)

    def decode(self, a: Sequence[float]) -> tuple[float, tuple[float, float, float]]:
        """Thrust (N) and body rates of a clipped action (Python floats: the hot path)."""
        br = self.max_body_rate
        return (0.5 * (a[0] + 1.0) * self.max_thrust,
                (a[1] * br[0], a[2] * br[1], a[3] * br[2]))

    def encode(self, thrust: float, rates: NDArray[np.float64],
               dtype: type = np.float32) -> NDArray:
        """The action (clipped to [-1, 1]) that commands ``thrust`` and ``rates`` (``dtype``
        float32 as a policy returns it, or float64 for a script that wants no rounding)."""
        br = self.max_body_rate
        a = (2.0 * thrust / self.max_thrust - 1.0, float(rates[0]) / br[0],
             float(rates[1]) / br[1], float(rates[2]) / br[2])
        # clipped in float64, then rounded: the same as rounding first, since the bounds are
        # exact in float32 and rounding keeps the order
        return np.array(clip_unit(a), dtype=dtype)

    def hover(self, mass: float) -> NDArray[np.float32]:
        """The action that holds ``mass`` (kg) level with zero rates."""
        return np.array([2.0 * mass * GRAVITY / self.max_thrust - 1.0, 0, 0, 0],
                        dtype=np.float32)


def rotor_speed_commands(a: Sequence[float], max_rotor_speed: float) -> tuple[float, ...]:
    """Rotor-speed commands (rad/s) of a clipped ``motors`` action."""
    return tuple(0.5 * (x + 1.0) * max_rotor_speed for x in a)


def clip_rotor_speeds(speeds: Sequence[float], params: Any) -> list[float]:
    """Rotor-speed commands (rad/s) within the rotor's range of ``params``."""
    lo, hi = params.min_rotor_speed, params.max_rotor_speed
    return [min(max(float(s), lo), hi) for s in speeds]


def command_table(pieces: list[tuple[int, int, list[float]]], n: int,
                  scaling: CtbrScaling | None, params: Any, out: NDArray[np.float64]
                  ) -> NDArray[np.float64]:
    """The ``(n, 4)`` per-physics-step command table of a control step flown in
    ``(first, count, action)`` pieces (clipped actions): collective thrust (N) and body rates
    (rad/s) through ``scaling`` (``ctbr``), or, with ``scaling=None``, the rotor-speed
    commands (rad/s) within the rotor's range (``motors``). Written into ``out`` when it
    has ``n`` rows."""
    cmds = out if len(out) == n else np.empty((n, 4))
    for first, count, al in pieces:
        if scaling is not None:
            thrust, rates = scaling.decode(al)
            cmds[first:first + count] = (thrust, *rates)
        else:
            cmds[first:first + count] = clip_rotor_speeds(
                rotor_speed_commands(al, params.max_rotor_speed), params)
    return cmds


class CommandLink:
    """The offboard setpoint link: each action reaches the autopilot ``latency`` plus a
    half-normal ``jitter`` after it was sent, in order (a late one holds back those behind
    it); the autopilot acts on the newest that has arrived and holds it until the next.

    With neither latency nor jitter the environment bypasses it (the action acts at once).
    """

    def __init__(self, latency: float, jitter: float, rng: np.random.Generator | None,
                 initial: list[float]) -> None:
        self.latency, self.jitter, self.rng = latency, jitter, rng
        self.active = list(initial)
        """The command the autopilot acts on now."""
        self._queue: collections.deque[tuple[float, list[float]]] = collections.deque()
        self._last_arrival = -math.inf

    @classmethod
    def of(cls, sc: Any, rng: np.random.Generator, initial: list[float]) -> CommandLink | None:
        """The scenario's link (None when it has neither latency nor jitter)."""
        if sc.command_latency > 0.0 or sc.command_jitter > 0.0:
            return cls(sc.command_latency, sc.command_jitter, rng, initial)
        return None

    def send(self, t: float, command: list[float]) -> float:
        """Send ``command`` at time ``t``; returns when it arrives."""
        arrival = t + self.latency
        if self.jitter > 0.0:
            arrival += abs(float(self.rng.normal(0.0, self.jitter)))
        arrival = max(arrival, self._last_arrival)
        self._last_arrival = arrival
        self._queue.append((arrival, list(command)))
        return arrival

    def state(self) -> tuple[list[float], list[tuple[float, list[float]]], float]:
        """The command acted on, the ones in flight as ``(arrival, command)`` in order, and
        the last arrival time: what :meth:`set_state` takes back (for :mod:`.batch`)."""
        return self.active, list(self._queue), self._last_arrival

    def set_state(self, active: list[float], in_flight: list[tuple[float, list[float]]],
                  last_arrival: float) -> None:
        self.active = list(active)
        self._queue = collections.deque(in_flight)
        self._last_arrival = last_arrival

    def at(self, t: float) -> list[float]:
        """The command acted on at time ``t`` (delivering every one arrived by then)."""
        q = self._queue
        while q and q[0][0] <= t + 1e-9:
            self.active = q.popleft()[1]
        return self.active

    def send_and_split(self, t: float, command: list[float], dt: float, n: int
                       ) -> list[tuple[int, int, list[float]]]:
        """Send ``command`` at ``t``, then the ``n`` physics steps of ``dt`` from ``t`` as
        ``(first, count, command)`` runs, each under the command the autopilot holds from
        its first step on."""
        self.send(t, command)
        runs: list[tuple[int, int, list[float]]] = []
        for k in range(n):
            cmd = self.at(t + k * dt)
            if runs and cmd is runs[-1][2]:
                runs[-1] = (runs[-1][0], runs[-1][1] + 1, cmd)
            else:
                runs.append((k, 1, cmd))
        return runs
