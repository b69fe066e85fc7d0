"""How an episode ends: the capture rules, the crash rules and the arena's bounds.

Plain NumPy, no PyBullet: the environment hands :class:`TouchdownJudge` what the simulator
says (which bodies the child touches, its pose and velocity, the platform's pose), so each
rule is testable on numbers. The rules (design document, section "Outcomes"):

* a contact with the mother's airframe is ``crashed_mother``; with the ground, once the child
  has been airborne, ``crashed_ground`` (also when it falls through the ground plane);
* the first platform contact fixes the touchdown speed (relative to the platform's material
  point under the CoG); above ``touchdown_speed_limit`` it is a ``hard_landing``;
* a platform contact with the CoG outside the capture zone (``capture_radius`` in x and y of
  the platform frame) is ``crashed_platform``; inside it, with the CoG within
  ``capture_height`` of its resting height and the tilt under :data:`MAX_CAPTURE_TILT`, the
  electromagnet holds the child: ``captured``; in contact for :data:`PLATFORM_CONTACT_TIMEOUT`
  without that, ``crashed_platform``;
* ``capture_rule="strict"`` (:meth:`TouchdownJudge.platform_contact`): the lenient rules
  admit a child resting on the 0.08 m rim (its CoG 0.135 m over the floor is inside the
  0.1 m window) and judge only the first contact's speed. Under the strict rule every
  contact onset (bounces included) must be under the speed limit (the reported touchdown
  speed is the fastest of them); a platform contact while the airframe's footprint (the
  rotor-disc envelope, tilted) crosses the rim's inner edge is a rotor strike on the rim,
  ``crashed_platform``; the magnet holds once the child's lowest point is within
  ``capture_height`` of the floor, tilted under :data:`MAX_CAPTURE_TILT`, and it has stayed
  slower than :data:`SETTLE_SPEED` relative to the platform for :data:`SETTLE_TIME`. A child
  that keeps thrust on may slide in the airflow of forward flight and not settle: a real
  autopilot's land detector idles the motors at touchdown;
* further than ``max_separation`` from the platform horizontally or above ``ceiling``:
  ``out_of_bounds``; ``timeout`` (a truncation) is the environment's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import flight
from .config import GRAVITY, Scenario
from .geometry import mother_extent
from .mother import MotherState

FloatArray = NDArray[np.float64]

OUTCOMES = ("captured", "crashed_ground", "crashed_platform", "crashed_mother", "hard_landing",
            "out_of_bounds", "timeout")
AIRBORNE_HEIGHT = 0.3
"""CoG height (m) over its resting height above which the child counts as airborne."""
MAX_CAPTURE_TILT = math.radians(45.0)
"""Largest tilt (rad) of the child relative to the platform at which the magnet holds it.
At 11.5 m/s airspeed the child flies about 30 deg nose-down relative to the platform to hold
off the rotor drag, and touches down so; the 0.1 m height window is the binding limit (it
admits about 33 deg for the 0.4 m x 0.1 m airframe). This bound only rules out a child on
its side or upside down."""
PLATFORM_CONTACT_TIMEOUT = 2.0
"""Seconds in contact with the platform without meeting the capture conditions before the
touchdown counts as a failed (off-zone) landing."""
SETTLE_TIME = 0.1
"""Seconds on the floor, settled, before the strict rule's magnet holds (s)."""
SETTLE_SPEED = 0.1
"""Relative speed (m/s) under which a child on the floor counts as settled (strict rule)."""
RIM_TOUCH_TOLERANCE = 0.002
"""How far (m) the airframe's footprint may reach past the rim's inner edge (it rests
against the wall) before the strict rule counts a rotor strike on the rim."""
GROUND_FLOOR = -1.0
"""CoG height (m) below which the child has numerically passed through the ground."""


