"""Vision: the nested AprilTag on the platform, the downward camera and the tag detector.

No PyBullet here: :class:`CameraModel` makes the view and projection matrices (the
camera's imperfections, noise and motion blur, are in :mod:`.imaging`); the simulator module
renders and :class:`~aerial_recovery_env.sensors.CameraSensor` runs the camera at its rate.

**Tag layout** (paper Fig 9): the platform floor carries one texture, a ``tag36h11`` tag of
id :data:`OUTER_ID` whose 10 x 10 cells (6 x 6 data, a black border ring, a white quiet
ring) span the whole floor, and, inset over its 2 x 2 centre cells, a second ``tag36h11``
tag of id :data:`INNER_ID` one fifth its size. The pair was chosen so the outer tag still
decodes with zero corrected bits when the inner one covers its centre. For a 2 m platform the
outer tag's black square is 1.6 m and the inner one's 0.32 m; both are centred on the
platform frame origin. The texture is drawn from OpenCV's copy of the tag36h11 code table at
first use and cached on disk (nothing is downloaded).

**Camera** (``docs/design.md``, "Sensors"): pinhole, rigidly fixed under the body, optical
axis along ``-z_B``, image top towards the nose. Camera frame C (OpenCV): x right, y down,
z forward, so ``R_BC = [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]``.

**Detection**: ``pupil-apriltags`` (the AprilTag 3 library) finds the tags in the
full-resolution image; the pose of each comes from its four corners through OpenCV's
``solvePnP`` with the planar-square IPPE solver, each of its two solutions refined by
Levenberg-Marquardt, keeping the lower reprojection error, so the error is the image's:
pixel quantisation, range, viewing angle and the planar pose ambiguity.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

OUTER_ID = 0
INNER_ID = 4
TAG_FAMILY = "tag36h11"
TEXTURE_PX = 1000
"""Texture side (px): 100 px per outer cell, 20 px per inner cell."""

R_BC = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Camera axes in the body frame (columns: x_C, y_C, z_C)."""
CAMERA_OFFSET_B = np.array([0.0, 0.0, -0.04])
"""Camera optical centre in the body frame (m): under the CoG."""


@dataclass(frozen=True)
class TagLayout:
    """Sizes of the nested tag for a platform of side ``platform_size`` (m)."""

    platform_size: float

    @property
    def outer_size(self) -> float:
        """Side of the outer tag's black square (m), the detector's ``tag_size``."""
        return 0.8 * self.platform_size

    @property
    def inner_size(self) -> float:
        """Side of the inner tag's black square (m)."""
        return 0.16 * self.platform_size

    def size_of(self, tag_id: int) -> float:
        return self.outer_size if tag_id == OUTER_ID else self.inner_size


