"""A fast renderer of what the downward camera sees. NumPy and OpenCV, no PyBullet.

Why it exists: PyBullet's CPU TinyRenderer takes 20-50 ms for one 256 x 256 frame of this
scene (measured by ``benchmarks/vision.py``), so a 30 Hz camera alone would hold the
environment below real time. The downward camera's scene is a handful of planar faces: the
ground, the platform floor with its tag texture, the rim walls and the mother's airframe
boxes. This renderer draws exactly those faces, from the same geometry the PyBullet bodies are
built from (:mod:`aerial_recovery_env.geometry`) and the simulator's poses, by perspective
warping of the tag texture (one homography) and filling of the projected, near-plane-clipped
solid faces back to front, with Lambert shading fitted to TinyRenderer's. A test checks that
its images match TinyRenderer's and that the detector finds the same tags in both; choose
``camera_renderer="tiny"`` (or ``"egl"`` with a GPU) to render through PyBullet instead.

Not drawn: the child itself (it is behind the camera) and shadows (TinyRenderer draws none
either with ``shadow=0``).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from .geometry import GROUND_RGB, Box

SKY_GREY = 178
"""Background grey where a ray meets no surface (TinyRenderer's clear colour, grey)."""
LIGHT_DIR = np.array([0.0, 0.0, 1.0])
AMBIENT, DIFFUSE = 0.55, 0.385
"""Shade = albedo * (AMBIENT + DIFFUSE * max(0, n . l)); fitted so an up-facing white surface
renders 239 and the ground 116, as TinyRenderer does."""
NEAR = 0.01


def grey(rgb: tuple[float, float, float]) -> float:
    return 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]


_FACES = [  # (axis, sign) of each box face's outward normal
    (0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)]


def _face_corners(box: Box, axis: int, sign: float) -> NDArray[np.float64]:
    c, h = np.asarray(box.center), np.asarray(box.half)
    u, v = [a for a in range(3) if a != axis]
    out = []
    for su, sv in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        p = c.copy()
        p[axis] += sign * h[axis]
        p[u] += su * h[u]
        p[v] += sv * h[v]
        out.append(p)
    return np.array(out)


