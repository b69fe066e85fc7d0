"""The PyBullet world: the one module that owns a PyBullet client and calls PyBullet.

It builds the bodies, integrates the child under the wrench the dynamics module computes
(:meth:`BulletWorld.advance_child`), reports contacts and poses, holds the electromagnet's
constraint and renders the downward camera and the chase camera.

Bodies: the ground plane, the child quadrotor (one rigid box, the rotor-disc envelope, with
the Table 3 mass and inertia) and the mother (airframe as the base; the platform with its rim
as link 0; the tag as a visual-only link 1). Every call passes ``physicsClientId``, so many
simulations live side by side in one process.

Modelling choices, and why:

* World gravity is zero and the child's weight is applied as part of its force each physics
  step. The mother then floats at the velocity we set, with no gravity to cancel.
* The mother flies a prescribed trajectory and is not pushed by the child (design
  document, "The mother"): her pose and velocity are reset every control step and she
  coasts at that velocity in between (over 10 ms the coast differs from the true turn by
  about 0.1 mm). Her contact mass is 1000 kg rather than Table 3's 5 kg so a touchdown
  impulse does not move her within a control step; Table 3's mass plays no role in a
  prescribed motion.
* Contact between the child and the ground, platform or airframe is PyBullet's own.
  Capture (the electromagnet) is a fixed constraint created by :meth:`BulletWorld.capture`.
* A reset is only recorded, and handed to PyBullet (:meth:`BulletWorld.sync`) by the first
  method that asks it: in free flight both bodies are reset every control step and PyBullet
  has nothing to do with them until contact is possible or a frame is drawn. Meanwhile
  :meth:`BulletWorld.child_state` answers as PyBullet would, bit for bit: positions and
  velocities come back exact, the quaternion through Bullet's matrix (``bullet_quaternion``).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from .chase import chase_angles, chase_eye
from .config import QuadrotorParams, Scenario
from .geometry import GROUND_RGB, Box, airframe_boxes, platform_boxes
from .rotations import bullet_quaternion
from .vision import tag_assets


def _import_pybullet() -> Any:
    """PyBullet, imported with stderr closed: its import prints its build time there, on
    every command and worker process."""
    try:
        saved = os.dup(2)
    except OSError:  # no file descriptor 2 (an embedded interpreter): import as is
        import pybullet

        return pybullet
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)
    return pybullet


pb = _import_pybullet()

MOTHER_CONTACT_MASS = 1000.0
"""Mass (kg) the contact solver sees for the mother; see the module docstring."""

TAG_LINK = 1
PLATFORM_LINK = 0


def _floats(v: np.ndarray | tuple | list) -> list[float] | tuple:
    return v.tolist() if isinstance(v, np.ndarray) else v


def _connect_gui() -> int:
    """PyBullet's GUI client, or a clear error where there is no display for it."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise RuntimeError("render_mode='human' opens PyBullet's GUI window and needs a "
                           "display, but DISPLAY is not set. Run under a virtual display "
                           "(xvfb-run python ...) or use render_mode='rgb_array' (frames, e.g. "
                           "for gymnasium.wrappers.RecordVideo).")
    cid = pb.connect(pb.GUI, options="--width=960 --height=720")
    if cid < 0:
        raise RuntimeError("could not open PyBullet's GUI window (a process can hold one GUI "
                           "client: close the other human-mode environment first)")
    for flag in (pb.COV_ENABLE_GUI, pb.COV_ENABLE_SHADOWS):
        pb.configureDebugVisualizer(flag, 0, physicsClientId=cid)
    return cid