class TouchdownJudge:
    """The outcome of one episode, decided contact by contact."""

    def __init__(self, scenario: Scenario, rest_height: float, physics_dt: float,
                 half_extents: tuple[float, float, float] | None = None) -> None:
        self.scenario = scenario
        self.rest_height = rest_height
        self.physics_dt = physics_dt
        self.half_extents = np.asarray(half_extents if half_extents is not None
                                       else (rest_height, rest_height, rest_height))
        """The airframe's collision box half sizes (m), for the strict rule's footprint."""
        self.reset(airborne=False)

    def final_info(self) -> dict[str, Any]:
        """The end-of-episode ``info`` entries (an episode still on at the time limit:
        ``timeout``)."""
        outcome = self.outcome or "timeout"
        return {"is_success": outcome == "captured", "outcome": outcome,
                "landing_error_m": self.landing_error,
                "touchdown_speed_mps": self.touchdown_speed}

    def reset(self, airborne: bool, scenario: Scenario | None = None) -> None:
        if scenario is not None:
            self.scenario = scenario
        self.outcome: str | None = None
        self.touchdown_speed = math.nan
        self.landing_error = math.nan
        self.contact_time = 0.0
        self.airborne = airborne
        self.strict = self.scenario.capture_rule == "strict"
        self.touching = False
        """Strict rule: in platform contact at the last judged physics step."""
        self.settled_time = 0.0

    def is_airborne_height(self, z: float) -> bool:
        return z > self.rest_height + AIRBORNE_HEIGHT

    @property
    def failed(self) -> bool:
        return self.outcome is not None and self.outcome != "captured"

    def contacts(self, kinds: set[str]) -> bool:
        """Judge the bodies touched (``ground``, ``platform``, ``airframe``; possibly none).
        True when a platform contact remains to be judged by :meth:`platform_contact`."""
        if self.touching and "platform" not in kinds:
            self.contact_lost()
        if "airframe" in kinds:
            self.outcome = "crashed_mother"
            return False
        if "ground" in kinds and self.airborne:
            self.outcome = "crashed_ground"
            return False
        return "platform" in kinds and self.outcome != "captured"

    def platform_contact(self, p: FloatArray, r_wb: FloatArray, vel_before: FloatArray,
                         p_wp: FloatArray, r_wp: FloatArray, v_wp: FloatArray,
                         w_wp: FloatArray) -> None:
        """Judge a platform contact: CoG ``p``, attitude ``r_wb``, velocity before the step,
        and the platform frame's origin, R_WP, velocity and angular velocity (all W)."""
        sc = self.scenario
        # the lenient rule judges the speed of the first contact, the strict one every onset
        onset = not self.touching if self.strict else math.isnan(self.touchdown_speed)
        speed = math.nan
        if onset or self.strict:
            v_rel = np.asarray(vel_before) - (v_wp + np.cross(w_wp, p - p_wp))
            speed = float(np.linalg.norm(v_rel))
        if onset:
            self.touching = self.strict
            if math.isnan(self.touchdown_speed) or speed > self.touchdown_speed:
                self.touchdown_speed = speed
            if speed > sc.touchdown_speed_limit:
                self.outcome = "hard_landing"
                return
        rel = r_wp.T @ (p - p_wp)  # CoG in the platform frame
        if abs(rel[0]) > sc.capture_radius or abs(rel[1]) > sc.capture_radius:
            self.outcome = "crashed_platform"
            return
        r_pb = r_wp.T @ r_wb
        tilt = math.acos(max(-1.0, min(1.0, float(r_pb[2, 2]))))
        if self.strict:
            extent = np.abs(r_pb) @ self.half_extents  # the tilted box's half sizes along P
            reach = 0.5 * sc.platform_size + RIM_TOUCH_TOLERANCE
            if abs(rel[0]) + extent[0] > reach or abs(rel[1]) + extent[1] > reach:
                # the rotor-disc envelope crosses the rim's inner edge: a rotor strikes it
                self.outcome = "crashed_platform"
                return
            holds = (rel[2] - extent[2] <= sc.capture_height and tilt <= MAX_CAPTURE_TILT
                     and speed <= SETTLE_SPEED)
            self.settled_time = self.settled_time + self.physics_dt if holds else 0.0
            holds = holds and self.settled_time >= SETTLE_TIME - 1e-12
        else:
            holds = (abs(rel[2] - self.rest_height) <= sc.capture_height
                     and tilt <= MAX_CAPTURE_TILT)
        if holds:
            self.outcome = "captured"
            self.landing_error = float(math.hypot(rel[0], rel[1]))
            return
        self.contact_time += self.physics_dt
        if self.contact_time > PLATFORM_CONTACT_TIMEOUT:
            self.outcome = "crashed_platform"

    def contact_lost(self) -> None:
        """No platform contact this physics step (the strict rule's next one is an onset)."""
        self.touching = False
        self.settled_time = 0.0

    def bounds(self, p: FloatArray, platform_position: FloatArray) -> None:
        """Leaving the arena, or falling through the ground (numerically lost)."""
        sc = self.scenario
        d = p - platform_position
        if math.hypot(d[0], d[1]) > sc.max_separation or p[2] > sc.ceiling:
            self.outcome = "out_of_bounds"
        elif p[2] < GROUND_FLOOR:
            self.outcome = "crashed_ground"


