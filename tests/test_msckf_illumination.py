"""Illumination flattening of the MSCKF's tracking images (adapters/frontend/illumination.py).

A lamp that moves with the camera lights the scene with a gradient fixed in the image;
brightness-constancy KLT then reads part of the gradient as motion. Dividing by the local
mean removes the gradient and keeps the texture.
"""

from __future__ import annotations

import cv2
import numpy as np
from vio_gym_adapters.frontend.illumination import flatten_illumination


def _texture(shift: float, size=(240, 320), seed=0) -> np.ndarray:
    """A smooth random texture (albedo in [0.2, 1]) translated right by ``shift`` px."""
    rng = np.random.default_rng(seed)
    h, w = size
    base = cv2.GaussianBlur(rng.random((h + 40, w + 40)).astype(np.float32), (0, 0), 1.5)
    base = (base - base.min()) / (base.max() - base.min())
    M = np.float32([[1, 0, shift], [0, 1, 0]])
    moved = cv2.warpAffine(base, M, (w + 40, h + 40), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    return 0.2 + 0.8 * moved[20:-20, 20:-20]


def _lit(albedo: np.ndarray, falloff: float = 8.0, ambient: float = 5.0) -> np.ndarray:
    """The albedo under a lamp whose light falls off across the image (fixed in the image)."""
    h, w = albedo.shape
    u = np.arange(w, dtype=np.float32)[None, :] / w
    light = ambient + 250.0 * np.exp(-falloff * u) * np.ones((h, 1), np.float32)
    return np.clip(albedo * light, 0, 255).astype(np.uint8)


def _klt_shift(a: np.ndarray, b: np.ndarray) -> float:
    pts = np.array([[x, y] for x in range(60, 260, 20) for y in range(60, 180, 20)], np.float32).reshape(-1, 1, 2)
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(21, 21), maxLevel=2)
    ok = status.reshape(-1) == 1
    return float(np.median((nxt - pts).reshape(-1, 2)[ok, 0]))


def test_flattening_removes_a_smooth_light_gradient_and_keeps_the_texture():
    img = _lit(_texture(0.0), falloff=3.0, ambient=40.0)
    flat = flatten_illumination(img, 20.0)
    assert flat.dtype == np.uint8 and flat.shape == img.shape
    h, w = img.shape
    left, right = img[:, : w // 4].mean(), img[:, -w // 4 :].mean()
    assert left / right > 3.0  # the lamp's gradient is there
    f_left, f_right = flat[:, : w // 4].mean(), flat[:, -w // 4 :].mean()
    assert 0.8 < f_left / f_right < 1.25
    # the texture survives: flattened and raw albedo correlate
    albedo = _texture(0.0)
    assert np.corrcoef(flat.ravel().astype(float), albedo.ravel())[0, 1] > 0.8


def test_klt_on_flattened_images_measures_a_texture_shift_under_a_fixed_lamp():
    """The texture moves 1.5 px, the light does not (it moves with the camera): KLT on the
    raw images is pulled by the light; on flattened images it reads the texture's shift."""
    a, b = _lit(_texture(0.0)), _lit(_texture(1.5))
    raw = _klt_shift(a, b)
    flat = _klt_shift(flatten_illumination(a, 20.0), flatten_illumination(b, 20.0))
    assert abs(raw - 1.5) > 0.04, raw  # the bias the flattening is for (-0.08 px here)
    assert abs(flat - 1.5) < 0.02, flat
