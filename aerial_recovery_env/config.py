"""Configuration: the child's physical parameters and the named scenarios.

Everything is a frozen dataclass. Each field carries its unit, its allowed range and its source
in the field metadata, so one validator (:func:`validate`) checks every setting and names the
offending one. Units are SI (m, s, rad, N, kg, rad/s) as the design document asks
(``docs/design.md``, "Frames and units").

Scenarios are flat on purpose: every field is a keyword override of
``gymnasium.make("AerialRecovery-v0", scenario=NAME, **overrides)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from .names import did_you_mean

GRAVITY = 9.81
"""Gravitational acceleration (m/s^2)."""


def _f(default: Any, unit: str, lo: float | None = None, hi: float | None = None,
       doc: str = "", choices: tuple[Any, ...] | None = None, length: int | None = None) -> Any:
    meta = {"unit": unit, "range": (lo, hi), "doc": doc, "choices": choices, "length": length}
    if isinstance(default, (list, tuple)):
        return field(default=tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class QuadrotorParams:
    """The child quadrotor (design document, "The child").

    Rotors in X configuration, numbered front-left, front-right, rear-right, rear-left (FLU
    body frame). Front-left and rear-right spin clockwise seen from above, so their reaction
    torque on the airframe is +z (``spin = +1``); the other two spin anticlockwise.
    """

    mass: float = _f(1.0, "kg", 0.2, 5.0, "mass, paper Table 3")
    inertia: tuple[float, float, float] = _f((0.0291, 0.0291, 0.0552), "kg m^2", 1e-4, 1.0,
                                             "principal inertia, paper Table 3", length=3)
    arm_length: float = _f(0.22, "m", 0.05, 1.0, "centre to rotor axis (assumption)")
    thrust_coefficient: float = _f(1.0e-5, "N/(rad/s)^2", 1e-7, 1e-3,
                                   "k_f; hover near 495 rad/s (inferred from paper Fig 20)")
    moment_ratio: float = _f(0.06, "m", 0.0, 0.5,
                             "k_m / k_f, yaw moment per newton of thrust (PX4 Iris value)")
    max_rotor_speed: float = _f(1100.0, "rad/s", 100.0, 5000.0, "saturation, paper Figs 20, 24")
    min_rotor_speed: float = _f(0.0, "rad/s", 0.0, 500.0, "lowest commanded rotor speed")
    motor_time_constant: float = _f(0.02, "s", 1e-3, 0.2, "first-order motor lag (assumption)")
    rotor_drag: tuple[float, float, float] = _f((0.45, 0.35, 0.0), "1/s", 0.0, 5.0,
                                                "mass-normalised rotor drag D, paper Table 2",
                                                length=3)
    half_extents: tuple[float, float, float] = _f((0.2, 0.2, 0.05), "m", 0.01, 1.0,
                                                  "collision box (rotor-disc envelope)", length=3)
    max_body_rate: tuple[float, float, float] = _f((6.0, 6.0, 3.0), "rad/s", 0.1, 30.0,
                                                   "body rate at ctbr action +-1", length=3)
    rate_kp: tuple[float, float, float] = _f((16.0, 16.0, 8.0), "1/s", 0.0, 200.0,
                                             "body-rate P gain (angular accel per rate error)",
                                             length=3)
    rate_ki: tuple[float, float, float] = _f((8.0, 8.0, 4.0), "1/s^2", 0.0, 500.0,
                                             "body-rate I gain", length=3)
    rate_integral_limit: float = _f(0.5, "rad", 0.0, 10.0, "anti-windup bound on the integral")
    rotor_radius: float = _f(0.127, "m", 0.02, 0.5,
                             "propeller radius (10 in), for ground effect and induced velocity")

    @property
    def max_rotor_thrust(self) -> float:
        """Thrust of one rotor at full speed (N)."""
        return self.thrust_coefficient * self.max_rotor_speed**2

    @property
    def max_thrust(self) -> float:
        """Collective thrust at full speed (N)."""
        return 4.0 * self.max_rotor_thrust

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed (rad/s) at which the four rotors carry the weight."""
        return math.sqrt(self.mass * GRAVITY / (4.0 * self.thrust_coefficient))