class BulletWorld:
    """One PyBullet client with the ground, the child and the mother: DIRECT, or with
    ``gui`` PyBullet's GUI window (the same physics, drawn in a window: ``render_mode=
    "human"``)."""

    def __init__(self, scenario: Scenario, child: QuadrotorParams,
                 renderer: str = "tiny", gui: bool = False) -> None:
        if gui:
            self.cid = _connect_gui()
        else:
            self.cid = pb.connect(pb.DIRECT)
            if self.cid < 0:
                raise RuntimeError("could not start a PyBullet DIRECT client")
        self.closed = False
        self.renderer = pb.ER_TINY_RENDERER
        if renderer == "egl":
            self._load_egl()
        self.dt = 1.0 / scenario.physics_hz
        cid = self.cid
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0.0, 0.0, 0.0, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=0,
                                     deterministicOverlappingPairs=1, physicsClientId=cid)
        self.ground = self._make_ground()
        self._child_params = child
        self._child_shapes = self._make_child_shapes(child)
        self.child = self._make_child()
        self.mother = self._make_mother(scenario, gui)
        self._constraint: int | None = None
        self._pending: dict[int, tuple] = {}  # the resets not yet handed to PyBullet
        self._child_now: tuple | None = None  # the child's state as PyBullet would report it

    def _load_egl(self) -> None:
        """Hardware rendering through PyBullet's EGL plugin (same images in distribution)."""
        import pkgutil

        loader = pkgutil.get_loader("eglRenderer")
        plugin = -1
        if loader is not None:
            plugin = pb.loadPlugin(loader.get_filename(), "_eglRendererPlugin",
                                   physicsClientId=self.cid)
        if plugin < 0:
            pb.disconnect(physicsClientId=self.cid)
            self.closed = True
            raise RuntimeError("renderer='egl' needs PyBullet's eglRenderer plugin and an EGL "
                               "driver; none was found here. Use renderer='tiny' (CPU).")
        self.renderer = pb.ER_BULLET_HARDWARE_OPENGL

    # --- construction --------------------------------------------------------------------
    def _make_ground(self) -> int:
        cid = self.cid
        col = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[300.0, 300.0, 0.001],
                                   rgbaColor=[*GROUND_RGB, 1.0], physicsClientId=cid)
        body = pb.createMultiBody(0.0, col, vis, basePosition=[0, 0, 0], physicsClientId=cid)
        pb.changeDynamics(body, -1, lateralFriction=0.9, restitution=0.0, physicsClientId=cid)
        return body

    def _make_child_shapes(self, params: QuadrotorParams) -> tuple[int, int]:
        cid = self.cid
        hx, hy, hz = params.half_extents
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=cid)
        a = params.arm_length / math.sqrt(2.0)
        shapes = [pb.GEOM_BOX] + [pb.GEOM_CYLINDER] * 4 + [pb.GEOM_BOX]
        half = [[0.07, 0.07, 0.03]] + [[0, 0, 0]] * 4 + [[0.03, 0.012, 0.012]]
        radii = [0.0] + [0.11] * 4 + [0.0]
        lengths = [0.0] + [0.01] * 4 + [0.0]
        pos = [[0, 0, 0], [a, a, 0.03], [a, -a, 0.03], [-a, -a, 0.03], [-a, a, 0.03],
               [0.09, 0, 0]]
        colors = [[0.15, 0.15, 0.18, 1]] + [[0.85, 0.2, 0.15, 1]] * 2 + \
                 [[0.2, 0.2, 0.8, 1]] * 2 + [[1.0, 0.8, 0.0, 1]]
        vis = pb.createVisualShapeArray(shapeTypes=shapes, halfExtents=half, radii=radii,
                                        lengths=lengths, visualFramePositions=pos,
                                        rgbaColors=colors, physicsClientId=cid)
        return col, vis

    def _make_child(self) -> int:
        cid, params = self.cid, self._child_params
        col, vis = self._child_shapes
        body = pb.createMultiBody(params.mass, col, vis,
                                  basePosition=[0, 0, params.half_extents[2]],
                                  physicsClientId=cid)
        pb.changeDynamics(body, -1, localInertiaDiagonal=list(params.inertia),
                          linearDamping=0.0, angularDamping=0.0, lateralFriction=0.8,
                          restitution=0.0, physicsClientId=cid)
        return body

    def _make_mother(self, sc: Scenario, gui: bool) -> int:
        cid = self.cid

        def shapes(boxes: list[Box]) -> tuple[int, int]:
            kw = dict(shapeTypes=[pb.GEOM_BOX] * len(boxes),
                      halfExtents=[list(b.half) for b in boxes], physicsClientId=cid)
            col = pb.createCollisionShapeArray(
                collisionFramePositions=[list(b.center) for b in boxes], **kw)
            vis = pb.createVisualShapeArray(
                visualFramePositions=[list(b.center) for b in boxes],
                rgbaColors=[[*b.rgb, 1.0] for b in boxes], **kw)
            return col, vis

        base_col, base_vis = shapes(airframe_boxes())
        plat_col, plat_vis = shapes(platform_boxes(sc))
        # a visual-only quad a hair above the plate that carries the nested-tag texture
        texture_path, mesh_path = tag_assets(sc.platform_size)
        tag_vis = pb.createVisualShape(pb.GEOM_MESH, fileName=mesh_path, meshScale=[1, 1, 1],
                                       visualFramePosition=[0, 0, 1e-3],
                                       rgbaColor=[1, 1, 1, 1], physicsClientId=cid)
        body = pb.createMultiBody(
            MOTHER_CONTACT_MASS, base_col, base_vis, basePosition=[0, 0, 50],
            linkMasses=[1.0, 0.01], linkCollisionShapeIndices=[plat_col, -1],
            linkVisualShapeIndices=[plat_vis, tag_vis],
            linkPositions=[[0, 0, sc.platform_height], [0, 0, 0]],
            linkOrientations=[[0, 0, 0, 1]] * 2, linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 1],
            linkJointTypes=[pb.JOINT_FIXED] * 2, linkJointAxis=[[0, 0, 1]] * 2,
            physicsClientId=cid)
        for link in (-1, PLATFORM_LINK, TAG_LINK):
            pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0,
                              lateralFriction=0.8, restitution=0.0, physicsClientId=cid)
        # loaded once per client, never per episode, and only once PyBullet draws the scene
        # (the GUI, or its first camera image): most worlds never do, and the load is a
        # third of a world's construction
        self.tag_texture: int | None = None
        self._tag_texture_path = texture_path
        if gui:
            self._load_tag_texture(body)
        return body

    def _load_tag_texture(self, mother: int) -> None:
        self.tag_texture = pb.loadTexture(self._tag_texture_path, physicsClientId=self.cid)
        pb.changeVisualShape(mother, TAG_LINK, textureUniqueId=self.tag_texture,
                             physicsClientId=self.cid)

    # --- state -----------------------------------------------------------------------------
    def new_child(self, params: QuadrotorParams | None = None) -> None:
        """Replace the child body by a fresh one (same shapes, no new memory; ``params``
        changes its mass and inertia, for domain randomisation).

        Bullet keeps contact manifolds and solver warm-start impulses per body pair, and
        ``restoreState`` does not clear all of them; a fresh body does, so an episode never
        depends on the ones before it (same seed, same episode, bit for bit).
        """
        self.release()
        self._pending.pop(self.child, None)
        self._child_now = None
        pb.removeBody(self.child, physicsClientId=self.cid)
        if params is not None:
            self._child_params = params
        self.child = self._make_child()

    def set_child_state(self, position: np.ndarray, quaternion: np.ndarray,
                        velocity: np.ndarray, angular_velocity_w: np.ndarray) -> None:
        # float arrays or sequences of floats (as the environment passes them): the held state
        # is then exactly what PyBullet would report
        state = tuple(map(_floats, (position, quaternion, velocity, angular_velocity_w)))
        self._pending[self.child] = state
        self._child_now = (tuple(state[0]), bullet_quaternion(*state[1]), tuple(state[2]),
                           tuple(state[3]))

    def set_mother_state(self, position: np.ndarray, quaternion: np.ndarray,
                         velocity: np.ndarray, angular_velocity_w: np.ndarray) -> None:
        self._pending[self.mother] = tuple(map(_floats, (position, quaternion, velocity,
                                                         angular_velocity_w)))

    def sync(self, forget: bool = True) -> None:
        """Hand PyBullet the resets held back (module docstring). Call it before using the
        client directly: with ``forget`` the child's state is read back from PyBullet."""
        cid = self.cid
        for body, (pos, quat, vel, angw) in self._pending.items():
            pb.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=cid)
            pb.resetBaseVelocity(body, vel, angw, physicsClientId=cid)
        self._pending.clear()
        if forget:
            self._child_now = None

    def child_state(self) -> tuple[tuple[float, ...], tuple[float, ...],
                                   tuple[float, ...], tuple[float, ...]]:
        """Position (m), quaternion (x, y, z, w), velocity (m/s), angular velocity (rad/s, W)."""
        if self._child_now is None:
            cid = self.cid
            pos, quat = pb.getBasePositionAndOrientation(self.child, physicsClientId=cid)
            vel, ang = pb.getBaseVelocity(self.child, physicsClientId=cid)
            self._child_now = (pos, quat, vel, ang)
        return self._child_now

    def platform_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Platform frame now, from the simulator: origin (m, W), R_WP, velocity of the
        origin (m/s, W) and angular velocity (rad/s, W). Exact within a control step, where
        the environment's mother state is from the step's start."""
        self.sync(False)
        st = pb.getLinkState(self.mother, PLATFORM_LINK, computeLinkVelocity=True,
                             computeForwardKinematics=True, physicsClientId=self.cid)
        r = np.array(pb.getMatrixFromQuaternion(st[5], physicsClientId=self.cid)).reshape(3, 3)
        return np.asarray(st[4]), r, np.asarray(st[6]), np.asarray(st[7])

    def advance_child(self, substeps: int,
                      wrench: Callable[[int, tuple, tuple, tuple, tuple], tuple | None],
                      after: Callable[[tuple, tuple, tuple], bool], first: int = 0) -> None:
        """Run physics steps ``first`` to ``substeps - 1`` of the child.

        Each step reads the child's state, asks ``wrench(k, pos, quat, vel, angw)`` for the
        force and torque (W) to apply (None: apply nothing and do not step, the captured
        child rides on the constraint), steps the world and calls ``after(out, pos, vel)``
        with ``wrench``'s answer and the state before the step; True from it stops the
        loop. (The hot path: PyBullet's functions are bound once per call.)
        """
        self.sync()
        cid, child = self.cid, self.child
        get_pose, get_vel = pb.getBasePositionAndOrientation, pb.getBaseVelocity
        apply_force, apply_torque = pb.applyExternalForce, pb.applyExternalTorque
        step_sim, world_frame = pb.stepSimulation, pb.WORLD_FRAME
        for k in range(first, substeps):
            pos, quat = get_pose(child, physicsClientId=cid)
            vel, angw = get_vel(child, physicsClientId=cid)
            out = wrench(k, pos, quat, vel, angw)
            if out is None:
                continue
            apply_force(child, -1, out[0], pos, world_frame, physicsClientId=cid)
            apply_torque(child, -1, out[1], world_frame, physicsClientId=cid)
            step_sim(physicsClientId=cid)
            self._child_now = None
            if after(out, pos, vel):
                break

    def contact_kinds(self, with_ground: bool, with_mother: bool) -> set[str]:
        """The kinds of body the child touches (``ground``, ``platform``, ``airframe``),
        asked only where one is possible (on the ground this runs every physics step)."""
        self.sync(False)
        kinds: set[str] = set()
        cid = self.cid
        if with_mother:
            for c in pb.getContactPoints(self.child, self.mother, physicsClientId=cid):
                kinds.add("platform" if c[4] == PLATFORM_LINK else "airframe")
        if with_ground and pb.getContactPoints(self.child, self.ground, physicsClientId=cid):
            kinds.add("ground")
        return kinds

    # --- capture ---------------------------------------------------------------------------
    def capture(self) -> None:
        """Fix the child to the platform where it is now (the electromagnet)."""
        if self._constraint is not None:
            return
        self.sync(False)
        cid = self.cid
        state = pb.getLinkState(self.mother, PLATFORM_LINK, computeForwardKinematics=True,
                                physicsClientId=cid)
        p_link, q_link = state[4], state[5]
        p_child, q_child = pb.getBasePositionAndOrientation(self.child, physicsClientId=cid)
        inv_p, inv_q = pb.invertTransform(p_link, q_link)
        rel_p, rel_q = pb.multiplyTransforms(inv_p, inv_q, p_child, q_child)
        self._constraint = pb.createConstraint(
            self.mother, PLATFORM_LINK, self.child, -1, pb.JOINT_FIXED, [0, 0, 0],
            parentFramePosition=rel_p, childFramePosition=[0, 0, 0],
            parentFrameOrientation=rel_q, physicsClientId=cid)

    def release(self) -> None:
        if self._constraint is not None:
            pb.removeConstraint(self._constraint, physicsClientId=self.cid)
            self._constraint = None

    @property
    def captured(self) -> bool:
        return self._constraint is not None

    # --- rendering -------------------------------------------------------------------------
    def render(self, width: int, height: int, view: list[float],
               projection: list[float]) -> np.ndarray:
        """RGB image (height, width, 3) uint8 through ``getCameraImage``."""
        self.sync(False)
        if self.tag_texture is None:
            self._load_tag_texture(self.mother)
        img = pb.getCameraImage(width, height, viewMatrix=view, projectionMatrix=projection,
                                renderer=self.renderer, shadow=0,
                                flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=self.cid)
        rgba = np.asarray(img[2], dtype=np.uint8).reshape(height, width, 4)
        return rgba[:, :, :3].copy()

    def render_chase(self, position: np.ndarray, rotation: np.ndarray, width: int = 480,
                     height: int = 360) -> np.ndarray:
        """A chase-camera RGB frame: 5 m behind the child along its heading, 2.5 m up."""
        eye = chase_eye(position, rotation)
        view = pb.computeViewMatrix(eye.tolist(), position.tolist(), [0, 0, 1],
                                    physicsClientId=self.cid)
        proj = pb.computeProjectionMatrixFOV(60.0, width / height, 0.1, 300.0,
                                             physicsClientId=self.cid)
        return self.render(width, height, view, proj)

    def show(self, position: np.ndarray, rotation: np.ndarray) -> None:
        """Point the GUI window's camera as the chase camera (``gui`` worlds only)."""
        self.sync(False)
        dist, yaw, pitch = chase_angles(rotation)
        pb.resetDebugVisualizerCamera(dist, yaw, pitch, _floats(position),
                                      physicsClientId=self.cid)

    def bare_step_seconds(self, n: int = 5000, repeats: int = 5) -> float:
        """Median wall time (s) of one bare ``stepSimulation`` of this world (``repeats`` runs
        of ``n``), for the benchmarks' floor; it moves the world, so measure at the end."""
        import statistics
        import time

        self.sync()
        cid, step_sim, runs = self.cid, pb.stepSimulation, []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n):
                step_sim(physicsClientId=cid)
            runs.append((time.perf_counter() - t0) / n)
        return statistics.median(runs)

    def check_open(self) -> None:
        if self.closed:
            raise RuntimeError("this environment was closed; make a new one")

    def num_bodies(self) -> int:
        return pb.getNumBodies(physicsClientId=self.cid)

    def close(self) -> None:
        if not self.closed:
            try:
                pb.disconnect(physicsClientId=self.cid)
            finally:
                self.closed = True
