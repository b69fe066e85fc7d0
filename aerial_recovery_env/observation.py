"""Observation layouts: named, scaled fields of a flat ``float32`` vector.

The ``state`` layout is made of the registered sensors' fields
(:data:`aerial_recovery_env.sensors.STATE_LAYOUT`); the ``privileged`` one is here, with
:func:`privileged_values`, which reads the true state.

A layout lists its fields once (name, size, scale, bound, unit, meaning). :meth:`encode` turns
SI values into the scaled vector the agent sees (value / scale, clipped to +-bound);
:meth:`decode` turns a vector back into SI values by name. The reference pipeline uses
:meth:`decode`, so it reads the same documented layout an agent does and never an index.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray


@dataclass(frozen=True)
class ObsField:
    name: str
    size: int
    scale: float
    """The vector holds ``value / scale``."""
    bound: float
    """The scaled value is clipped to ``[-bound, bound]`` (``[0, bound]`` if ``nonneg``)."""
    unit: str
    doc: str
    nonneg: bool = False


class ObsLayout:
    """A flat observation vector made of named fields."""

    def __init__(self, fields: list[ObsField]) -> None:
        self.fields = list(fields)
        self.slices: dict[str, slice] = {}
        start = 0
        for f in self.fields:
            self.slices[f.name] = slice(start, start + f.size)
            start += f.size
        self.size = start
        lo, hi, scale = [], [], []
        for f in self.fields:
            lo += [0.0 if f.nonneg else -f.bound] * f.size
            hi += [f.bound] * f.size
            scale += [f.scale] * f.size
        self.low = np.asarray(lo, dtype=np.float32)
        self.high = np.asarray(hi, dtype=np.float32)
        self._scale = np.asarray(scale, dtype=np.float64)
        self._inv_scale = 1.0 / self._scale
        self._low64 = self.low.astype(np.float64)
        self._high64 = self.high.astype(np.float64)
        self._sizes = [(f.name, f.size) for f in self.fields]

    def si_scale(self) -> NDArray[np.float64]:
        """What :meth:`si` multiplies the observation vector by, as a float64 copy."""
        return self._scale.copy()

    def check_size(self, obs: NDArray) -> None:
        """Raise where the vector's last axis is not this layout's size."""
        if obs.shape[-1] != self.size:
            raise ValueError(f"observation has {obs.shape[-1]} entries, this layout has "
                             f"{self.size}")

    def scaled_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                     NDArray[np.float64]]:
        """What :meth:`encode` multiplies by and clips to, as float64 copies: ``1 / scale``,
        the lower and the upper bounds."""
        return self._inv_scale.copy(), self._low64.copy(), self._high64.copy()

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    def space(self) -> spaces.Box:
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def encode(self, values: dict[str, NDArray | float]) -> NDArray[np.float32]:
        """Scaled, clipped ``float32`` vector from SI values keyed by field name."""
        flat: list[float] = []
        for name, size in self._sizes:  # a list of floats: cheaper than slice assignments
            v = values[name]
            if isinstance(v, np.ndarray) and v.shape == (size,):
                flat.extend(v.tolist())
            elif size == 1 and isinstance(v, float):
                flat.append(v)
            else:  # anything else as a slice assignment would take it (or its error)
                flat.extend(np.broadcast_to(np.asarray(v, dtype=np.float64), (size,)).tolist())
        raw = np.array(flat, dtype=np.float64)
        np.multiply(raw, self._inv_scale, out=raw)
        # clip as maximum then minimum: the same values as np.clip, a quarter of its cost
        np.minimum(np.maximum(raw, self._low64, out=raw), self._high64, out=raw)
        return raw.astype(np.float32)

    def decode(self, obs: NDArray) -> dict[str, NDArray[np.float64]]:
        """SI values by field name from one observation vector (or a batch, last axis)."""
        si = self.si(obs)  # one product, then views (cheaper than one per field)
        return {name: si[..., sl] for name, sl in self.slices.items()}

    def si(self, obs: NDArray) -> NDArray[np.float64]:
        """The observation vector (or a batch, last axis) in SI units, float64: what
        :meth:`decode` slices."""
        x = np.asarray(obs, dtype=np.float64)
        self.check_size(x)
        return x * self._scale

    def table(self) -> str:
        """Markdown table of the fields, for the README and docstrings."""
        rows = ["| field | size | unit | scale | bound | meaning |",
                "| --- | --- | --- | --- | --- | --- |"]
        for f in self.fields:
            b = f"[0, {f.bound:g}]" if f.nonneg else f"+-{f.bound:g}"
            rows.append(f"| `{f.name}` | {f.size} | {f.unit} | 1/{f.scale:g} | {b} | {f.doc} |")
        return "\n".join(rows)


NO_MESSAGE_AGE = 10.0
"""Age (s) reported before any radio message (or tag detection) has arrived."""

PRIVILEGED_FIELDS = [
    ObsField("platform_relative_position", 3, 10.0, 100.0, "m",
             "true platform centre minus true child CoG, W"),
    ObsField("platform_relative_velocity", 3, 10.0, 10.0, "m/s",
             "true platform-centre velocity minus child velocity, W"),
    ObsField("rotation", 9, 1.0, 1.0, "", "true R_WB, row-major"),
    ObsField("body_rate", 3, 10.0, 10.0, "rad/s", "true omega_B"),
    ObsField("platform_normal", 3, 1.0, 1.0, "", "true platform z axis in W"),
    ObsField("rotor_speed", 4, 1000.0, 2.0, "rad/s", "true rotor speeds", nonneg=True),
    ObsField("last_action", 4, 1.0, 1.0, "", "the previous action, as clipped"),
]
"""Ground truth, for debugging and teacher policies only: not available on a real vehicle."""

PRIVILEGED_LAYOUT = ObsLayout(PRIVILEGED_FIELDS)


def privileged_values(truth: Any) -> dict[str, Any]:
    """The privileged observation's SI values from a :class:`~aerial_recovery_env.truth.Truth`."""
    ms = truth.mother
    return {
        "platform_relative_position": ms.platform_position - truth.position,
        "platform_relative_velocity": ms.platform_velocity - truth.velocity,
        "rotation": truth.rotation.reshape(-1),
        "body_rate": truth.body_rate,
        "platform_normal": ms.rotation[:, 2],
        "rotor_speed": np.asarray(truth.rotor_speeds),
        "last_action": truth.action,
    }


def _main() -> None:
    """Print the observation tables (the README's are these)."""
    from .sensors import STATE_LAYOUT

    print("state:\n" + STATE_LAYOUT.table() + "\n\nprivileged:\n" + PRIVILEGED_LAYOUT.table())


if __name__ == "__main__":
    _main()