def _clip_near(poly_c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of a camera-frame polygon to z >= NEAR."""
    out = []
    n = len(poly_c)
    for i in range(n):
        a, b = poly_c[i], poly_c[(i + 1) % n]
        ina, inb = a[2] >= NEAR, b[2] >= NEAR
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


class PlanarRenderer:
    """Renders the downward camera's grayscale image of the ground, platform and airframe."""

    def __init__(self, k: NDArray[np.float64], width: int, height: int,
                 airframe: list[Box], platform: list[Box], platform_size: float,
                 texture: NDArray[np.uint8]) -> None:
        self.k = np.asarray(k, dtype=np.float64)
        self.width, self.height = width, height
        kinv = np.linalg.inv(self.k)
        u, v = np.meshgrid(np.arange(width, dtype=np.float64),
                           np.arange(height, dtype=np.float64))
        self._rays_c = np.stack([u, v, np.ones_like(u)], axis=-1) @ kinv.T  # (H, W, 3)
        self._corner_px = (np.array([0, 0, height - 1, height - 1]),
                           np.array([0, width - 1, 0, width - 1]))
        # every face of every box, in its part's frame, built once
        self._parts = [self._faces_of(airframe), self._faces_of(platform)]
        self._ground = int(round(255 * grey(GROUND_RGB) * (AMBIENT + DIFFUSE)))
        # texture pixel (col, row) -> platform plane (x_P, y_P): row 0 at +x (the nose),
        # column 0 at +y, as the tag mesh's UVs lay it
        n = texture.shape[0]
        s, hs = platform_size / n, platform_size / 2.0
        self._tex_to_plane = np.array([[0.0, -s, hs - 0.5 * s], [-s, 0.0, hs - 0.5 * s],
                                       [0.0, 0.0, 1.0]])
        self._texture = np.clip(texture.astype(np.float32) * (AMBIENT + DIFFUSE),
                                0, 255).astype(np.uint8)
        self._tex_mask = np.full(texture.shape, 255, dtype=np.uint8)

    @staticmethod
    def _faces_of(boxes: list[Box]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        corners, normals, albedo, textured = [], [], [], []
        for box in boxes:
            for axis, sign in _FACES:
                corners.append(_face_corners(box, axis, sign))
                n = np.zeros(3)
                n[axis] = sign
                normals.append(n)
                albedo.append(255.0 * grey(box.rgb))
                textured.append(box.textured_top and axis == 2 and sign > 0)
        return (np.array(corners), np.array(normals), np.array(albedo), np.array(textured))

    def render(self, p_wc: NDArray, r_wc: NDArray, p_wm: NDArray, r_wm: NDArray,
               p_wp: NDArray, r_wp: NDArray) -> NDArray[np.uint8]:
        """Image (H, W) uint8 from the camera at ``p_wc``, ``r_wc`` (R_WC, OpenCV axes), the
        mother at ``p_wm``, ``r_wm`` and the platform frame at ``p_wp``, ``r_wp``."""
        r_cw = r_wc.T
        # background: the ground below the horizon, the sky above; a ray's climb is linear in
        # its pixel, so when the four corner rays agree the whole frame does
        corners_dz = self._rays_c[self._corner_px] @ r_wc[2]
        if p_wc[2] > 0.0 and np.all(corners_dz < 0.0):
            img = np.full((self.height, self.width), self._ground, dtype=np.uint8)
        elif p_wc[2] <= 0.0 or np.all(corners_dz > 0.0):
            img = np.full((self.height, self.width), SKY_GREY, dtype=np.uint8)
        else:
            dz = self._rays_c @ r_wc[2]
            img = np.where((dz < 0.0) & (p_wc[2] > 0.0), self._ground,
                           SKY_GREY).astype(np.uint8)
        parts = []
        for (corners, normals, albedo, textured), p_wf, r_wf in zip(
                self._parts, (p_wm, p_wp), (r_wm, r_wp)):
            corners_w = corners @ r_wf.T + p_wf          # (F, 4, 3)
            normals_w = normals @ r_wf.T                  # (F, 3)
            to_cam = p_wc - corners_w.mean(axis=1)
            front = np.einsum("ij,ij->i", normals_w, to_cam) > 0.0  # back faces culled
            shade = albedo * (AMBIENT + DIFFUSE * np.maximum(0.0, normals_w @ LIGHT_DIR))
            parts.append((corners_w[front], shade[front], textured[front],
                          np.linalg.norm(to_cam[front], axis=1)))
        corners_w = np.concatenate([q[0] for q in parts])
        if not len(corners_w):
            return img
        # painter's algorithm: far to near (a stable sort, as the list sort was)
        order = np.argsort(-np.concatenate([q[3] for q in parts]), kind="stable")
        corners_w = corners_w[order]
        shades = np.concatenate([q[1] for q in parts])[order].tolist()
        textures = np.concatenate([q[2] for q in parts])[order].tolist()
        # every face's corners in the camera frame and the image at once; only a face that
        # reaches behind the near plane is clipped, one by one
        all_c = (corners_w - p_wc) @ r_cw.T     # (F, 4, 3)
        in_front = np.all(all_c[:, :, 2] >= NEAR, axis=1)
        all_uv = all_c @ self.k.T
        all_uv = all_uv[:, :, :2] / all_uv[:, :, 2:3]
        lo, hi = all_uv.min(axis=1), all_uv.max(axis=1)
        outside = ((hi[:, 0] < 0.0) | (lo[:, 0] > self.width) | (hi[:, 1] < 0.0)
                   | (lo[:, 1] > self.height)) & in_front
        for i, (shade, textured) in enumerate(zip(shades, textures)):
            if outside[i]:
                continue  # wholly outside the frame
            if in_front[i]:
                uv = all_uv[i]
            else:
                poly_c = _clip_near(all_c[i])
                if len(poly_c) < 3:
                    continue
                uv = poly_c @ self.k.T
                uv = uv[:, :2] / uv[:, 2:3]
            if textured:
                self._draw_texture(img, r_cw, p_wc, p_wp, r_wp, uv, not in_front[i])
            else:
                pts = np.round(uv * 16.0).astype(np.int32)
                cv2.fillConvexPoly(img, pts, int(round(shade)), lineType=cv2.LINE_AA, shift=4)
        return img

    def _draw_texture(self, img: NDArray[np.uint8], r_cw: NDArray, p_wc: NDArray,
                      p_wp: NDArray, r_wp: NDArray, uv: NDArray, clipped: bool) -> None:
        # homography texture -> image: K [r1 r2 t] A, with [r1 r2 t] the platform plane in C
        r_cp = r_cw @ r_wp
        t_cp = r_cw @ (p_wp - p_wc)
        h = self.k @ np.column_stack([r_cp[:, 0], r_cp[:, 1], t_cp]) @ self._tex_to_plane
        size = (self.width, self.height)
        if not clipped:
            # every point of the floor is in front of the camera: pixels whose ray misses
            # the texture keep what is under them
            cv2.warpPerspective(self._texture, h, size, dst=img, flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_TRANSPARENT)
            return
        warped = cv2.warpPerspective(self._texture, h, size, flags=cv2.INTER_LINEAR)
        mask = np.zeros_like(img)
        cv2.fillConvexPoly(mask, np.round(uv * 16.0).astype(np.int32), 255, shift=4)
        np.copyto(img, warped, where=mask > 0)
