"""The batched step of the vector entry point: N environments' state in arrays, stepped by
one compiled call (:func:`.batch_step.step_many`), Python only where the step needs it.

The environments stay whole :class:`~aerial_recovery_env.env.AerialRecoveryEnv` objects, each
with its PyBullet world: they reset, they fly the physics steps where contact is possible,
they end episodes. Between those the batch holds each one's state (:meth:`BatchCore.load`),
steps it, and writes it back only when something needs the environment itself
(:meth:`BatchCore.store`: its next Python step, an episode's end, or any of its public
methods, through ``env.batch_sync``). An environment the compiled step does not cover
(:func:`covered`: the camera, turbulence, loss bursts, a user's sensor or motion, ...) is
stepped by its own ``step``. Either way each environment flies the episode it would fly
alone, bit for bit (``tests/test_batch.py``).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from . import batch_step as K
from . import flight
from .actions import parse_action
from .numerics import bit_generator
from .outcome import AIRBORNE_HEIGHT
from .sensors import SENSORS, CameraSensor, LastAction, NavigationSensor, RadioLink
from .sensors.navigation import NavSolution
from .sensors.radio import RadioMessage

BUILT_IN_SENSORS = {"navigation": NavigationSensor, "radio": RadioLink,
                    "last_action": LastAction, "camera": CameraSensor}
TERMS = ("progress", "velocity", "tilt", "spin", "action_rate", "capture", "failure")


def covered(env: Any, substeps: int) -> bool:
    """Whether the compiled step covers ``env``'s episode as it stands: ``state``
    observations without the camera or a render mode, the built-in sensors, a built-in
    mother motion, free flight enabled, no loss bursts, and the episode on."""
    sc = env.scenario
    return (env.observation_mode == "state" and env.render_mode is None and not sc.camera
            and sc.free_flight and sc.substeps == substeps and sc.radio_burst_rate == 0.0
            and env.mother.packed is not None and env.judge.outcome is None
            and not env.world.captured and env.layout.size == K.OBS_RAW
            and {k: type(s) for k, s in env.sensors.items()} == BUILT_IN_SENSORS
            and list(SENSORS) == list(BUILT_IN_SENSORS))


class BatchCore:
    """The arrays of N environments' state and the step over them (module docstring)."""

    def __init__(self, envs: list[Any]) -> None:
        self.envs = envs
        self.n_env = n_env = len(envs)
        self.substeps = n = envs[0].scenario.substeps
        z = functools.partial(np.zeros, dtype=np.float64)
        self.f = z((n_env, K.F_SIZE))
        self.iv = np.zeros((n_env, K.I_SIZE), dtype=np.int64)
        self.addr = np.zeros((n_env, K.STREAM_SLOTS, 4), dtype=np.uintp)
        self.body, self.body0, self.qraw = z((n_env, 13)), z((n_env, 13)), z((n_env, 4))
        self.act, self.veh = z((n_env, flight.ACT_SIZE)), z((n_env, flight.VEH_SIZE))
        self.gyro, self.gc = z((n_env, flight.GYRO_SIZE)), z((n_env, flight.GYROC_SIZE))
        self.noise, self.cmds = z((n_env, n, 6)), z((n_env, n, 4))
        self.airc, self.stepa = z((n_env, flight.AIRC_SIZE)), z((n_env, flight.STEP_SIZE))
        self.wout, self.zone = z((n_env, flight.OUT_SIZE)), z((n_env, flight.ZONE_SIZE))
        self.mk = z((n_env, 64))  # the mother motions' packed parameters (grown to fit)
        self.ms, self.wind, self.prev = z((n_env, 31)), z((n_env, 3)), z((n_env, 4))
        self.moff = z((n_env, 9))  # the mother's gust response: position, velocity, acc
        self.airs = z((n_env, K.AIR_SIZE))  # the air (batch_step's A_ layout)
        self.lq, self.lactive = z((n_env, K.QUEUE, K.LINK_ROW)), z((n_env, 4))
        self.nb, self.nf, self.nsol = z((n_env, 3)), z((n_env, 3)), z((n_env, 18))
        self.rb, self.rf = z((n_env, 3)), z((n_env, 3))
        self.rq, self.rmsg = z((n_env, K.QUEUE, K.RADIO_ROW)), z((n_env, K.MSG))
        layout = envs[0].layout
        self.inv_scale, self.low, self.high = layout.scaled_bounds()
        self.obs = np.zeros((n_env, layout.size), dtype=np.float32)
        self.rew, self.terms = z(n_env), z((n_env, len(TERMS)))
        self.first, self.top = np.zeros(n_env, dtype=np.int64), z(n_env)
        self.covered = np.zeros(n_env, dtype=bool)
        self.need_load = np.ones(n_env, dtype=bool)
        self.in_contact = np.zeros(n_env, dtype=bool)
        """Environments the last step handed back for contact: each steps itself while
        contact is possible within its next step (:meth:`_still_in_contact`), which saves
        writing its state back and loading it again every step."""
        self._syncs = [functools.partial(self.store, i) for i in range(n_env)]

    # ------------------------------------------------------------------------------------
    def load(self, i: int) -> None:
        """Take environment ``i``'s state into the arrays (after its reset or a step of its
        own); whether the compiled step covers it is decided here."""
        env = self.envs[i]
        env.batch_sync = None
        self.iv[i, K.I_DIRTY] = 0
        self.need_load[i] = False
        self.covered[i] = covered(env, self.substeps) and self._queues_fit(env)
        if not self.covered[i]:
            return
        # from now on, anything that reads or changes the environment itself goes through
        # store first (and the batch loads it again before its next step)
        env.batch_sync = self._syncs[i]
        sc, f, iv = env.scenario, self.f[i], self.iv[i]
        pos, quat, vel, angw = env.world.child_state()
        self.body[i] = (*pos, *quat, *vel, *angw)
        quad = env.dynamics.actuator
        quad.set_dt(env.physics_dt)
        self.act[i], self.veh[i] = quad.act, quad.veh
        gyro = env.dynamics.gyro
        self.gyro[i], self.gc[i] = (gyro.state, gyro.const) if gyro is not None else (0.0, 0.0)
        env.air.constants(self.airc[i], sc.platform_size)
        self.stepa[i, flight.S_RATES_ON] = 1.0 if env.action_mode == "ctbr" else 0.0
        self.zone[i] = env.contact_zone.array
        packed = env.mother.packed
        if len(packed) > self.mk.shape[1]:
            self.mk = np.hstack([self.mk, np.zeros((self.n_env, len(packed)))])
        self.mk[i, :len(packed)] = packed
        self.mk[i, len(packed):] = 0.0
        K.mother_at(env.t, self.mk[i], sc.platform_height, self.ms[i])
        air = env.air
        f[K.F_MOVES] = 1.0 if air.mother_moves else 0.0
        f[K.F_TURB] = 1.0 if air.turbulence.enabled else 0.0
        f[K.F_OMEGA], f[K.F_ZETA], f[K.F_ADT] = air.omega, air.zeta, air.dt
        self.airs[i, :K.A_STEADY] = air.turbulence.packed()
        self.airs[i, K.A_STEADY:K.A_RESP], self.airs[i, K.A_RESP:] = air.steady, air.response
        self.addr[i, K.R_WIND] = bit_generator(air.turbulence.rng)
        if air.mother_moves:
            self.moff[i] = (*air.offset, *air.offset_rate, *air.offset_acc)
            if env.steps > 0:  # (the reset's state is unshifted)
                K.shift(self.ms[i], self.moff[i])
        self.wind[i] = env.wind
        self.prev[i] = env.prev_action
        cp = env.child_params
        f[[K.F_T, K.F_CDT, K.F_PDT, K.F_MAXT, K.F_BR0, K.F_BR1, K.F_BR2, K.F_RMAX, K.F_RLO,
           K.F_RHI]] = (env.t, env.control_dt, env.physics_dt, env.scaling.max_thrust,
                        *env.scaling.max_body_rate, cp.max_rotor_speed, cp.min_rotor_speed,
                        cp.max_rotor_speed)
        f[K.F_CTBR] = 1.0 if env.action_mode == "ctbr" else 0.0
        f[K.F_HAS_GYRO] = 1.0 if gyro is not None else 0.0
        link = env.link
        f[K.F_HAS_LINK] = 1.0 if link is not None else 0.0
        iv[K.I_LHEAD], iv[K.I_LCOUNT] = 0, 0
        if link is not None:
            active, in_flight, last = link.state()
            f[K.F_LAT], f[K.F_JIT], f[K.F_LLAST] = link.latency, link.jitter, last
            self.lactive[i] = active
            for k, (arrival, cmd) in enumerate(in_flight):
                self.lq[i, k, 0], self.lq[i, k, 1:5] = arrival, cmd
            iv[K.I_LCOUNT] = len(in_flight)
        judge = env.judge
        f[K.F_AIR_THR] = judge.rest_height + AIRBORNE_HEIGHT
        f[K.F_TOUCH], f[K.F_SETTLED] = float(judge.touching), judge.settled_time
        f[K.F_AIRBORNE] = float(judge.airborne)
        f[K.F_MAXSEP], f[K.F_CEIL], f[K.F_PLAT_H] = (sc.max_separation, sc.ceiling,
                                                     sc.platform_height)
        rw = env.reward_model
        f[K.F_PHI], f[K.F_REST_H], f[K.F_SAFE_H] = rw.potential, rw.rest_height, rw.safe_height
        iv[K.I_STEPS], iv[K.I_MAXSTEPS], iv[K.I_OUTCOME] = env.steps, env.step_limit, 0
        self._load_sensors(i, env)
        self.addr[i, K.R_COMMAND] = bit_generator(link.rng if link is not None else None)
        self.addr[i, K.R_GYRO] = bit_generator(gyro.rng if gyro is not None else None)

    def _load_sensors(self, i: int, env: Any) -> None:
        f, iv = self.f[i], self.iv[i]
        nav, radio = env.sensors["navigation"], env.sensors["radio"]
        sc = env.scenario
        self.nb[i], self.nf[i] = nav.bias.value, nav.fast.value
        f[K.F_NBPHI], f[K.F_NBQ] = nav.bias.coefficients(nav.dt)
        f[K.F_NFPHI], f[K.F_NFQ] = nav.fast.coefficients(nav.dt)
        f[K.F_VELN], f[K.F_HATT], f[K.F_RATEN] = (sc.nav_velocity_noise,
                                                  0.5 * sc.nav_attitude_noise,
                                                  sc.nav_rate_noise)
        self.addr[i, K.R_NAV] = bit_generator(nav.rng)
        self.rb[i], self.rf[i] = radio.bias.value, radio.fast.value
        f[K.F_RBPHI], f[K.F_RBQ] = radio.bias.coefficients(radio.period)
        f[K.F_RFPHI], f[K.F_RFQ] = radio.fast.coefficients(radio.period)
        in_flight, last = radio.link_state()
        f[[K.F_RNEXT, K.F_RPER, K.F_RLAST, K.F_RLOSS, K.F_RLAT, K.F_RJIT, K.F_RMVN,
           K.F_ROSTART, K.F_RODUR, K.F_RT]] = (
            radio.next_send, radio.period, last, sc.radio_loss, sc.radio_latency,
            sc.radio_jitter, sc.mother_velocity_noise, sc.radio_outage_start,
            sc.radio_outage_duration, radio.t)
        iv[K.I_RHEAD], iv[K.I_RCOUNT] = 0, len(in_flight)
        for k, (arrival, msg) in enumerate(in_flight):
            self.rq[i, k] = (arrival, msg.stamp, *msg.position, *msg.velocity)
        msg = radio.latest
        f[K.F_HAS_MSG] = 0.0 if msg is None else 1.0
        if msg is not None:
            self.rmsg[i] = (msg.stamp, *msg.position, *msg.velocity)
        iv[K.I_SENT], iv[K.I_LOST] = radio.sent, radio.lost
        self.addr[i, K.R_RADIO] = bit_generator(radio.rng)

    @staticmethod
    def _queues_fit(env: Any) -> bool:
        link, radio = env.link, env.sensors.get("radio")
        return ((link is None or len(link.state()[1]) < K.QUEUE - 1)
                and (radio is None or len(radio.link_state()[0]) < K.QUEUE - 4))

    # ------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray, stepping: np.ndarray, out_obs: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[int, dict]] | None]:
        """One control step of each environment where ``stepping`` (``actions``: (N, 4),
        checked finite), its observation into ``out_obs``. Returns the rewards, terminated
        and truncated flags (N each; zeros where not stepped) and the stepped ones' infos,
        ``(index, info)`` in index order; None for the infos where the compiled step stepped
        them all and no episode ended (then :meth:`plain_infos` has them)."""
        for i in np.flatnonzero(self.in_contact & stepping):
            self.in_contact[i] = self._still_in_contact(int(i))
        for i in np.flatnonzero(self.need_load & stepping & ~self.in_contact):
            self.load(int(i))
        status = np.where(stepping & self.covered & ~self.in_contact, K.DONE,
                          K.SKIP).astype(np.int64)
        acts = np.ascontiguousarray(actions, dtype=np.float64)
        K.step_many(status, acts, self.f, self.iv, self.addr, self.airs, self.moff, self.body,
                    self.body0,
                    self.qraw, self.act, self.veh, self.gyro, self.gc, self.noise, self.airc,
                    self.stepa, self.cmds, self.wout, self.zone, self.mk, self.ms, self.wind,
                    self.prev, self.lq, self.lactive, self.nb, self.nf, self.nsol, self.rb,
                    self.rf, self.rq, self.rmsg, self.inv_scale, self.low, self.high,
                    self.obs, self.rew, self.terms, self.first, self.top)
        n_env = self.n_env
        rewards = np.zeros(n_env)
        terminated, truncated = np.zeros(n_env, dtype=bool), np.zeros(n_env, dtype=bool)
        done = status == K.DONE
        out_obs[done] = self.obs[done]
        rewards[done] = self.rew[done]
        terminated[done] = self.iv[done, K.I_OUTCOME] != 0
        truncated[done] = ~terminated[done] & (self.iv[done, K.I_STEPS]
                                               >= self.iv[done, K.I_MAXSTEPS])
        if done.all() and not (terminated.any() or truncated.any()):
            return rewards, terminated, truncated, None  # the infos: :meth:`plain_infos`
        added = []
        times, terms = self.f[:, K.F_T].tolist(), self.terms.tolist()
        for i in range(n_env):
            if not stepping[i]:
                continue
            env = self.envs[i]
            if status[i] == K.DONE:
                info = {"time_s": times[i], "reward_terms": dict(zip(TERMS, terms[i]))}
                if terminated[i] or truncated[i]:
                    self.store(i)
                    info.update(env.judge.final_info())
            else:
                if status[i] == K.FINISH_IN_PYTHON:
                    result = self._finish(i, actions[i])
                    self.in_contact[i] = True
                else:
                    self.store(i)
                    result = env.step(actions[i])
                out_obs[i], rewards[i], terminated[i], truncated[i], info = result
                self.need_load[i] = True
            added.append((i, info))
        return rewards, terminated, truncated, added

    def plain_infos(self) -> dict[str, Any]:
        """The vector infos of a step in which the compiled step stepped every environment
        and no episode ended (:meth:`step` returned None for them): what Gymnasium's
        ``_add_info`` makes of each environment's ``{"time_s", "reward_terms"}``, the same
        keys in the same order, dtypes and masks, made from the arrays at once."""
        every = np.ones(self.n_env, dtype=bool)
        terms: dict[str, Any] = {}
        for k, name in enumerate(TERMS):
            terms[name], terms["_" + name] = self.terms[:, k].copy(), every.copy()
        return {"time_s": self.f[:, K.F_T].copy(), "_time_s": every.copy(),
                "reward_terms": terms, "_reward_terms": every}

    def _still_in_contact(self, i: int) -> bool:
        """Whether contact is possible within environment ``i``'s next control step (its
        contact zone's bound over the whole step, from its state now)."""
        env = self.envs[i]
        if env.judge.outcome is not None or env.world.captured:
            return False
        return env.contact_zone.possible(self.substeps, *env.world.child_state(), env.ms)

    def _finish(self, i: int, action: np.ndarray) -> tuple:
        """Environment ``i``'s step from the physics step where contact became possible
        on: PyBullet with the contact rules, then the rest of the step, in Python."""
        self.store(i, mid_step=True)
        env = self.envs[i]
        env.wind = tuple(self.wind[i].tolist())  # (the compiled step stepped its air)
        sc, dyn = env.scenario, env.dynamics
        if dyn.gyro is not None:
            dyn.gyro.block = self.noise[i].copy()
        substep = dyn.control_step(self.cmds[i].copy(), env.action_mode == "ctbr", env.wind,
                                   env.ms, env.air, sc.platform_size, env.physics_dt, False)
        env.finish_physics(self.substeps, substep, int(self.first[i]), self.body[i].copy(),
                            float(self.top[i]))
        return env.conclude_step(np.array(parse_action(action)))

    def store(self, i: int, mid_step: bool = False) -> None:
        """Write environment ``i``'s state back into it (nothing to write unless the
        compiled step has stepped it since :meth:`load`): afterwards it is as its own steps
        would have left it, and it is loaded again before the batch next steps it. With
        ``mid_step``, the compiled step stopped inside a control step (``FINISH_IN_PYTHON``):
        the link, motors and gyro as they are now, the rest as at the step's start."""
        iv, env = self.iv[i], self.envs[i]
        env.batch_sync = None
        self.need_load[i] = True
        if mid_step or iv[K.I_DIRTY]:  # what the step changes before its physics is done
            env.dynamics.actuator.act[:] = self.act[i]
            if env.dynamics.gyro is not None:
                env.dynamics.gyro.state[:] = self.gyro[i]
            self._store_link(i, env)
            self._store_air(i, env)
        if not iv[K.I_DIRTY]:
            return
        iv[K.I_DIRTY] = 0
        f = self.f[i]
        env.t, env.steps = float(f[K.F_T]), int(iv[K.I_STEPS])
        env.prev_action = self.prev[i].astype(np.float32)
        env.wind = tuple(self.wind[i].tolist())
        env.ms = env.mother_now()
        b = (self.body0 if mid_step else self.body)[i].tolist()
        env.world.set_child_state(b[0:3], self.qraw[i].tolist(), b[7:10], b[10:13])
        judge = env.judge
        judge.touching, judge.settled_time = bool(f[K.F_TOUCH]), float(f[K.F_SETTLED])
        judge.airborne = bool(f[K.F_AIRBORNE])
        judge.outcome = K.OUTCOME_CODES[iv[K.I_OUTCOME]]
        env.reward_model.potential = float(f[K.F_PHI])
        env.resume()
        truth = env.truth()
        nav = env.sensors["navigation"]
        nav.bias.value, nav.fast.value = self.nb[i].copy(), self.nf[i].copy()
        s = self.nsol[i]
        nav.solution = NavSolution(s[0:3].copy(), s[3:6].copy(), s[6:15].reshape(3, 3).copy(),
                                   s[15:18].copy())
        radio = env.sensors["radio"]
        radio.t, radio.next_send = float(f[K.F_RT]), float(f[K.F_RNEXT])
        radio.bias.value, radio.fast.value = self.rb[i].copy(), self.rf[i].copy()
        radio.sent, radio.lost = int(iv[K.I_SENT]), int(iv[K.I_LOST])
        radio.set_link_state([(float(row[0]), _message(row[1:8])) for row in
                              self._ring(self.rq[i], iv[K.I_RHEAD], iv[K.I_RCOUNT])],
                             float(f[K.F_RLAST]))
        radio.latest = _message(self.rmsg[i]) if f[K.F_HAS_MSG] else None
        env.sensors["last_action"].sense(truth)
        camera = env.sensors["camera"]
        camera.truth, camera.t = truth, truth.time

    def _store_link(self, i: int, env: Any) -> None:
        link = env.link
        if link is None:
            return
        iv = self.iv[i]
        link.set_state(self.lactive[i].tolist(),
                       [(float(row[0]), row[1:5].tolist())
                        for row in self._ring(self.lq[i], iv[K.I_LHEAD], iv[K.I_LCOUNT])],
                       float(self.f[i, K.F_LLAST]))

    def _store_air(self, i: int, env: Any) -> None:
        air, a = env.air, self.airs[i]
        if not air.turbulence.enabled:
            return
        air.turbulence.unpack_state(float(a[K.A_U]), a[K.A_X:K.A_X + 2].tolist(),
                                    a[K.A_X + 2:K.A_X + 4].tolist(),
                                    a[K.A_GUST:K.A_GUST + 3].tolist())
        air.wind = self.wind[i].copy()
        if air.mother_moves:
            m = self.moff[i]
            air.offset, air.offset_rate, air.offset_acc = m[0:3].copy(), m[3:6].copy(), \
                m[6:9].copy()

    @staticmethod
    def _ring(q: np.ndarray, head: int, count: int) -> list[np.ndarray]:
        return [q[(head + k) % K.QUEUE] for k in range(count)]


def _message(row: np.ndarray) -> RadioMessage:
    return RadioMessage(float(row[0]), row[1:4].copy(), row[4:7].copy())