def _tag_image(tag_id: int, cell_px: int) -> NDArray[np.uint8]:
    """One tag36h11 tag with its white quiet ring: 10 x 10 cells of ``cell_px``."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    core = cv2.aruco.generateImageMarker(dictionary, tag_id, 8 * cell_px, borderBits=1)
    return cv2.copyMakeBorder(core, cell_px, cell_px, cell_px, cell_px, cv2.BORDER_CONSTANT,
                              value=255)


def nested_tag_image(px: int = TEXTURE_PX) -> NDArray[np.uint8]:
    """The platform texture: outer tag with the inner tag over its 2 x 2 centre cells."""
    cell = px // 10
    img = _tag_image(OUTER_ID, cell)
    inner = _tag_image(INNER_ID, cell // 5)
    s = 4 * cell
    img[s:s + inner.shape[0], s:s + inner.shape[1]] = inner
    return img


def asset_dir() -> Path:
    """Where generated assets are cached: ``$AERIAL_RECOVERY_CACHE`` or the user cache."""
    env = os.environ.get("AERIAL_RECOVERY_CACHE")
    if env:
        return Path(env)
    home = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return home / "aerial_recovery"


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def tag_assets(platform_size: float) -> tuple[str, str]:
    """Paths of the tag texture (PNG) and of a ``platform_size`` square mesh (OBJ) with UVs
    mapping the texture onto it, generated at first use."""
    try:
        root = asset_dir()
        root.mkdir(parents=True, exist_ok=True)
    except OSError:
        root = Path(tempfile.gettempdir()) / "aerial_recovery"
    tex = root / f"nested_tag36h11_{OUTER_ID}_{INNER_ID}_{TEXTURE_PX}.png"
    if not tex.exists():
        ok, buf = cv2.imencode(".png", cv2.cvtColor(nested_tag_image(), cv2.COLOR_GRAY2RGB))
        if not ok:
            raise RuntimeError("could not encode the tag texture")
        _atomic_write(tex, buf.tobytes())
    h = platform_size / 2.0
    mesh = root / f"tag_quad_{platform_size:.4f}.obj"
    if not mesh.exists():
        # image row 0 (v = 1) towards the platform's +x (the mother's nose), image column 0
        # (u = 0) towards +y: a tag read from above with its top to the nose
        obj = (
            f"v {h} {h} 0\nv {h} {-h} 0\nv {-h} {-h} 0\nv {-h} {h} 0\n"
            "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nvn 0 0 1\n"
            "f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1\n"
        )
        _atomic_write(mesh, obj.encode())
    return str(tex), str(mesh)


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics of the downward camera."""

    width: int
    height: int
    fov: float
    """Horizontal field of view (rad)."""

    @property
    def fx(self) -> float:
        return 0.5 * self.width / math.tan(0.5 * self.fov)

    @property
    def fy(self) -> float:
        return self.fx  # square pixels

    @property
    def cx(self) -> float:
        # OpenCV pixel centres sit on integers: a symmetric frustum's centre is (W - 1) / 2
        return 0.5 * (self.width - 1)

    @property
    def cy(self) -> float:
        return 0.5 * (self.height - 1)

    @property
    def matrix(self) -> NDArray[np.float64]:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def vertical_fov(self) -> float:
        return 2.0 * math.atan(0.5 * self.height / self.fy)

    def view_matrix(self, p_wb: NDArray, r_wb: NDArray) -> list[float]:
        """OpenGL view matrix (column-major, 16) of the camera on a body at ``p_wb``,
        ``r_wb``: world to eye, eye looking along -z_eye with y_eye up = -y_C."""
        r_wc = r_wb @ R_BC
        eye = p_wb + r_wb @ CAMERA_OFFSET_B
        # eye axes in W: x_eye = x_C, y_eye = -y_C, z_eye = -z_C
        axes = np.column_stack([r_wc[:, 0], -r_wc[:, 1], -r_wc[:, 2]])
        m = np.eye(4)
        m[:3, :3] = axes.T
        m[:3, 3] = -axes.T @ eye
        return m.T.reshape(-1).tolist()

    def projection_matrix(self, near: float = 0.02, far: float = 100.0) -> list[float]:
        """OpenGL projection (column-major, 16) matching the pinhole intrinsics."""
        t = math.tan(0.5 * self.vertical_fov)
        a = self.width / self.height
        m = np.zeros((4, 4))
        m[0, 0] = 1.0 / (a * t)
        m[1, 1] = 1.0 / t
        m[2, 2] = -(far + near) / (far - near)
        m[2, 3] = -2.0 * far * near / (far - near)
        m[3, 2] = -1.0
        return m.T.reshape(-1).tolist()


@dataclass(frozen=True)
class TagDetection:
    """One decoded tag and its pose in the camera frame."""

    tag_id: int
    level: int
    """1 outer, 2 inner."""
    position_c: NDArray[np.float64]
    """Tag centre in the camera frame (m)."""
    rotation_c: NDArray[np.float64]
    """R_CT, the tag's axes in the camera frame."""
    pixel_area: float
    """Area of the tag's quadrilateral (px^2)."""
    reprojection_error: float
    """RMS corner reprojection error of the chosen pose (px)."""
    corners: NDArray[np.float64] | None = None
    """The four image corners (px, (4, 2))."""

    @property
    def position_b(self) -> NDArray[np.float64]:
        """Tag (= platform) centre relative to the child's CoG, body frame (m)."""
        return R_BC @ self.position_c + CAMERA_OFFSET_B


_DETECTORS: dict[tuple, Any] = {}


def shared_detector(quad_decimate: float, quad_sigma: float) -> Any:
    """One pupil-apriltags detector per setting for the whole process.

    pupil-apriltags 1.0.4 frees the tag family before the detector that still points into it
    in ``Detector.__del__``, which segfaults at random (pupil-labs/apriltags issues #46, #52).
    The subclass frees them in the right order, and sharing one detector per setting means
    environments never create or destroy one per episode.
    """
    key = (quad_decimate, quad_sigma)
    if key not in _DETECTORS:
        from pupil_apriltags import Detector

        class _SafeDetector(Detector):
            def __del__(self) -> None:
                ptr = getattr(self, "tag_detector_ptr", None)
                if ptr is None:
                    return
                self.tag_detector_ptr = None
                self.libc.apriltag_detector_destroy.restype = None
                self.libc.apriltag_detector_destroy(ptr)
                for tf in self.tag_families.values():
                    self.libc.tag36h11_destroy.restype = None
                    self.libc.tag36h11_destroy(tf)

        _DETECTORS[key] = _SafeDetector(families=TAG_FAMILY, nthreads=1,
                                        quad_decimate=quad_decimate, quad_sigma=quad_sigma,
                                        refine_edges=True, decode_sharpening=0.25)
    return _DETECTORS[key]


