"""The reference pipeline's named presets: the paper's pipeline, the previous releases'
references and the default ones, each a set of :class:`~baselines.settings.PolicyConfig`
settings with the measurements that chose it."""

from __future__ import annotations

from typing import Any

from .kalman import KalmanConfig
from .mpc import MPCConfig

REAL_LOOP_SETTINGS: dict[str, Any] = {
    "direct_touchdown": True,
    "disturbance_bandwidth": 10.0,
    "disturbance_freeze_height": 0.0,
}
"""The pipeline's settings for a real loop (the previous release's default; the base of
``tracking``): the vehicle flown is not the nominal one, so the tracking
controller cancels what the model misses (a 20 % rotor-drag error is about 1 m/s^2 at
11.5 m/s, which the SE(3) position loop alone leaves as a 0.5 m standing error, holding the
descent forever), and below the blind height it flies the platform estimate itself. Tuned on
``circling`` seeds 3000-3011 under the realistic defaults: 12 of 12 landed, median landing
error 0.07 m, against 11 of 12 and 0.24 m with the paper's settings (docs/results.md, issue 13)."""

GUST_SETTINGS: dict[str, Any] = {
    **REAL_LOOP_SETTINGS,
    "heave_feedforward": True,
    "hold_error": 0.5,
    "steady_error": 0.5,
    "kalman": KalmanConfig(vertical_snap_psd=20.0),
}
"""The pipeline's settings for a windy mission (wind or turbulence declared, or a randomised
one), on top of the real loop's (the previous release's windy default; the base of
``tracking-gust``): the operator's choice from the forecast, not from the
gusts themselves. Tuned on ``circling-gusty`` seeds 3000-3059 (52 of 60 landings); scored on
seeds 2000-2049: 44 of 50 with these, 1 of 20 (2000-2019) with the paper's (on the ideal
loop of commit d5f1cc6; see docs/results.md, "The scenario suite")."""