MOTHER_MODES = ["hover", "circling", "cruise"]
"""Allowed ``mother_mode`` values: the registry of mother motions
(:func:`aerial_recovery_env.mother.register_mother_motion` appends to it)."""
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
START_MODES = ("ground", "above_platform")
CAMERA_RENDERERS = ("planar", "tiny", "egl")
CAPTURE_RULES = ("lenient", "strict")


@dataclass(frozen=True)
class Scenario:
    """One mission: the mother's motion, the child's start, the sensors and the limits.

    Every field can be overridden by keyword when the environment is made. Ranges are checked
    by :func:`validate`; a value outside raises ``ValueError`` naming the field.
    """

    name: str = "custom"
    # --- the mother (design document, "The mother") ---
    mother_mode: str = _f("hover", "", choices=MOTHER_MODES,
                          doc="hover, circling, or cruise (straight and level from "
                              "mother_position along mother_heading)")
    mother_position: tuple[float, float, float] = _f(
        (13.0, 0.0, 4.0), "m", -500.0, 500.0, "hover point of the mother's CoG in W, paper 4.4.1",
        length=3)
    mother_speed: float = _f(11.5, "m/s", 0.0, 30.0, "circling ground speed, paper Table 3")
    mother_radius: float = _f(78.0, "m", 10.0, 1000.0, "circling radius about the W origin")
    mother_altitude: float = _f(8.0, "m", 2.0, 100.0, "circling altitude of the mother's CoG")
    mother_direction: int = _f(1, "", choices=(1, -1), doc="+1 anticlockwise seen from above")
    mother_heading: float = _f(0.0, "rad", -6.2832, 6.2832,
                               "cruise course, anticlockwise from W +x")
    mother_wander_position: float = _f(0.15, "m", 0.0, 2.0,
                                       "amplitude of the slow position wander (each axis)")
    mother_wander_attitude: float = _f(0.02, "rad", 0.0, 0.3,
                                       "amplitude of the slow roll/pitch/yaw wander")
    mother_wander_period: float = _f(12.0, "s", 1.0, 120.0, "typical period of the wander")
    platform_height: float = _f(0.30, "m", 0.05, 2.0,
                                "landing surface above the mother's CoG, along its z axis")
    platform_size: float = _f(2.0, "m", 0.5, 5.0, "side of the square platform, paper 1.3")
    platform_rim: float = _f(0.08, "m", 0.0, 0.5, "height of the rim around the platform")
    # --- the child's start ---
    start_mode: str = _f("ground", "", choices=START_MODES,
                         doc="ground: take off from child_start; above_platform: start at the "
                             "safe height over the platform, velocity matched")
    child_start: tuple[float, float, float] = _f(
        (0.0, 0.0, 0.0), "m", -500.0, 500.0,
        "ground: take-off point in W (z=0 rests on the ground); above_platform: offset in W "
        "from the point at the safe height over the platform", length=3)
    start_jitter: float = _f(0.0, "m", 0.0, 5.0,
                             "std of a random horizontal start offset (and 0.1x that in m/s)")
    safe_height: float = _f(2.5, "m", 0.5, 20.0, "hold height over the platform, paper 4.4")
    # --- rates and limits ---
    time_limit: float = _f(60.0, "s", 0.1, 3600.0, "episode length before truncation")
    physics_hz: int = _f(500, "Hz", 100, 5000, "physics and inner rate-loop rate")
    control_hz: int = _f(100, "Hz", 10, 1000, "agent / outer-loop rate")
    free_flight: bool = _f(True, "", choices=(True, False),
                           doc="integrate the child in the compiled physics step while no "
                               "contact is possible, PyBullet only near the ground and the "
                               "mother (False: PyBullet every physics step: the same integrator, "
                               "paths equal to rounding, ~1e-11 m over 2 s; slower)")
    capture_radius: float = _f(1.0, "m", 0.05, 2.5,
                               "capture zone half-width in platform x and y, paper Table 1")
    capture_height: float = _f(0.1, "m", 0.01, 0.5,
                               "capture tolerance of the CoG height over its resting height")
    touchdown_speed_limit: float = _f(0.5, "m/s", 0.05, 5.0,
                                      "largest relative speed at first contact for a capture")
    capture_rule: str = _f("strict", "", choices=CAPTURE_RULES,
                           doc="lenient: judged at the first contact, CoG height window; "
                               "strict: the whole airframe inside the rim on the floor, every "
                               "contact under the speed limit, settled before the magnet "
                               "holds (see aerial_recovery_env.outcome)")
    max_separation: float = _f(150.0, "m", 5.0, 5000.0,
                               "horizontal distance from the platform beyond which the child "
                               "is out of bounds")
    ceiling: float = _f(60.0, "m", 5.0, 1000.0, "altitude above which the child is out of bounds")
    # --- air (see aerial_recovery_env.wind) ---
    wind_velocity: tuple[float, float, float] = _f((0.0, 0.0, 0.0), "m/s", -30.0, 30.0,
                                                   "steady wind in W (added to wind_speed)",
                                                   length=3)
    wind_speed: float = _f(0.0, "m/s", 0.0, 30.0, "steady horizontal wind speed")
    wind_direction: float = _f(0.0, "rad", -6.2832, 6.2832,
                               "direction the wind blows toward, anticlockwise from W +x")
    turbulence: str = _f("none", "", choices=TURBULENCE_LEVELS,
                         doc="Dryden intensity (MIL-F-8785C low altitude: W20 = 15 / 30 / 45 kt)")
    wake_speed: float = _f(0.0, "m/s", 0.0, 10.0,
                           "downwash over the platform centre at its surface (0 = off)")
    ground_effect: bool = _f(False, "", choices=(True, False),
                             doc="Cheeseman-Bennett thrust gain near the platform and ground")
    inflow_thrust_gain: float = _f(0.0, "", 0.0, 2.0,
                                   "kappa: thrust loss per unit axial inflow / hover induced "
                                   "velocity (0 = the paper's model)")
    mother_gust_response: tuple[float, float] = _f(
        (0.0, 0.0), "1/s", 0.0, 10.0,
        "the mother's acceleration per m/s of gust (horizontal, vertical); 0 = she ignores it",
        length=2)
    mother_autopilot_bandwidth: float = _f(1.5, "rad/s", 0.1, 20.0,
                                           "natural frequency of her path-holding loop")
    # --- own navigation (design document, "Sensors") ---
    nav_position_noise: float = _f(0.05, "m", 0.0, 5.0,
                                   "std of the fast (0.5 s correlated) position error")
    nav_position_bias: float = _f(0.15, "m", 0.0, 10.0, "std of the slow GPS drift, each axis")
    nav_bias_time: float = _f(60.0, "s", 1.0, 3600.0, "correlation time of the GPS drift")
    nav_velocity_noise: float = _f(0.05, "m/s", 0.0, 2.0, "std of the velocity error")
    nav_attitude_noise: float = _f(0.0087, "rad", 0.0, 0.2, "std of the attitude error (0.5 deg)")
    nav_rate_noise: float = _f(0.01, "rad/s", 0.0, 1.0, "std of the gyro error")
    # --- the onboard computer to the autopilot ---
    command_latency: float = _f(0.02, "s", 0.0, 0.5,
                                "time from an action to the autopilot acting on it (the "
                                "offboard setpoint link over MAVROS/MAVLink; design document, "
                                "\"Imperfections\"); 0 = the ideal loop")
    command_jitter: float = _f(0.005, "s", 0.0, 0.5,
                               "std of an extra, half-normal delay of each command (delivery "
                               "stays in order)")
    # --- the vehicle flown against the nominal one (see aerial_recovery_env.plant) ---
    plant_mass_spread: float = _f(0.03, "", 0.0, 0.3,
                                  "relative std of the mass (inertia scaled with it); "
                                  "0 = the nominal vehicle")
    plant_drag_spread: float = _f(0.2, "", 0.0, 0.3,
                                  "relative std of each rotor-drag coefficient")
    plant_motor_spread: float = _f(0.1, "", 0.0, 0.3,
                                   "relative std of the motor time constant")
    plant_thrust_spread: float = _f(0.03, "", 0.0, 0.3,
                                    "relative std of each rotor's thrust coefficient")
    # --- the autopilot's gyro (what its rate loop reads) ---
    gyro_noise_density: float = _f(6.6e-5, "rad/s/sqrt(Hz)", 0.0, 0.1,
                                   "white rate noise of the rate loop's gyro; 0 = the true rate")
    gyro_bias: float = _f(0.005, "rad/s", 0.0, 0.5,
                          "std of each axis' gyro bias at the start of an episode")
    gyro_bias_walk: float = _f(3e-4, "rad/s/sqrt(s)", 0.0, 0.1,
                               "random walk of the gyro bias")
    gyro_cutoff: float = _f(30.0, "Hz", 0.0, 500.0,
                            "first-order low-pass of the rate loop's gyro (PX4 "
                            "IMU_GYRO_CUTOFF); 0 = unfiltered")
    # --- radio link from the mother ---
    radio_rate_hz: float = _f(20.0, "Hz", 1.0, 200.0, "message rate")
    radio_latency: float = _f(0.05, "s", 0.0, 1.0, "age of a message when it arrives")
    radio_loss: float = _f(0.02, "", 0.0, 0.99, "fraction of messages lost at random")
    radio_jitter: float = _f(0.0, "s", 0.0, 1.0,
                             "std of an extra, half-normal delay (delivery stays in order)")
    radio_burst_rate: float = _f(0.0, "1/s", 0.0, 10.0, "rate at which loss bursts start")
    radio_burst_duration: float = _f(0.5, "s", 0.01, 30.0, "mean length of a loss burst")
    radio_outage_start: float = _f(0.0, "s", 0.0, 3600.0, "start of a total outage")
    radio_outage_duration: float = _f(0.0, "s", 0.0, 3600.0,
                                      "length of the outage (0 = none)")
    mother_gps_noise: float = _f(0.05, "m", 0.0, 5.0, "std of the mother's fast position error")
    mother_gps_bias: float = _f(0.15, "m", 0.0, 10.0, "std of the mother's slow GPS drift")
    mother_velocity_noise: float = _f(0.05, "m/s", 0.0, 2.0, "std of the mother's velocity error")
    # --- downward camera and tag detector (design document, "Sensors") ---
    camera: bool = _f(True, "", choices=(True, False),
                      doc="render the downward camera and run the tag detector")
    camera_rate_hz: float = _f(30.0, "Hz", 1.0, 200.0, "frame rate")
    camera_resolution: int = _f(256, "px", 64, 1024,
                                "side of the square full-resolution image the detector reads")
    camera_fov: float = _f(1.5708, "rad", 0.3, 2.6, "horizontal field of view (90 deg)")
    camera_renderer: str = _f("planar", "", choices=CAMERA_RENDERERS,
                              doc="planar (fast CPU renderer of the same scene), tiny "
                                  "(PyBullet TinyRenderer) or egl (PyBullet OpenGL, needs a GPU)")
    camera_noise: float = _f(2.0, "grey levels", 0.0, 50.0, "std of Gaussian pixel noise")
    camera_exposure_time: float = _f(0.004, "s", 0.0, 0.05,
                                     "exposure; motion blur = image motion during it")
    camera_dropout: float = _f(0.0, "", 0.0, 1.0, "probability that a frame is lost")
    camera_roi: bool = _f(True, "", choices=(True, False),
                          doc="search for the tag only around the last frame's tags (the "
                              "whole frame when that finds none), find quads at half size "
                              "when the tag is large in the frame, and detect nothing where "
                              "the platform cannot be in view (False: the whole frame at "
                              "full size, every frame)")
    vision_latency: float = _f(0.05, "s", 0.0, 0.5,
                               "time from a frame's exposure until its tag fix is available "
                               "(detection and pose on the onboard computer); the fix keeps "
                               "the exposure's time stamp. 0 = instant (the ideal loop)")
    camera_exposure_variation: float = _f(0.0, "", 0.0, 1.0,
                                          "std of log exposure (auto-exposure wander, 2 s "
                                          "correlated): scales brightness and blur")
    # --- domain randomisation ---
    randomize: bool = _f(False, "", choices=(True, False),
                         doc="draw the mother motion, wind, sensor noise, child mass and drag "
                             "per episode from RANDOMIZATION")
    image_size: int = _f(96, "px", 16, 512, "side of the grayscale image in the vision observation")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return self.physics_hz // self.control_hz

    @property
    def max_episode_steps(self) -> int:
        """Control steps in ``time_limit``."""
        return max(1, int(round(self.time_limit * self.control_hz)))

    @property
    def bank_angle(self) -> float:
        """Bank (rad) of a coordinated turn at the circling speed and radius."""
        return math.atan(self.mother_speed**2 / (GRAVITY * self.mother_radius))


