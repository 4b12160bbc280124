"""How an occluder compares with the scene it covers: corners a tracker finds on it, and
its brightness and contrast.

:func:`fast_corners` is the detection stage of ORB-SLAM3's ORB extractor: an image
pyramid (``n_levels`` levels, each ``scale_factor`` smaller, bilinear), and on each level
FAST-9 corners (with non-maximum suppression) searched cell by cell (cells of about 30
pixels, inside a border of 16 pixels), at the threshold ``ini_th_fast`` and, in a cell
where none is found, again at ``min_th_fast``. The corners are those *detected*, before
ORB-SLAM3 keeps a subset spread over the image (its quadtree distribution), so the share
on the occluder measures how strongly the occluder attracts the detector, not how many
ORB-SLAM3 happens to keep. The thresholds default to vio_gym's ORB-SLAM3 settings
(``adapters/orbslam3/settings.py``: 12 / 5; ORB-SLAM3's EuRoC files use 20 / 7).

:func:`corner_share` is the fraction of those corners on a mask; against the mask's area
share ``p`` it says whether an occluder is as feature-rich as what it hides (share ~ p),
richer (share > p: it dominates tracking) or poorer (share < p: it starves).
:func:`appearance` gives mean and standard deviation of grey levels on a mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: vio_gym's ORB-SLAM3 extractor settings (adapters/orbslam3/settings.py).
ORB_SLAM3_FAST = {"ini_th_fast": 12, "min_th_fast": 5, "n_levels": 8, "scale_factor": 1.2}
_CELL = 30
_BORDER = 16  # ORB-SLAM3's EDGE_THRESHOLD (19) minus 3: no corner searched nearer the edge


def fast_corners(image: np.ndarray, *, ini_th_fast: int = 12, min_th_fast: int = 5, n_levels: int = 8,
                 scale_factor: float = 1.2) -> np.ndarray:
    """Corners (N, 2) in level-0 pixel coordinates (x, y) found by ORB-SLAM3's detection
    stage on a uint8 image (see the module docstring)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    strong = cv2.FastFeatureDetector_create(int(ini_th_fast), True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)
    weak = cv2.FastFeatureDetector_create(int(min_th_fast), True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)
    out = []
    level = img
    for L in range(n_levels):
        scale = scale_factor**L
        if L:
            size = (int(round(img.shape[1] / scale)), int(round(img.shape[0] / scale)))
            level = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
        h, w = level.shape
        x_lo, y_lo, x_hi, y_hi = _BORDER, _BORDER, w - _BORDER, h - _BORDER
        if x_hi - x_lo < 7 or y_hi - y_lo < 7:
            break
        n_cols = max(int((x_hi - x_lo) / _CELL), 1)
        n_rows = max(int((y_hi - y_lo) / _CELL), 1)
        cw = int(np.ceil((x_hi - x_lo) / n_cols))
        ch = int(np.ceil((y_hi - y_lo) / n_rows))
        for i in range(n_rows):
            y0 = y_lo + i * ch
            y1 = min(y0 + ch + 6, y_hi)
            if y0 >= y_hi - 6:
                continue
            for j in range(n_cols):
                x0 = x_lo + j * cw
                x1 = min(x0 + cw + 6, x_hi)
                if x0 >= x_hi - 6:
                    continue
                cell = level[y0:y1, x0:x1]
                kps = strong.detect(cell)
                if not kps:
                    kps = weak.detect(cell)
                if kps:
                    pts = np.array([k.pt for k in kps], dtype=np.float64)
                    pts += (x0, y0)
                    out.append(pts * scale)
    return np.concatenate(out) if out else np.zeros((0, 2))


def corner_share(image: np.ndarray, mask: np.ndarray, **fast) -> tuple[float, int]:
    """Fraction of :func:`fast_corners` of ``image`` that fall on ``mask`` (H, W) bool, and
    the number of corners in all."""
    pts = fast_corners(image, **fast)
    if len(pts) == 0:
        return 0.0, 0
    h, w = mask.shape
    x = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    return float(mask[y, x].mean()), int(len(pts))


@dataclass(frozen=True)
class Appearance:
    """Grey levels on a region: ``mean``, standard deviation ``std``, ``saturated`` share
    (255), and ``gradient``: mean absolute Sobel gradient (grey levels per pixel)."""

    mean: float
    std: float
    saturated: float
    gradient: float


def appearance(image: np.ndarray, mask: np.ndarray) -> Appearance:
    """:class:`Appearance` of ``image`` on ``mask`` (gradients away from its outline)."""
    img = image.astype(np.float32)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    inner = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    v = image[mask].astype(np.float64)
    g = np.hypot(gx, gy)[inner] if inner.any() else np.zeros(1)
    return Appearance(float(v.mean()), float(v.std()), float((v >= 255).mean()), float(g.mean()))