TRACKING_SETTINGS: dict[str, Any] = {
    "track_q": (6000.0, 600.0, 60.0),
    "steady_filter": 1.0,
    "lost_std": 0.1,
    "lost_timeout": 1.0,
    "land_detect_jolt": 0.3,
    "land_detect_support": False,
    "horizontal_gains": (4.5, 2.5),
    "idle_follows_rate": True,
    "min_lift": 2.0,
    "lead_min_latency": 0.04,
    "banked_platform": True,
    "mpc": MPCConfig(jerk_reference=True),
    "track_resync": 0.6,
}
"""What the default reference adds to the real loop's (or the gust) settings (issue 15,
tuned on seeds 3000-3011 of the suite; docs/results.md, "The scenario suite"):

* the generator weighs velocity and acceleration errors a fifth and a thirtieth as heavily
  as Table 2 once the tag is acquired (:attr:`PolicyConfig.track_q`). With Table 2's weights
  any bias of the filter's velocity against its position (a few cm/s) holds the generator
  0.3-0.6 m off the platform for as long as it lasts, and a 0.5 m offset takes about 5 s to
  work off; on a 15 m/s circle the landing was never commanded (0 of 12). The approach keeps
  Table 2's weights: from tens of metres the lighter ones drive the generator into bounds
  that are not recursively feasible (it crashed on seed 3000).
* the steady condition judges the offset and relative speed low-passed over 1 s: in
  turbulence the relative speed swings by +-0.5 m/s for a second at a time, and the raw test
  took 20-45 s to hold for 1.5 s;
* a gap in the tag's fixes breaks a landing off only after 1 s or when the filter's
  horizontal standard deviation passes 0.1 m (it stays near 0.02 m through a 2 s gap with the
  radio), instead of after 0.4 s: a child tilted 40-60 deg by gusts loses the tag for 0.3-0.5 s
  at a time and climbed back to the safe height from every such gap;
* the land detector feels the first contact as a jolt of the gyro and idles the motors at
  once, without the support test (:attr:`PolicyConfig.land_detect_jolt`). In turbulence
  the child touches down on a corner, 30-40 deg nose-down to the platform, while its
  support test waits 0.15 s: it tipped over the corner under thrust, or its rate loop
  wound up against the contact and threw it off, and the second contact was the hard one;
  and ground effect held it up a centimetre or two over the platform like a contact, the
  motors idled and it dropped (``hover-gusty`` seed 3006, 0.52 m/s). On tuning seeds
  3000-3049: ``circling-gusty`` 35 of 50 landings against 29, ``hover-gusty`` 44 against
  39, ``randomized`` 46 against 44; on 3000-3029 in still air ``circling``, ``hover`` and
  ``cruise`` 30 of 30 either way and ``circling-fast`` 30 against 29, the median landing
  error 0.01-0.12 m larger (the child stops where it first touches);
* the SE(3) controller's horizontal gains softened from Table 2's (6.78 /s^2, 3.0 /s) to
  (4.5, 2.5) (:attr:`PolicyConfig.horizontal_gains`; the PID comparison law keeps its own).
  The still-air touchdown is mostly sliding, and the slide is the position loop pulling the
  child onto a target whose estimate, below the blind height, rests on two GPS fixes: on
  ``circling`` seeds 3000-3049 the first contact's speed falls by 0.034 m/s per episode on
  average (standard error 0.007; median 0.215 -> 0.173 m/s, p95 0.313 -> 0.266) with the
  landing error unchanged (0.109 -> 0.107 m), and it falls in steps with the gain (6.78,
  5.5, 4.5, 3.5: median 0.215, 0.192, 0.173, 0.154 m/s). (3.5, 2.0) lands 34 of 50
  ``circling-gusty`` episodes, (4.5, 2.5) 39 and Table 2's 36; on the same seeds (4.5, 2.5)
  lands ``circling-fast`` 49 (49), ``hover-gusty`` 50 and ``randomized`` 48 (the default
  before it in brackets: see docs/results.md, "The scenario suite", for all of them);
* once landed, the zero collective is commanded with the measured body rate, not zero rates
  (:attr:`PolicyConfig.idle_follows_rate`): with zero rates the rate loop fought the pivot
  onto the platform with two rotors at 400-500 rad/s and pushed the child along it. Only the
  steps after the land detector change, so the episodes are the same up to it: on
  ``circling-gusty`` seeds 3000-3049 it landed 43 of 50 against 39, the four it won (3012,
  3020, 3042, 3043) all failures after a first contact under the limit, and lost none;
* the SE(3) law's commanded acceleration keeps a vertical component of at least 2 m/s^2
  (:attr:`PolicyConfig.min_lift`). In forward flight the rotor drag at the flat attitude
  carries 3-4 m/s^2 of the weight, and where the disturbance observer (saturated at its
  3 m/s^2) and the feedback on a rising child took the rest, the law asked for nearly free
  fall: its thrust direction then followed the small horizontal part, the child rolled past
  70 deg with its rotors near idle and fell onto the platform at 3-3.7 m/s (``randomized``
  seeds 3229, 3245; the floor keeps 3245 upright, not 3229, which 3 m/s^2 does). It never
  binds in still air (the least vertical command over whole ``circling-fast``, ``cruise``
  and ``hover`` episodes is 4-7 m/s^2). On tuning seeds 3150-3249 ``randomized`` landed 91
  of 100 against 89 (4.9 m/s^2, which binds in normal cruise: 89, four won and four
  touchdowns lost; 3.0: 91);
* on a command link of 40 ms or more (:attr:`PolicyConfig.lead_min_latency`), each command
  is aimed at the state it will meet: the commands in flight flown through the nominal
  model from the measured state (:mod:`baselines.lead`). On tuning seeds 3000-3049 with a
  50 ms link ``circling`` landed 50 of 50 against 48 and ``circling-gusty`` 43 against 27;
  with 80 ms 50 against 2 and 36 against 0; with 120 ms ``circling`` 14 against 0. Not on
  the default 20 ms link (24 ms with its jitter's mean): there ``circling-gusty`` 3000-3149
  landed 136 of 150 with it against 140, ``circling`` 50 of 50 either way;
* a turning mother is flown as one (:attr:`PolicyConfig.banked_platform`,
  :attr:`MPCConfig.jerk_reference`): a radio message is carried to the platform of a
  mother banked to her turn, and the generator's input cost weighs its jerk against the
  turn's, ``-w^2 v``, not against zero. On a circle tighter and faster than the paper's the
  filter's velocity ran 0.045 m/s ahead of the platform's (the CoG's, sent by radio, is
  faster than her top's) and the paper's cost held the plan's jerk short of the turn's;
  the generator ran 0.17 m ahead of its target, the child 0.3 m ahead of the platform, and
  the landing was seldom commanded: on a 15 m/s circle of 50 m (seeds 5000-5019) 8 of 20
  landed, 20 of 20 with both, 18 with the bank alone; on 13 m/s and 40 m 9 of 20 against
  19. The filter's jerk in the cost did as well in still air and cost landings in gusts
  (``circling-gusty`` 3000-3049: 44 of 50 against 47); the turn's keeps them (47;
  ``randomized`` 50 against 49, ``hover-gusty`` 49 against 49; docs/design.md, "The
  reference pipeline");
* once the guard is armed, a generator model more than 0.6 m off its reference (or
  heading there within the horizon) restarts on it (:attr:`PolicyConfig.track_resync`):
  under the jerk-rate bound a model behind its reference and falling back at 3.5-4 m/s
  swings out by 30-50 m, and in moderate turbulence the guard's Table 2 weights did not
  stop such swings (``randomized`` seed 6031: the child flew 20 m from the mother while
  tracking). On fresh seeds ``circling-gusty`` 6000-6099 landed 90 of 100 against 84,
  ``randomized`` 6000-6099 93 against 95 and 7000-7099 93 against 91 (docs/design.md)."""