def validate(obj: Any) -> None:
    """Check every field of a config dataclass against its metadata; raise ``ValueError``."""
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        meta = f.metadata
        if not meta:
            continue
        value = getattr(obj, f.name)
        choices = meta.get("choices")
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        if choices is not None:
            if value not in choices or isinstance(value, bool) != isinstance(choices[0], bool):
                raise ValueError(f"{cls}.{f.name}={value!r} is not allowed; choose one of "
                                 f"{', '.join(repr(c) for c in choices)}")
            continue
        length = meta.get("length")
        values = value if length is not None else (value,)
        if length is not None and (not isinstance(value, tuple) or len(value) != length):
            raise ValueError(f"{cls}.{f.name} must be {length} numbers ({meta['unit']}), "
                             f"got {value!r}")
        lo, hi = meta["range"]
        for x in values:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ValueError(f"{cls}.{f.name} must be a finite number{unit}, got {x!r}")
            if (lo is not None and x < lo) or (hi is not None and x > hi):
                raise ValueError(f"{cls}.{f.name}={value!r} is outside the allowed range "
                                 f"[{lo}, {hi}]{unit}")
    if isinstance(obj, Scenario):
        if obj.physics_hz % obj.control_hz != 0:
            raise ValueError(f"Scenario.physics_hz={obj.physics_hz} must be a multiple of "
                             f"control_hz={obj.control_hz}")
        if obj.capture_radius > obj.platform_size / 2:
            raise ValueError(f"Scenario.capture_radius={obj.capture_radius} m must lie within "
                             f"the platform (at most platform_size/2 = {obj.platform_size / 2} m)")


