"""The downward camera and the AprilTag detector as one sensor.

At ``camera_rate_hz`` it renders the true scene from the camera's pose (PyBullet's renderer
through the world, or the planar renderer), degrades the frame (noise, motion blur from the
body rates over the exposure, auto-exposure wander), runs the detector and holds the newest
tag fix: the platform centre relative to the CoG in the body frame, stamped with the frame's
time. Dropped frames (``camera_dropout``) decode nothing. A frame's result (its fix, or that
it found none) becomes available ``vision_latency`` after its exposure, the time the onboard
computer takes to detect and solve the pose; the fix keeps the exposure's stamp, so its age in
the observation includes that latency and a filter can fuse it at its true age. In ``vision``
mode it also keeps the frame, downsampled to ``image_size``, for the image observation (at
once: the raw frame needs no processing).
"""

from __future__ import annotations

import collections
import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..config import QuadrotorParams, Scenario
from ..geometry import airframe_boxes, platform_boxes
from ..imaging import degrade, motion_blur, pixel_noise_draw
from ..observation import NO_MESSAGE_AGE, ObsField
from ..render import PlanarRenderer
from ..truth import Truth
from ..vision import (
    CAMERA_OFFSET_B,
    R_BC,
    CameraModel,
    TagDetection,
    TagDetector,
    TagFix,
    TagLayout,
    nested_tag_image,
)
from .base import Sensor

EXPOSURE_TIME = 2.0
"""Correlation time (s) of the auto-exposure wander (``camera_exposure_variation``)."""


ROI_PAD = 4
"""Pixels added around the platform's projected outline to make the search window."""
DECIMATE_SIDE = 64.0
"""Find quads at half size when the last frame's tag was wider than this (px)."""


ROI_MIN = 32
"""Smallest side (px) of a search window."""