AMBIGUITY_RATIO = 3.0
"""The second IPPE pose is refined only when it reprojects within this factor of the first."""


class TagDetector:
    """pupil-apriltags detector plus IPPE pose, reused across frames and episodes."""

    def __init__(self, layout: TagLayout, camera: CameraModel, quad_decimate: float = 1.0) -> None:
        self.layout = layout
        self.camera = camera
        # quad_sigma: a 0.8 px Gaussian before quad finding keeps sensor noise from spawning
        # thousands of candidate quads (5 ms -> 1.5 ms a frame at 2 grey levels of noise);
        # decoding still reads the unblurred image
        self._detector = shared_detector(quad_decimate, 0.8)
        self._k = camera.matrix
        self._objects = {tid: self._object_points(layout.size_of(tid))
                         for tid in (OUTER_ID, INNER_ID)}

    @staticmethod
    def _object_points(size: float) -> NDArray[np.float64]:
        # pupil-apriltags corner order, in the tag frame (x right, y down as in the image)
        h = size / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def detect(self, gray: NDArray[np.uint8], roi: tuple[int, int, int, int] | None = None,
               decimate: float = 1.0, best_only: bool = False) -> list[TagDetection]:
        """All nested-layout tags in a grayscale image, with their poses.

        ``roi`` ``(x0, y0, x1, y1)`` (px) searches only that window of the image (the poses
        still use the whole camera model); ``decimate`` 2 finds the quads on a half-size copy
        (the corners are still refined on the full image), for tags large in the frame;
        ``best_only`` solves the pose of only the tag :meth:`best` would pick (the largest
        whose pose solves) and returns just that one."""
        x0 = y0 = 0
        if roi is not None:
            x0, y0, x1, y1 = roi
            gray = np.ascontiguousarray(gray[y0:y1, x0:x1])
        detector = self._detector if decimate == 1.0 else shared_detector(decimate, 0.8)
        found = []
        for d in detector.detect(gray):
            if d.tag_id not in self._objects or d.hamming > 2:
                continue
            corners = np.asarray(d.corners, dtype=np.float64) + (x0, y0)
            x, y = corners[:, 0], corners[:, 1]
            area = 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))
            found.append((area, d.tag_id, corners))
        if best_only:
            found.sort(key=lambda f: -f[0])
        out = []
        for area, tag_id, corners in found:
            pose = self._pose(tag_id, corners)
            if pose is None:
                continue
            t, r, err = pose
            out.append(TagDetection(tag_id, 1 if tag_id == OUTER_ID else 2, t, r, area, err,
                                    corners))
            if best_only:
                break
        return out

    def _pose(self, tag_id: int, corners: NDArray[np.float64]
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
        """Tag position and R_CT in the camera frame and the RMS reprojection error (px),
        or None when no pose with the tag in front of the camera solves."""
        obj = self._objects[tag_id]
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
            obj, corners, self._k, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if n == 0:
            return None
        # IPPE's two candidates (the planar pose ambiguity) are closed-form and degrade
        # near fronto-parallel views (cm-level errors at 1 m); a Levenberg-Marquardt
        # refinement of each on the corner reprojection error fixes that. A second candidate
        # that reprojects over AMBIGUITY_RATIO times worse is not refined: measured on 146
        # poses, it never won (the pose moved by at most 4e-6 m), and 90 % of poses skip it
        errs = np.ravel(errs)
        if n == 2 and errs[1] > AMBIGUITY_RATIO * errs[0]:
            rvecs, tvecs = rvecs[:1], tvecs[:1]
        best_err, r, t = math.inf, None, None
        for rv, tv in zip(rvecs, tvecs):
            rv, tv = cv2.solvePnPRefineLM(obj, corners, self._k, None, rv.copy(), tv.copy())
            proj, _ = cv2.projectPoints(obj, rv, tv, self._k, None)
            err = float(np.sqrt(((proj.reshape(-1, 2) - corners) ** 2).sum(axis=1).mean()))
            if err < best_err:
                best_err, r, t = err, cv2.Rodrigues(rv)[0], np.asarray(tv).reshape(3)
        if t is None or t[2] <= 0.0:
            return None
        return t, r, best_err

    @staticmethod
    def best(detections: list[TagDetection]) -> TagDetection | None:
        """The detection to trust: the largest in the image (finest pixel resolution)."""
        return max(detections, key=lambda d: d.pixel_area) if detections else None


@dataclass(frozen=True)
class TagFix:
    """The newest tag detection as the onboard computer holds it."""

    stamp: float
    """Time of the frame (s)."""
    level: int
    position_b: NDArray[np.float64]
    """Platform centre relative to the child's CoG at ``stamp``, body frame (m)."""
