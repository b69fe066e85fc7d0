"""The child's sensors, behind one interface (:class:`~.base.Sensor`), and their registry.

Registered in this order, which is also the order of their fields in the ``state`` vector:
navigation (own GPS/IMU fusion), radio (the mother's broadcast state), last action, camera
(downward camera + AprilTag detector). A new sensor is one new file with a :class:`Sensor`
subclass and one :func:`register_sensor` call; its fields are appended to the state vector and
its random stream to the environment's streams.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..observation import ObsField, ObsLayout
from .action import LastAction
from .base import GaussMarkov, Sensor
from .camera import CameraSensor
from .navigation import FAST_ERROR_TIME, NavigationSensor, NavSolution
from .radio import RadioLink, RadioMessage

SENSORS: dict[str, type[Sensor]] = {}
"""Sensor classes by name, in registration order."""


def register_sensor(cls: type[Sensor]) -> type[Sensor]:
    """Add a sensor class (usable as a decorator); environments built afterwards have it."""
    if not cls.name:
        raise ValueError(f"sensor class {cls.__name__} has no name")
    if cls.name in SENSORS and SENSORS[cls.name] is not cls:
        raise ValueError(f"a sensor named {cls.name!r} is registered already")
    taken = {f.name for c in SENSORS.values() if c is not cls for f in c.FIELDS}
    clash = [f.name for f in cls.FIELDS if f.name in taken]
    if clash:
        raise ValueError(f"sensor {cls.name!r}: observation fields {clash} belong to another "
                         "sensor")
    SENSORS[cls.name] = cls
    return cls


for _cls in (NavigationSensor, RadioLink, LastAction, CameraSensor):
    register_sensor(_cls)


def state_fields() -> list[ObsField]:
    """The ``state`` observation's fields: every registered sensor's, in order."""
    return [f for cls in SENSORS.values() for f in cls.FIELDS]


def state_layout() -> ObsLayout:
    return ObsLayout(state_fields())


def observation_layout(observation: str, image_size: int) -> tuple[ObsLayout, Any]:
    """The layout of an observation mode's vector (``privileged``: the truth's) and its
    Gymnasium space (``vision``: a dict of that vector and the camera image)."""
    from gymnasium import spaces

    from ..observation import PRIVILEGED_LAYOUT

    layout = PRIVILEGED_LAYOUT if observation == "privileged" else state_layout()
    if observation != "vision":
        return layout, layout.space()
    return layout, spaces.Dict({"state": layout.space(), "image": spaces.Box(
        0, 255, shape=(image_size, image_size, 1), dtype=np.uint8)})


STATE_FIELDS = state_fields()
"""What the onboard computer has: no ground truth (the built-in sensors)."""
STATE_LAYOUT = ObsLayout(STATE_FIELDS)

__all__ = [
    "FAST_ERROR_TIME", "SENSORS", "STATE_FIELDS", "STATE_LAYOUT", "CameraSensor",
    "GaussMarkov", "LastAction", "NavSolution", "NavigationSensor", "RadioLink",
    "RadioMessage", "Sensor", "observation_layout", "register_sensor", "state_fields",
    "state_layout",
]