def _widen(lo: int, hi: int, size: int) -> tuple[int, int]:
    """``[lo, hi)`` grown about its middle to at least ``ROI_MIN``, within ``[0, size)``."""
    if hi - lo >= ROI_MIN:
        return lo, hi
    lo = max(0, min((lo + hi - ROI_MIN) // 2, size - ROI_MIN))
    return lo, min(size, lo + ROI_MIN)


class CameraSensor(Sensor):
    """Renders, degrades and decodes the downward camera's frames."""

    name = "camera"
    stream = "camera"
    FIELDS = (
        ObsField("tag_detected", 1, 1.0, 1.0, "", "1 if the latest camera frame decoded a tag",
                 nonneg=True),
        ObsField("tag_position", 3, 10.0, 10.0, "m",
                 "platform centre relative to the CoG from the last detection, body frame"),
        ObsField("tag_age", 1, 1.0, NO_MESSAGE_AGE, "s",
                 "age of that detection (10 before the first one)", nonneg=True),
        ObsField("tag_level", 1, 1.0, 2.0, "", "tag used: 0 none yet, 1 outer, 2 inner",
                 nonneg=True),
    )

    def attach(self, scenario: Scenario, child: QuadrotorParams, world: Any,
               observation: str) -> None:
        sc = scenario
        self.world = world
        self.keep_image = observation == "vision"
        self.camera_model = CameraModel(sc.camera_resolution, sc.camera_resolution,
                                        sc.camera_fov)
        self.tag_layout = TagLayout(sc.platform_size)
        self.detector: TagDetector | None = None
        self._planar: PlanarRenderer | None = None
        if sc.camera:
            # built once: the detector and the renderer are reused across steps and resets
            self.detector = TagDetector(self.tag_layout, self.camera_model)
            if sc.camera_renderer == "planar":
                self._planar = PlanarRenderer(self.camera_model.matrix, sc.camera_resolution,
                                              sc.camera_resolution, airframe_boxes(),
                                              platform_boxes(sc), sc.platform_size,
                                              nested_tag_image())
            self._projection = self.camera_model.projection_matrix()
        self.scenario = sc
        self.image = np.zeros((sc.image_size, sc.image_size, 1), dtype=np.uint8)

    def reset(self, scenario: Scenario, rng: np.random.Generator, truth: Truth) -> None:
        sc = self.scenario = scenario
        self.rng = rng
        self.t = 0.0
        self.truth = truth
        self.tag_fix: TagFix | None = None
        self.tag_seen_last_frame = False
        self.frames = 0
        self.last_gray: NDArray[np.uint8] | None = None
        self.image = np.zeros((sc.image_size, sc.image_size, 1), dtype=np.uint8)
        self._next_frame = 0.0
        self._log_exposure = 0.0
        self.exposure_gain = 1.0
        self._pending: collections.deque[tuple[float, bool, TagFix | None]] = \
            collections.deque()
        self._decimate = 1.0
        h = 0.5 * sc.platform_size
        self._plate = np.array([[h, h, -h, -h], [h, -h, h, -h], [0.0, 0.0, 0.0, 0.0]])

    # ------------------------------------------------------------------------------------
    def render_camera(self) -> NDArray[np.uint8]:
        """The full-resolution grayscale image of the true scene now, before noise and blur
        (H, W) uint8."""
        p, r = self.truth.position, self.truth.rotation
        p_wc = p + r @ CAMERA_OFFSET_B
        r_wc = r @ R_BC
        if self._planar is not None:
            p_wp, r_wp, _, _ = self.world.platform_pose()
            # the mother's CoG pose follows from the platform link's (fixed offset along z)
            return self._planar.render(p_wc, r_wc, p_wp - self.scenario.platform_height
                                       * r_wp[:, 2], r_wp, p_wp, r_wp)
        n = self.scenario.camera_resolution
        view = self.camera_model.view_matrix(p, r)
        rgb = self.world.render(n, n, view, self._projection)
        return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)

    def grab_frame(self, rng: np.random.Generator | None = None
                   ) -> tuple[NDArray[np.uint8], list[TagDetection]]:
        """One frame of the true scene now, with the configured noise and motion blur, and
        the detector's tags in it. Changes no state (``rng`` defaults to a fixed-seed
        generator); :meth:`sense` calls it at the camera rate."""
        if self.detector is None:
            raise RuntimeError("the camera is off (camera=False)")
        gray = self._exposed(np.random.default_rng(0) if rng is None else rng)
        return gray, self.detector.detect(gray)

    def _exposed(self, rng: np.random.Generator) -> NDArray[np.uint8]:
        """The true scene now with the exposure's gain, blur and noise."""
        sc, gain = self.scenario, self.exposure_gain
        blur, angle = motion_blur(self.camera_model.fx, sc.camera_exposure_time * gain,
                                  self.truth.body_rate)
        return degrade(self.render_camera(), rng, sc.camera_noise, blur, angle, exposure=gain)

    def _frame(self, rng: np.random.Generator, roi: tuple[int, int, int, int] | None
               ) -> tuple[NDArray[np.uint8], list[TagDetection]]:
        """One frame as :meth:`grab_frame` takes it, but with ``camera_roi`` the detector
        searches only ``roi``, the platform's projected outline (where the tag can be;
        nothing when it is out of view), finds quads at half size when the last frame's tag
        was large (the whole outline again at full size if that finds none), and solves the
        pose of the one tag it will use (design document, "Speed")."""
        if not self.scenario.camera_roi:
            return self.grab_frame(rng)
        gray = self._exposed(rng)
        detections: list[TagDetection] = []
        if roi is not None:
            detections = self.detector.detect(gray, roi, self._decimate, best_only=True)
            if not detections and self._decimate != 1.0:
                detections = self.detector.detect(gray, roi, 1.0, best_only=True)
        self._decimate = (2.0 if detections and math.sqrt(detections[0].pixel_area)
                          > DECIMATE_SIDE else 1.0)
        return gray, detections

    def platform_window(self) -> tuple[int, int, int, int] | None:
        """The image window ``(x0, y0, x1, y1)`` (px) that holds the platform's projected
        outline now, padded by ``ROI_PAD``; the whole frame when a plate corner is near or
        behind the camera; None when the outline misses the image (the tag lies inside the
        plate, so it cannot be seen)."""
        p, r = self.truth.position, self.truth.rotation
        p_wc = p + r @ CAMERA_OFFSET_B
        r_cw = (r @ R_BC).T
        p_wp, r_wp, _, _ = self.world.platform_pose()
        corners_c = r_cw @ (p_wp[:, None] + r_wp @ self._plate - p_wc[:, None])
        z = corners_c[2]
        cam = self.camera_model
        w, h = cam.width, cam.height
        if np.any(z < 0.05):
            return 0, 0, w, h
        u = cam.fx * corners_c[0] / z + cam.cx
        v = cam.fy * corners_c[1] / z + cam.cy
        x0, x1 = max(0, int(u.min()) - ROI_PAD), min(w, int(math.ceil(u.max())) + ROI_PAD)
        y0, y1 = max(0, int(v.min()) - ROI_PAD), min(h, int(math.ceil(v.max())) + ROI_PAD)
        if x1 <= x0 or y1 <= y0:
            return None
        # at least ROI_MIN a side (the detector cannot take a sliver of an image)
        x0, x1 = _widen(x0, x1, w)
        y0, y1 = _widen(y0, y1, h)
        return x0, y0, x1, y1

    def sense(self, truth: Truth) -> None:
        """Take a frame if one is due (render, degrade, detect) and deliver the results
        whose processing has finished."""
        self.truth = truth
        self.t = truth.time
        self._expose()
        pending = self._pending
        while pending and pending[0][0] <= self.t + 1e-9:
            _, seen, fix = pending.popleft()
            self.tag_seen_last_frame = seen
            if fix is not None:
                self.tag_fix = fix

    def _expose(self) -> None:
        sc = self.scenario
        if not sc.camera or self.t + 1e-9 < self._next_frame:
            return
        self._next_frame += 1.0 / sc.camera_rate_hz
        rng = self.rng
        if sc.camera_exposure_variation > 0.0:
            # auto-exposure wander: log gain is Gauss-Markov with a 2 s correlation time
            a = math.exp(-1.0 / (sc.camera_rate_hz * EXPOSURE_TIME))
            self._log_exposure = a * self._log_exposure + sc.camera_exposure_variation * \
                math.sqrt(1.0 - a * a) * float(rng.standard_normal())
            self.exposure_gain = math.exp(self._log_exposure)
        due = self.t + sc.vision_latency
        if sc.camera_dropout > 0.0 and rng.random() < sc.camera_dropout:
            self._pending.append((due, False, None))
            return
        roi = self.platform_window() if sc.camera_roi else None
        if sc.camera_roi and not self.keep_image and roi is None:
            # nothing to see and no image wanted: the frame's draws, as if it were taken
            if sc.camera_noise > 0.0:
                pixel_noise_draw(rng, (sc.camera_resolution, sc.camera_resolution))
            self.frames += 1
            self._pending.append((due, False, None))
            return
        gray, detections = self._frame(rng, roi)
        self.last_gray = gray
        self.frames += 1
        best = TagDetector.best(detections)
        fix = None if best is None else TagFix(self.t, best.level, best.position_b)
        self._pending.append((due, best is not None, fix))
        if self.keep_image:
            n = sc.image_size
            small = cv2.resize(gray, (n, n), interpolation=cv2.INTER_AREA)
            self.image = small.reshape(n, n, 1)

    def contribute(self, out: dict[str, Any]) -> None:
        fix = self.tag_fix
        if fix is None:
            out.update(tag_detected=0.0, tag_position=np.zeros(3), tag_age=NO_MESSAGE_AGE,
                       tag_level=0.0)
        else:
            out.update(tag_detected=float(self.tag_seen_last_frame),
                       tag_position=fix.position_b, tag_age=self.t - fix.stamp,
                       tag_level=float(fix.level))
