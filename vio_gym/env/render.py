"""``rgb_array`` frames: the stereo pair beside a top-down view of estimated and true paths.

The estimated path is shown in the truth's frame by anchoring each tracking segment to the
true pose at its first frame (a display convention, not an alignment used for scoring).
"""

from __future__ import annotations

import cv2
import numpy as np

from vio_gym.env.failure import Failure
from vio_gym.estimator import Status

_TRUTH = (170, 170, 170)
_EST = (255, 140, 0)
_COLOURS = {Status.OK: (60, 200, 60), Status.NOT_INITIALIZED: (230, 200, 40), Status.LOST: (230, 50, 50)}


class TopDownRenderer:
    """Draws frames for one sequence; the truth's path is drawn once and reused."""

    def __init__(self, truth_xy: np.ndarray) -> None:
        self.truth_xy = np.asarray(truth_xy, dtype=np.float64).reshape(-1, 2)
        self._panel: np.ndarray | None = None
        self._size = 0

    def _to_px(self, xy: np.ndarray) -> np.ndarray:
        return np.round((xy - self._origin) * self._scale + self._offset).astype(np.int32)

    def _background(self, size: int) -> np.ndarray:
        if self._panel is not None and self._size == size:
            return self._panel
        panel = np.full((size, size, 3), 24, dtype=np.uint8)
        xy = self.truth_xy[np.all(np.isfinite(self.truth_xy), axis=1)]
        if len(xy):
            lo, hi = xy.min(axis=0), xy.max(axis=0)
        else:
            lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
        span = max(float(np.max(hi - lo)), 1.0)
        margin = 0.1 * size
        self._scale = (size - 2 * margin) / span
        self._origin = (lo + hi) / 2.0
        self._offset = np.array([size / 2.0, size / 2.0])
        self._scale = np.array([self._scale, -self._scale])  # y up on screen
        if len(xy) >= 2:
            cv2.polylines(panel, [self._to_px(xy).reshape(-1, 1, 2)], False, _TRUTH, 1, cv2.LINE_AA)
        self._panel, self._size = panel, size
        return panel

    def draw(
        self,
        cam0: np.ndarray,
        cam1: np.ndarray,
        est_xy: np.ndarray,
        frame: int,
        t: float,
        status: Status,
        failure: Failure | None,
    ) -> np.ndarray:
        """An (H, W0 + W1 + H, 3) uint8 frame."""
        h = max(cam0.shape[0], cam1.shape[0])
        pair = np.zeros((h, cam0.shape[1] + cam1.shape[1], 3), dtype=np.uint8)
        pair[: cam0.shape[0], : cam0.shape[1]] = cam0[..., None]
        pair[: cam1.shape[0], cam0.shape[1]:] = cam1[..., None]
        panel = self._background(h).copy()
        est_xy = np.asarray(est_xy, dtype=np.float64).reshape(-1, 2)
        ok = np.all(np.isfinite(est_xy), axis=1)
        if np.any(ok):
            px = self._to_px(np.where(ok[:, None], est_xy, 0.0))
            # break the polyline where tracking was interrupted
            breaks = np.flatnonzero(~ok)
            for seg in np.split(np.arange(len(est_xy)), breaks):
                seg = seg[ok[seg]]
                if len(seg) >= 2:
                    cv2.polylines(panel, [px[seg].reshape(-1, 1, 2)], False, _EST, 1, cv2.LINE_AA)
            cv2.circle(panel, tuple(int(v) for v in px[np.flatnonzero(ok)[-1]]), 3, _EST, -1)
        label = f"frame {frame}  t={t:.2f}s  {status.name}"
        cv2.putText(panel, label, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _COLOURS[status], 1, cv2.LINE_AA)
        if failure is not None:
            cv2.putText(
                panel, f"FAILED: {failure.reason} at {failure.time:.2f}s", (8, 38),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, _COLOURS[Status.LOST], 1, cv2.LINE_AA,
            )
        return np.concatenate([pair, panel], axis=1)