CALM_SETTINGS: dict[str, Any] = {"flare_height": 0.4}
"""And, on a mission without wind or turbulence, the blind descent's sink eased from 0.2 m/s
below an estimated 0.4 m to half of it at contact: on ``circling`` seeds 3000-3015 the first
contact's vertical speed fell from 0.22 to 0.15 m/s (median; the largest touchdown 0.40 ->
0.37 m/s). Not in gusts: on ``hover-gusty`` it landed 5 of 12 against 10 (the slower last
centimetres meet the mother's downwash and heave longer; the same with a 0.15 m/s sink)."""

WINDY_TRACKING_SETTINGS: dict[str, Any] = {"sink_hold_speed": 0.4, "lost_timeout": 2.5,
                                           "blind_radio_velocity": True,
                                           "sink_hold_heave": True, "steady_patience": 15.0,
                                           "steady_speed_late": 0.6, "drag_at_command": True}
"""And, on a windy mission, the blind descent holds its sink while the child slides over the
platform (:attr:`PolicyConfig.sink_hold_speed`): full under 0.2 m/s of estimated
horizontal relative speed, none at 0.4. With the jolt's land detector most failures left in
turbulence were first contacts at 0.5-0.65 m/s, sliding. On tuning seeds 3000-3049:
``circling-gusty`` 36 of 50 against 35, ``hover-gusty`` 49 against 44, ``randomized`` 49
against 46 (0.3 m/s: 36, 47, 45; 0.6: 32, 49). Not in still air: on seeds 3000-3029
``circling``, ``hover`` and ``cruise`` land 30 of 30 with it or without, ``circling-fast``
29 against 30. The landing goes on through 2.5 s without a tag fix (``lost_timeout``):
tilted 30-65 deg, the child loses the tag just above the blind height with the filter still
confident. Below it the child matches the newest radio message's velocity
(:attr:`PolicyConfig.blind_radio_velocity`: the filter overshoots her heave) and the sink
hold counts her vertical speed (:attr:`PolicyConfig.sink_hold_heave`: she is followed
late). After 15 s of tracking the steady test admits 0.6 m/s, not 0.5
(:attr:`PolicyConfig.steady_patience`): in moderate turbulence over a circling mother some
children never hold under 0.5 m/s for 1.5 s. Measured in ``docs/design.md``.

And the SE(3) law inverts the rotor drag at the attitude it commands, not the reference's
(:attr:`PolicyConfig.drag_at_command`). Tilting a fast child changes its rotor drag: the
drag's share of the gain from tilt to horizontal acceleration, ``2 d_x V cos(t) sin(t)``,
is about 10 m/s^2 per rad at 19 m/s of airspeed and 45 deg, as much as the thrust's own, and
Table 2's law leaves it out, so its position loop's gain rises by half or more with the
airspeed. In fast cruise into a headwind (``randomized`` seed 10019: 14.3 m/s over the
ground, a 4.9 m/s headwind, a child 11-25 % draggier than its model) the tilt swung between
15 and 88 deg at about 1.4 Hz through the landing, the body-rate commands at their 6 rad/s
bound, and the touchdown slid. On ``randomized`` seeds 10000-10099 and 12000-12199 it
landed 282 of 300 against 276: with the mother at 13 m/s or more 50 of 54 against 44
(8 won, 2 lost), the others 7 won and 7 lost. ``circling-gusty`` 3000-3099, 10000-10099 and
11000-11199: 372 of 400 against 370; ``hover-gusty`` 3000-3049 47 against 47. Not in the
calm preset: in still air ``circling-fast`` 3000-3049 landed 49 against 50 and ``cruise``'s
median landing error grew from 0.088 to 0.105 m (docs/results.md, "The drag inverted at the
attitude commanded")."""

OSQP = {"mpc": MPCConfig(solver="osqp")}
"""The generator solved by OSQP, as the paper's pipeline and the previous release's presets
were; the default references solve the same QP exactly (:attr:`MPCConfig.solver`)."""

PRESETS: dict[str, dict[str, Any]] = {
    "paper": OSQP,
    "real-loop": {**REAL_LOOP_SETTINGS, **OSQP},
    "gust": {**GUST_SETTINGS, **OSQP},
    "tracking": {**REAL_LOOP_SETTINGS, **TRACKING_SETTINGS, **CALM_SETTINGS},
    "tracking-gust": {**GUST_SETTINGS, **TRACKING_SETTINGS, **WINDY_TRACKING_SETTINGS},
}
"""Named settings over :class:`PolicyConfig`'s defaults (which are the paper's pipeline, but
for the generator's solver). The default reference flies ``tracking``, or ``tracking-gust`` on
a windy mission; ``paper`` is the paper's pipeline as it specifies it, its QP solved by OSQP
(what ``aerial-recovery reproduce`` runs); ``real-loop`` and ``gust`` are the previous
release's default references, as they were (OSQP too)."""


def windy(scenario: Any) -> bool:
    """Whether a scenario declares wind or turbulence (or randomises them)."""
    return (scenario.turbulence != "none" or scenario.wind_speed > 0.0
            or any(w != 0.0 for w in scenario.wind_velocity) or scenario.randomize)