_GROUND_HOVER = Scenario(name="hover", mother_mode="hover", time_limit=60.0)
_GROUND_CIRCLING = Scenario(name="circling", mother_mode="circling", time_limit=90.0)

_AIR = dict(ground_effect=True, inflow_thrust_gain=0.4)
"""The extended air model of the scenarios beyond the paper (see aerial_recovery_env.wind)."""

SCENARIOS: dict[str, Scenario] = {
    "hover": _GROUND_HOVER,
    "circling": _GROUND_CIRCLING,
    "hover-terminal": dataclasses.replace(
        _GROUND_HOVER, name="hover-terminal", start_mode="above_platform", start_jitter=0.3,
        time_limit=30.0, max_separation=20.0),
    "circling-terminal": dataclasses.replace(
        _GROUND_CIRCLING, name="circling-terminal", start_mode="above_platform",
        start_jitter=0.3, time_limit=30.0, max_separation=20.0),
    "hover-gusty": dataclasses.replace(
        _GROUND_HOVER, name="hover-gusty", wind_speed=4.0, wind_direction=0.8,
        turbulence="moderate", wake_speed=1.2, mother_gust_response=(0.3, 0.3), **_AIR),
    "circling-gusty": dataclasses.replace(
        _GROUND_CIRCLING, name="circling-gusty", wind_speed=3.0, wind_direction=0.8,
        turbulence="moderate", wake_speed=0.3, mother_gust_response=(0.3, 1.0), **_AIR),
    "circling-fast": dataclasses.replace(
        _GROUND_CIRCLING, name="circling-fast", mother_speed=15.0, wake_speed=0.3, **_AIR),
    "cruise": dataclasses.replace(
        _GROUND_CIRCLING, name="cruise", mother_mode="cruise", mother_heading=0.0,
        mother_position=(-40.0, 10.0, 8.0), wake_speed=0.3, **_AIR),
    "randomized": dataclasses.replace(
        _GROUND_CIRCLING, name="randomized", randomize=True, mother_gust_response=(0.3, 0.6),
        **_AIR),
}
"""The named scenarios: the paper's two missions, their terminal-landing curricula, and the
disturbance suite beyond the paper (extended air model, wind, turbulence, other motions)."""


