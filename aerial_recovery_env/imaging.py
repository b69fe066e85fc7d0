"""The camera's imperfections: exposure gain, motion blur and pixel noise. NumPy and OpenCV.

:func:`motion_blur` gives the blur of a frame from the body rates over its exposure and
:func:`degrade` applies gain, blur and noise to a rendered frame (``docs/design.md``,
"Sensors"); the pixel noise is drawn as 16-bit indices into a table of Gaussian quantiles
(``docs/design.md``, "Speed").
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from numpy.typing import NDArray


def degrade(gray: NDArray[np.uint8], rng: np.random.Generator, noise_std: float,
            blur_px: float, blur_angle: float, exposure: float = 1.0) -> NDArray[np.uint8]:
    """Camera imperfections: exposure gain, linear motion blur of ``blur_px`` pixels along
    ``blur_angle`` (rad, image frame) and Gaussian pixel noise of ``noise_std`` grey levels."""
    img = gray
    if exposure != 1.0:
        img = cv2.convertScaleAbs(img, alpha=exposure)
    if blur_px >= 1.0:
        n = int(math.ceil(blur_px)) | 1
        k = np.zeros((n, n), dtype=np.float32)
        c = n // 2
        dx, dy = math.cos(blur_angle), math.sin(blur_angle)
        for s in np.linspace(-blur_px / 2.0, blur_px / 2.0, 2 * n):
            k[int(round(c + s * dy)) % n, int(round(c + s * dx)) % n] += 1.0
        img = cv2.filter2D(img, -1, k / k.sum())
    if noise_std > 0.0:
        noisy = np.take(_noise_table(noise_std), pixel_noise_draw(rng, img.shape))
        noisy += img
        img = np.clip(noisy, 0.0, 255.0, out=noisy).astype(np.uint8)
    return img


NOISE_LEVELS = 65536
"""Pixel noise is drawn as a uniform 16-bit index into this many Gaussian quantiles: a
quarter of the cost of ``standard_normal`` per pixel (0.14 vs 0.58 ms a 256 x 256 frame),
the CDF right to 1/65536, tails cut at 4.3 sigma (a grey level of 2 then reaches 8.6)."""


def pixel_noise_draw(rng: np.random.Generator, shape: tuple[int, ...]) -> NDArray[np.uint16]:
    """The noise indices of one frame (the camera stream's only per-pixel draw)."""
    return rng.integers(0, NOISE_LEVELS, size=shape, dtype=np.uint16)


@functools.lru_cache(maxsize=8)
def _noise_table(noise_std: float) -> NDArray[np.float32]:
    from scipy.special import ndtri

    q = (np.arange(NOISE_LEVELS) + 0.5) / NOISE_LEVELS
    return (noise_std * ndtri(q)).astype(np.float32)


def motion_blur(fx: float, exposure: float, omega_b: NDArray) -> tuple[float, float]:
    """Blur length (px) and direction (rad, image) from body rates during the exposure.

    Rotation about x_B moves the image along its columns (x_C = -y_B), about y_B along its
    rows; translation blur is small beside it at these heights and is left out."""
    bx = fx * exposure * float(omega_b[0])   # roll: image motion along x_C
    by = fx * exposure * float(omega_b[1])   # pitch: along y_C
    return float(np.hypot(bx, by)), float(np.arctan2(by, bx))
