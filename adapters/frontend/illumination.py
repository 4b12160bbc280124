"""Illumination flattening of the images the stereo front end tracks on (``TrackerConfig.illumination_sigma``).

A headlamp moves with the camera: a static surface point changes brightness as the rig
approaches it, and the lamp's smooth fall-off (beam, inverse square, vignetting) stays in
the image while the scene slides under it. Brightness-constancy KLT reads part of that
gradient as motion. Measured on the synthetic tunnel (seed 0, 30 s, each track against
the true projection of the ray-cast point where it was detected): the tracks' displacement
fell short of the true image flow by 0.8-1.2 % at ages 5-11 frames, a bias common to all
features that no white pixel noise represents; the MSCKF's estimated path came out 0.4 %
short (Sim(3) scale) and its position NEES grew without bound. On images divided by their
local mean the shortfall was < 0.2 %, the scale error 0.04 %, ATE 0.131 -> 0.060 % of the
path and mean pose NEES 29 -> 6.

The local mean is a Gaussian of ``sigma`` pixels, computed on an image halved by area
averaging down to about ``sigma / 2.5`` and enlarged again bilinearly, so the cost does
not grow with ``sigma`` (~0.5 ms per 720x540 image on one core).
"""

from __future__ import annotations

import cv2
import numpy as np

#: added to the local mean [grey levels] so that near-black regions are not amplified to noise
DARK_FLOOR = 2.0


def flatten_illumination(image: np.ndarray, sigma: float) -> np.ndarray:
    """``image`` (uint8, H x W) divided by its local mean (Gaussian of ``sigma`` px),
    times the image's mean, so the overall brightness and contrast (and with them the
    corner detector's response) stay those of the raw image; uint8."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    h, w = img.shape[:2]
    # halve by area averaging (OpenCV's fast 2x path) down to about 2.5 px per sigma
    small, factor = img, 1
    while factor * 2 <= sigma / 2.5 and min(small.shape[:2]) >= 8:
        small = cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2), interpolation=cv2.INTER_AREA)
        factor *= 2
    mean = cv2.GaussianBlur(small.astype(np.float32), (0, 0), sigma / factor)
    mean = cv2.resize(mean, (w, h), interpolation=cv2.INTER_LINEAR)
    mean += DARK_FLOOR
    return cv2.divide(img.astype(np.float32), mean, scale=float(small.mean()) + DARK_FLOOR, dtype=cv2.CV_8U)