IMPERFECTIONS: dict[str, dict[str, Any]] = {
    "command latency": dict(command_latency=0.0, command_jitter=0.0),
    "rate-loop gyro": dict(gyro_noise_density=0.0, gyro_bias=0.0, gyro_bias_walk=0.0,
                           gyro_cutoff=0.0),
    "vision latency": dict(vision_latency=0.0),
    "model mismatch": dict(plant_mass_spread=0.0, plant_drag_spread=0.0,
                           plant_motor_spread=0.0, plant_thrust_spread=0.0),
    "strict capture": dict(capture_rule="lenient"),
}
"""The imperfections of a real loop, on by default (design document, "Imperfections"), each
with the overrides that switch it off."""
IDEAL_LOOP: dict[str, Any] = {k: v for off in IMPERFECTIONS.values() for k, v in off.items()}
"""The overrides that switch every imperfection off: the ideal loop (the simulated child is
exactly the nominal model, no lag, the lenient capture rule)."""


def _coerce(f: dataclasses.Field, value: Any) -> Any:
    if f.metadata.get("length") is not None:
        try:
            return tuple(float(x) for x in value)
        except TypeError:
            raise ValueError(f"Scenario.{f.name} must be {f.metadata['length']} numbers "
                             f"({f.metadata['unit']}), got {value!r}") from None
    if f.type in ("int",) and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def make_scenario(name: str | Scenario = "hover", **overrides: Any) -> Scenario:
    """The named scenario with keyword overrides applied and validated.

    Raises ``ValueError`` for an unknown scenario, an unknown override or a value out of range.
    """
    if isinstance(name, Scenario):
        base = name
    else:
        if name not in SCENARIOS:
            raise ValueError(f"unknown scenario {name!r}{did_you_mean(name, SCENARIOS) or '.'}"
                             f" Choose one of {', '.join(SCENARIOS)}")
        base = SCENARIOS[name]
    fields = {f.name: f for f in dataclasses.fields(Scenario)}
    unknown = sorted(set(overrides) - set(fields) - {"name"})
    if unknown:
        raise ValueError(f"unknown scenario setting(s) {', '.join(unknown)}"
                         f"{''.join(did_you_mean(u, fields) for u in unknown)} (aerial-recovery"
                         f" scenarios --settings lists all {len(fields) - 1}, units and ranges)")
    coerced = {k: _coerce(fields[k], v) for k, v in overrides.items()}
    scenario = dataclasses.replace(base, **coerced)
    validate(scenario)
    return scenario
