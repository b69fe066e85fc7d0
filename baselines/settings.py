"""The reference pipeline's settings: what it knows of the vehicle and the mission, its
gains and thresholds; the named presets it starts from are in :mod:`baselines.presets`.

:meth:`PolicyConfig.from_env` reads only the environment's documented static configuration
(rates, safe height, platform offset, the child's nominal mass, thrust, rate limits and drag)
and picks the preset from what the scenario declares: ``"tracking-gust"`` when it declares
wind or turbulence or randomises (:func:`~baselines.presets.windy`), else ``"tracking"``.
``"paper"`` is the paper's pipeline exactly as it specifies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from .kalman import KalmanConfig
from .mpc import MPCConfig
from .presets import PRESETS, windy


@dataclass(frozen=True)
class PolicyConfig:
    """What the policy knows of the vehicle and the mission (static, documented)."""

    control_hz: float = 100.0
    safe_height: float = 2.5
    platform_height: float = 0.30
    """Landing surface above the mother's CoG (m)."""
    banked_platform: bool = False
    """Whether a radio message's mother position and velocity are carried to the platform of
    a mother banked to her turn (her lift axis along the specific force ``a + g`` of the
    filter's estimate; :meth:`~baselines.tracker.PlatformTracker.platform_offset`) rather than
    straight above her CoG (False, the paper's). On a 15 m/s circle of 50 m she banks 25
    deg, her platform sits 0.13 m inside her CoG's circle and runs 0.04 m/s slower than the
    velocity she sends."""
    rest_height: float = 0.05
    """Child CoG above the surface when landed (m)."""
    mass: float = 1.0
    max_thrust: float = 48.4
    max_body_rate: tuple[float, float, float] = (6.0, 6.0, 3.0)
    drag: tuple[float, float, float] = (0.45, 0.35, 0.0)
    camera: bool = True
    link_latency: float = 0.0
    """The command link's nominal latency (s), from an action to the autopilot acting on it:
    ``from_env`` reads the scenario's ``command_latency`` plus its jitter's mean."""
    lead_min_latency: float | None = None
    """The link latency (s) from which each command is aimed at the state the child will be
    in when it acts, ``link_latency`` ahead (:mod:`baselines.lead`): the controller is handed
    the state the commands in flight lead to and the reference that far along; None = never
    (the paper's), 0 = on any link with a latency. The default presets: 0.04, so the default
    20 ms link flies without it (:data:`~baselines.presets.TRACKING_SETTINGS`)."""
    # --- state machine ---
    takeoff_height: float = 1.5
    acquire_distance: float = 3.0
    """Horizontal distance (m, estimated) within which a fresh tag fix starts tracking."""
    steady_error: float = 0.3
    steady_speed: float = 0.5
    steady_time: float = 1.5
    steady_patience: float = 0.0
    """Seconds of tracking after which the steady test's speed bound is ``steady_speed_late``
    (0 = never, the paper's)."""
    steady_speed_late: float = 0.75
    descent_rate: float = 0.4
    """Descent of the reference relative to the platform (m/s) during landing ..."""
    final_descent_rate: float = 0.2
    """... and below ``final_height`` (m over the resting height), for a soft touchdown."""
    flare_height: float = 0.0
    """Estimated height (m over the resting height) below which the blind descent's sink
    eases in proportion to it (0 = a constant ``final_descent_rate`` to contact, ours)..."""
    flare_floor: float = 0.5
    """... down to this fraction of ``final_descent_rate``."""
    sink_hold_speed: float = 0.0
    """Horizontal speed (m/s) relative to the platform (with ``sink_hold_heave``, and her
    vertical speed), estimated and low-passed over 0.1 s, at which the blind descent stops
    sinking; it sinks at the full rate under half of it, in proportion between (0 = never
    held, the paper's). The first contact is judged on the whole relative velocity: a child
    sliding at 0.45 m/s and sinking at 0.2 m/s touches down at 0.49 m/s."""
    sink_hold_climb: float = 0.0
    """How far the sink hold carries on past a stop: while the slide is over
    ``sink_hold_speed`` the blind descent climbs, on the hold's own slope, at up to this
    fraction of ``final_descent_rate`` (0 = it only stops, the default's)."""
    sink_hold_heave: bool = False
    """The sink hold also counts the platform's estimated vertical speed: it judges the
    horizontal speed relative to her and her vertical speed together (their root sum of
    squares), for the part of the relative motion the child follows late (False = the
    horizontal speed alone)."""
    blind_radio_velocity: bool = False
    """In the blind final descent, match the newest radio message's platform velocity (her
    own navigation solution, horizontally carried over its age by the filter's acceleration)
    for the sink, the velocity flown and the sliding estimate: the filter, on the radio alone,
    overshoots a mother heaving in gusts (False = the filter's estimate, the paper's)."""
    final_height: float = 1.2
    touchdown_target: float = -0.15
    """Final reference height of the CoG relative to its resting height (m): below the
    surface, so the descent ends in contact."""
    steady_filter: float = 0.0
    """Time constant (s) of the low-pass on the offset and relative speed that the steady
    condition judges (0 = the raw values, the paper)."""
    lost_std: float | None = None
    """With a bound (m): a landing is broken off for a lost tag only once, besides no fix
    for ``tag_timeout``, the filter's horizontal position standard deviation exceeds it (or
    ``lost_timeout`` has passed); the radio and the constant-jerk model carry the estimate
    through a short gap. None = ``tag_timeout`` alone (the paper)."""
    lost_timeout: float = 1.0
    """Seconds without a fix after which the tag is lost whatever the filter's confidence."""
    hold_error: float = 0.3
    """Horizontal error (m) above which the descent pauses."""
    tag_timeout: float = 0.4
    """Seconds without a tag fix that abort a landing ..."""
    blind_height: float = 0.8
    """... unless the child is already this low (m over the surface): the camera's view is
    then too small for the tag (the inner tag leaves it at 0.62-0.72 m; measured on
    ``circling`` seed 3001, where with a 0.6 m blind height and 50 ms of vision latency the
    last fix aged past ``tag_timeout`` just above it and the landing was aborted), and the
    descent completes at ``final_descent_rate`` relative to the platform's estimated
    velocity, without a height target."""
    land_detect: bool = True
    """The land detector (as an autopilot's): in the blind final descent, when the nominal
    model says the commanded thrust should be sinking the child relative to the platform by
    more than ``land_detect_accel`` but it has stopped sinking (slower than half of
    ``final_descent_rate``) for ``land_detect_time``, something holds it up: the platform.
    The motors then idle, so that it settles for the magnet instead of skating on a thrust
    still near its weight. False = fly on until the environment ends the episode."""
    land_detect_accel: float = 0.5
    """Unexplained vertical support (m/s^2) that counts as ground contact."""
    land_detect_time: float = 0.15
    """Seconds the support must last."""
    land_detect_jolt: float | None = None
    """A contact jolt (rad/s): in the blind final descent, when the measured body rate's
    change over one control step differs from the step before's by more than this, the
    child has hit something and the motors idle at once (None = off, the support test
    alone). The gyro sees the impact as a kink: a touchdown on a corner or a foot turns the
    child by 0.2-1.8 rad/s within a step, where a manoeuvre's rate changes smoothly (the
    change of its change stayed under 0.23 rad/s over the whole landing, gusts included,
    on ``circling-gusty`` and ``hover-gusty`` seeds 3000-3049). ``land_detect_support``
    decides whether the support test still counts beside it."""
    land_detect_support: bool = True
    """With ``land_detect_jolt``: whether the support test also counts. Near the platform
    ground effect holds the child up as a contact would (up to a third more thrust), so the
    support test can fire a few centimetres above it and drop the child."""
    idle_follows_rate: bool = False
    """Once landed, command the measured body rate with the zero collective instead of
    zero rates. The autopilot's mixer keeps roll and pitch torque first and raises the
    collective to make room for it, so a zero rate command is not idle: while the child
    pivots down onto the platform the rate loop fights the turn with two rotors at 400-500
    rad/s, whose thrust and rotor drag push it along the platform (``circling-gusty`` seed
    3020: 1.1 m/s relative, lying flat, before its second onset). Commanding the rate it
    turns at leaves the rate loop only the command latency's lag to correct (the rotors at
    100-270 rad/s there)."""
    lead_hover: float = 0.0
    lead_circling: float = 0.0
    """Start of the MPC's reference window in the future (s). The paper uses 0 s hovering
    and 0.15 s circling, to cancel the lag of its Gazebo/PX4 loop. Ours, with the realistic
    defaults, is a few tens of milliseconds (the vision latency is compensated in the
    filter): with 0.15 s the child flies 1.47 m ahead of a circling platform and the landing
    never starts, with 0 s it is 0.13 m behind (``circling`` seed 3001, tracking phase), so
    the default is 0; set 0.15 to run the paper's window."""
    disturbance_bandwidth: float = 0.0
    """Bandwidth (rad/s) of the observer of unmodelled acceleration that the tracking
    controller then cancels (0 = off, the paper's pipeline)."""
    disturbance_limit: float = 3.0
    """Bound (m/s^2) on each axis of that estimate."""
    disturbance_freeze_height: float = 0.3
    """Height (m over the resting height) below which the estimate is held, so that ground
    effect (ratio 1.01 at 0.3 m) stays out of it. The gust settings hold it nowhere (0):
    a vertical gust's thrust change outlasts the last 0.3 m of the descent, and the
    touchdown is judged at the first contact, before contact forces could enter it."""
    heave_feedforward: bool = False
    """Feed the platform's estimated vertical motion forward to the tracking controller past
    the generator, which then plans the height over a fixed datum (her first estimated
    height): the generator's Table 2 weights and jerk-rate bound take about 5 s to work off
    0.5 m, too slow to follow a mother heaving in turbulence, and eqs 24-26's acceleration
    and jerk swing her predicted height by metres over the horizon in gusts. False = the
    paper's prediction and generator on all three axes."""
    direct_touchdown: bool = False
    """Below ``blind_height`` in the landing, fly the platform estimate itself instead of the
    generator: horizontally its position, velocity and acceleration (blended in over
    ``direct_blend``), vertically the sink rate ``final_descent_rate`` relative to its
    estimated velocity with no height target. In turbulence the generator's Table 2 weights
    and jerk-rate bound leave its velocity 0.2-0.5 m/s off the platform's at first contact
    (measured on ``circling-gusty``), most of the 0.5 m/s touchdown limit; the tracking
    controller follows the estimate directly at its own bandwidth. False = the generator
    down to contact (the paper)."""
    direct_blend: float = 0.3
    """Seconds over which the horizontal reference moves from the generator to the estimate."""
    lead_speed: float = 3.0
    """Estimated platform speed (m/s) above which the mother is taken as flying a path: the
    circling lead, the heading along her velocity and her turn rate
    (:meth:`~baselines.tracker.PlatformTracker.turn_rate`)."""
    track_q: tuple[float, float, float] | None = None
    """The generator's position, velocity and acceleration weights from the tag's acquisition
    on (``track``, ``land``, ``climb``); None = Table 2's (``mpc.q``) throughout, the paper."""
    track_guard: float | None = 1.5
    """Horizontal distance (m) between the generator's model and its reference beyond which
    the tracking weights give way to Table 2's until the model is back within a third of
    it; armed once the model has come within that third after the acquisition (it starts
    up to ``acquire_distance`` away); None = never. Under the light tracking weights and the
    jerk-rate bound the generator is unstable from a few metres off (its own model, on an
    exact line at 13 m/s: from 6 m it swings by tens of metres, with either solver; Table 2's
    converge from 10 m), and a noisy reference can start that swing (seen with the exact
    solver on a windy mission). On tuning seeds 3000-3020 of ``randomized`` the model stays
    within 0.76 m of its reference from 2 s after the acquisition on."""
    track_resync: float | None = None
    """Horizontal gap (m) between the generator's model and its reference beyond which,
    while the tracking weights fly and the guard is armed, the model's horizontal axes
    restart on the reference (:meth:`~baselines.mpc.MPCGenerator.restart_if_off`) and the
    SE(3) law pulls the child onto it; the gap is also carried over the horizon at the
    model's velocity relative to the reference, and a child more than half
    ``mpc.resync_distance`` from the reference is left to the generator's own
    resynchronisation. None = never (the guard's weights alone: the paper's and the previous
    releases' presets); 0.6 m in the default presets (docs/design.md, "The reference
    pipeline": on fresh seeds it landed 15 windy episodes the default did not and lost 9 of
    300)."""
    reapproach_distance: float | None = None
    """Estimated horizontal distance (m) beyond which a tracking, landing or climbing machine
    goes back to ``approach`` (and the generator to Table 2's weights); None: never (the
    reference itself never strays that far once tracking). The labelling mode sets it: a
    student that overshoots the platform by tens of metres is in a state where the tracking
    phase's light weights give poor advice."""
    follow_executed: bool = False
    """Take the thrust last executed from the observation's ``last_action`` (for the model's
    acceleration and the disturbance observer) instead of assuming the pipeline's own
    command flew: the labelling mode (:func:`baselines.reference.labeller`), where a student
    flies and the pipeline only advises."""
    horizontal_gains: tuple[float, float] | None = None
    """The SE(3) controllers' horizontal position and velocity gains (1/s^2, 1/s); None =
    Table 2's (6.78, 3.0), as the ``paper`` preset flies; the default presets set (4.5, 2.5)
    (:data:`~baselines.presets.TRACKING_SETTINGS`). The vertical ones and the attitude gain stay."""
    min_lift: float | None = None
    """The least vertical component (m/s^2) of the SE(3) law's commanded acceleration
    (gravity's included); None = unbounded (Table 2's law, the ``paper`` preset). Where the
    feedback and the disturbance observer together ask for nearly free fall, the thrust
    direction ``a_des / |a_des|`` is set by the small horizontal part and swings far over."""
    drag_at_command: bool = False
    """Invert the rotor drag at the attitude the SE(3) law commands: its desired attitude and
    thrust are the flat map with drag (Faessler et al.) of the commanded acceleration (the
    reference's and the feedback) at the reference's velocity, so that the drag a feedback
    tilt changes is inverted with it (:attr:`~baselines.control.SE3Controller.drag_at_command`;
    ``min_lift`` then bounds ``a_des_z + g``). False = the drag of the reference's own attitude
    added to the commanded acceleration (Table 2's law, the ``paper`` preset and the calm
    ``tracking``); ``tracking-gust`` sets True (:data:`~baselines.presets.WINDY_TRACKING_SETTINGS`
    says why)."""
    mpc: MPCConfig = field(default_factory=MPCConfig)
    kalman: KalmanConfig = field(default_factory=KalmanConfig)

    def __post_init__(self) -> None:
        """Switches are bools and numbers numbers (or None where allowed; the controller
        checks its own settings' ranges); the patience and the link latency in range."""
        for f in fields(self):
            v, kind = getattr(self, f.name), str(f.type)
            if kind == "bool" and not isinstance(v, bool):
                raise ValueError(f"{f.name} must be True or False, got {v!r}")
            real = isinstance(v, (int, float)) and not isinstance(v, bool)
            if kind in ("float", "float | None") and not (real or (v is None and "None" in kind)):
                raise ValueError(f"{f.name} must be a number{' or None' * ('None' in kind)} "
                                 f"(PolicyConfig.{f.name}), got {v!r}")
        if not (self.steady_patience >= 0.0 and self.steady_speed_late > 0.0):
            raise ValueError(f"steady_patience must be >= 0 s (0 = never) and steady_speed_late "
                             f"> 0 m/s, got {self.steady_patience} and {self.steady_speed_late}")
        if not 0.0 <= self.sink_hold_climb <= 1.0:
            raise ValueError(f"sink_hold_climb must be in [0, 1] (a fraction of "
                             f"final_descent_rate), got {self.sink_hold_climb}")
        if not 0.0 <= self.link_latency <= 1.0:
            raise ValueError(f"link_latency must be in [0, 1] s, got {self.link_latency}")
        if self.lead_min_latency is not None and not 0.0 <= self.lead_min_latency <= 1.0:
            raise ValueError(f"lead_min_latency must be in [0, 1] s or None (never), got "
                             f"{self.lead_min_latency}")

    @classmethod
    def from_env(cls, env: Any, preset: str | None = None, **overrides: Any) -> PolicyConfig:
        """From an environment's static configuration (its scenario and child parameters),
        with the ``preset`` its scenario calls for (or the one named), then ``overrides``."""
        u = env.unwrapped
        sc, cp = u.scenario, u.child_params
        kw = dict(control_hz=float(sc.control_hz), safe_height=sc.safe_height,
                  platform_height=sc.platform_height, rest_height=cp.half_extents[2],
                  mass=cp.mass, max_thrust=cp.max_thrust, max_body_rate=cp.max_body_rate,
                  drag=cp.rotor_drag, camera=sc.camera,
                  link_latency=sc.command_latency + sc.command_jitter * math.sqrt(2.0 / math.pi))
        if preset is None:
            preset = "tracking-gust" if windy(sc) else "tracking"
        if preset not in PRESETS:
            raise ValueError(f"unknown reference preset {preset!r}; choose one of "
                             f"{', '.join(PRESETS)}")
        kw.update(PRESETS[preset])
        nested: dict[str, dict[str, Any]] = {}
        for key in [k for k in overrides if "." in k]:
            part, _, name = key.partition(".")
            nested.setdefault(part, {})[name] = overrides.pop(key)
        kw.update(overrides)
        for part, values in nested.items():
            kw[part] = replace(kw.get(part) or NESTED[part](), **values)
        return cls(**kw)


NESTED = {"mpc": MPCConfig, "kalman": KalmanConfig}
"""The nested configurations whose fields are set as ``part.field`` (``mpc.solver``)."""


def setting_names() -> set[str]:
    """The :class:`PolicyConfig` settings a user may override by name: every field but the
    nested generator and filter configurations, whose fields are ``mpc.<field>`` and
    ``kalman.<field>``."""
    own = {f.name for f in fields(PolicyConfig)} - set(NESTED)
    return own | {f"{part}.{f.name}" for part, cls in NESTED.items() for f in fields(cls)}
