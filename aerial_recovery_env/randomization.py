"""Domain randomisation: a fresh mission per episode (``Scenario.randomize``).

Each episode draws, from its own generator, the settings below and leaves every other field
of the scenario as it is. The ranges are ours: wide enough to cover the paper's two missions
and the named disturbance scenarios, narrow enough that the reference pipeline, tuned for
the nominal vehicle, should still land (see the README's scenario table for its score).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .config import QuadrotorParams, Scenario, validate
from .plant import scale_mass

RANDOMIZATION: dict[str, Any] = {
    "mother_mode": ("hover", "circling", "cruise"),   # equally likely
    "mother_speed": (8.0, 15.0),                      # m/s, circling and cruise
    "mother_radius": (60.0, 120.0),                   # m, circling
    "mother_direction": (1, -1),
    "cruise_lateral_offset": (-15.0, 15.0),           # m, where she passes the start
    "wind_speed": (0.0, 6.0),                         # m/s, any direction
    "turbulence": (("none", 0.4), ("light", 0.4), ("moderate", 0.2)),
    "wake_speed_hover": (0.6, 1.8),                   # m/s
    "wake_speed_forward": (0.15, 0.45),               # m/s
    "sensor_noise_scale": (0.5, 2.0),                 # x every nav and mother-GPS std
    "radio_latency": (0.02, 0.15),                    # s
    "radio_loss": (0.0, 0.1),
    "child_mass_scale": (0.85, 1.15),
    "child_drag_scale": (0.7, 1.3),
}
"""The randomised settings and their uniform ranges (or choices)."""

_NOISE_FIELDS = ("nav_position_noise", "nav_position_bias", "nav_velocity_noise",
                 "nav_attitude_noise", "nav_rate_noise", "mother_gps_noise", "mother_gps_bias",
                 "mother_velocity_noise")


def randomize(base: Scenario, child: QuadrotorParams, rng: np.random.Generator
              ) -> tuple[Scenario, QuadrotorParams]:
    """One episode's scenario and child drawn around ``base`` and ``child`` (the inertia
    scaled with the mass). The drawn child is the vehicle flown; a policy knows only
    ``child``, the nominal one."""
    r = RANDOMIZATION
    u = rng.uniform
    mode = str(rng.choice(r["mother_mode"]))
    kw: dict[str, Any] = {"mother_mode": mode, "randomize": False}
    if mode in ("circling", "cruise"):
        kw["mother_speed"] = float(u(*r["mother_speed"]))
        kw["wake_speed"] = float(u(*r["wake_speed_forward"]))
    else:
        kw["wake_speed"] = float(u(*r["wake_speed_hover"]))
    if mode == "circling":
        kw["mother_radius"] = float(u(*r["mother_radius"]))
        kw["mother_direction"] = int(rng.choice(r["mother_direction"]))
    if mode == "cruise":
        heading = float(u(-math.pi, math.pi))
        lateral = float(u(*r["cruise_lateral_offset"]))
        # start 40 m behind the take-off point, passing it ``lateral`` metres aside
        ch, sh = math.cos(heading), math.sin(heading)
        kw["mother_heading"] = heading
        kw["mother_position"] = (-40.0 * ch - lateral * sh, -40.0 * sh + lateral * ch,
                                 base.mother_altitude)
    kw["wind_speed"] = float(u(*r["wind_speed"]))
    kw["wind_direction"] = float(u(-math.pi, math.pi))
    levels, probs = zip(*r["turbulence"])
    kw["turbulence"] = str(rng.choice(levels, p=probs))
    scale = float(u(*r["sensor_noise_scale"]))
    for name in _NOISE_FIELDS:
        kw[name] = getattr(base, name) * scale
    kw["radio_latency"] = float(u(*r["radio_latency"]))
    kw["radio_loss"] = float(u(*r["radio_loss"]))
    scenario = dataclasses.replace(base, **kw)
    validate(scenario)
    m = float(u(*r["child_mass_scale"]))
    d = float(u(*r["child_drag_scale"]))
    params = dataclasses.replace(scale_mass(child, m),
                                 rotor_drag=tuple(x * d for x in child.rotor_drag))
    validate(params)
    return scenario, params