NEAR_HEIGHT = 0.4
"""Height (m) of the CoG over its resting height, on the ground or over the platform plane,
below which contacts are checked every physics step."""
NEAR_DISTANCE = 1.0
"""Horizontal distance (m) beyond the platform size from its centre within which the
mother's contacts are checked."""
FREE_SLACK = 0.005
"""Extra clearance (m) on the contact-zone test (the mother's turn over a physics step moves
her platform's edge by under a millimetre)."""
CONTACT_CLEARANCE = 0.02
"""Gap (m) the child's box must keep from every surface for a physics step to count as
free: Bullet reports contact points up to about 1 cm before touching (a level box 5 mm over
the ground or the plate has one, at 10 mm none; over the rim, at 5 mm none; measured), and
the judge counts any point as a contact."""


class ContactZone:
    """Where a physics step cannot touch anything (design document, "Speed"), so the
    compiled step may integrate it without PyBullet: the lowest point of the child's box
    stays ``CONTACT_CLEARANCE`` above the ground, and either that far above the platform's
    rim height over the platform plane (every part of the mother lies below it) or the CoG
    stays outside the sphere that holds the mother's shape plus the child's. In between the
    judge would find no contact point, so its rules are idle there, as they are here."""

    def __init__(self, sc: Scenario, flown: Any, rest_height: float, dt: float) -> None:
        half = tuple(float(h) for h in flown.half_extents)
        child_r = math.sqrt(sum(h * h for h in half))
        self.near_h = rest_height + NEAR_HEIGHT
        """Contacts are checked below this CoG height over the ground or the platform."""
        self.near_r = sc.platform_size + NEAR_DISTANCE
        """... and within this horizontal distance of the platform centre (m)."""
        self.dt = dt
        # the most the child's speed can change over a control step: full thrust, with
        # ground effect and inflow at their caps, plus gravity
        acc = 2.0 * flown.max_thrust / flown.mass + 2.0 * GRAVITY
        self.array = np.array([*half, child_r, sc.platform_rim,
                               mother_extent(sc) + child_r + CONTACT_CLEARANCE, acc,
                               CONTACT_CLEARANCE, FREE_SLACK])
        """The constants the compiled step checks before each physics step
        (:func:`aerial_recovery_env.flight.contact_possible`)."""

    def possible(self, count: int, pos: tuple, quat: tuple, vel: tuple, angw: tuple,
                 ms: MotherState) -> bool:
        """Whether the child could touch anything within ``count`` physics steps from its
        state (PyBullet's tuples, W), the mother in state ``ms`` at their start (the
        compiled step's test, for a span of ``count`` steps)."""
        step = np.zeros(flight.STEP_SIZE)
        step[flight.S_PX:flight.S_PZ + 1] = ms.platform_position
        step[flight.S_VX:flight.S_VZ + 1] = ms.platform_velocity
        step[flight.S_XX:flight.S_ZZ + 1] = ms.rotation.T.reshape(-1)
        body = np.array([*pos, *quat, *vel, *angw], dtype=float)
        return flight.contact_possible(body, self.array, step, 0.0, count * self.dt)
