"""``rgb_array`` frames: the stereo pair the agent saw beside a top-down view of the paths.

The camera panel shows the observation as it was handed to the agent -- perturbed, when
perturbation wrappers are around the environment -- with the outline of each occluder
drawn on it (:class:`Outline`). The top-down panel shows the true path (grey) and the
estimated one, each tracking segment anchored to the true pose at its first frame (a
display convention, not an alignment used for scoring), and along its bottom edge a
timeline of the sequence's frames: answered frames in their status colour, dropped
frames (never shown to the agent) in magenta, frames still to come dark.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vio_gym.env.failure import Failure
from vio_gym.estimator import Status

_TRUTH = (170, 170, 170)
_EST = (255, 140, 0)
_COLOURS = {Status.OK: (60, 200, 60), Status.NOT_INITIALIZED: (230, 200, 40), Status.LOST: (230, 50, 50)}
_OUTLINE = (255, 0, 255)
_DROPPED = (255, 0, 255)
_FUTURE = (60, 60, 60)
#: Timeline codes besides the statuses (0, 1, 2).
FUTURE = -1
DROPPED = 3


@dataclass(frozen=True, eq=False)
class Outline:
    """Where a perturbation covers part of an image (drawn as a contour).

    Args:
        camera: index of the camera (0 or 1).
        mask: (h, w) bool, True where covered.
        x0, y0: image pixel of the mask's top-left corner (may be outside the image).
    """

    camera: int
    mask: np.ndarray
    x0: int
    y0: int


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
        outlines: tuple[Outline, ...] | list[Outline] = (),
        timeline: np.ndarray | None = None,
    ) -> np.ndarray:
        """An (H, W0 + W1 + H, 3) uint8 frame.

        Args:
            cam0, cam1: the images as the agent saw them (uint8, (H, W)).
            est_xy: (n, 2) display positions of the answered frames (NaN: not tracked).
            frame, t, status, failure: the frame shown, its time (s), the last status,
                the failure (or None).
            outlines: occluders to outline on the images.
            timeline: (N,) per sequence frame: a status code, :data:`DROPPED` or
                :data:`FUTURE`.
        """
        h = max(cam0.shape[0], cam1.shape[0])
        pair = np.zeros((h, cam0.shape[1] + cam1.shape[1], 3), dtype=np.uint8)
        pair[: cam0.shape[0], : cam0.shape[1]] = cam0[..., None]
        pair[: cam1.shape[0], cam0.shape[1]:] = cam1[..., None]
        for o in outlines:
            _draw_outline(pair, o, 0 if o.camera == 0 else cam0.shape[1],
                          cam0.shape if o.camera == 0 else cam1.shape)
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
        if timeline is not None and len(timeline):
            n_dropped = int(np.count_nonzero(timeline == DROPPED))
            if n_dropped:
                cv2.putText(panel, f"dropped {n_dropped} frames", (8, 58), cv2.FONT_HERSHEY_SIMPLEX,
                            0.45, _DROPPED, 1, cv2.LINE_AA)
            _draw_timeline(panel, np.asarray(timeline), frame)
        return np.concatenate([pair, panel], axis=1)


def _draw_outline(pair: np.ndarray, o: Outline, dx: int, shape: tuple[int, ...]) -> None:
    """The contour of ``o``'s mask on its camera's part of ``pair`` (clipped to the image)."""
    mask = np.ascontiguousarray(o.mask, dtype=np.uint8)
    if mask.size == 0:
        return
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    h, w = shape[0], shape[1]
    view = pair[:h, dx:dx + w]
    for c in contours:
        cv2.polylines(view, [c + np.array([o.x0, o.y0], dtype=np.int32)], True, _OUTLINE, 1, cv2.LINE_8)


def _draw_timeline(panel: np.ndarray, timeline: np.ndarray, frame: int) -> None:
    """One column per frame band along the panel's bottom edge; a tick at ``frame``."""
    size = panel.shape[1]
    n = timeline.size
    bar = max(2, size // 40)
    cols = np.minimum((np.arange(size) * n) // size, n - 1)  # frame shown in each column
    codes = timeline[cols]
    colours = np.array([_COLOURS[Status(0)], _COLOURS[Status(1)], _COLOURS[Status(2)], _DROPPED, _FUTURE],
                       dtype=np.uint8)
    # a dropped frame anywhere in a column's band marks the column (they may be narrower than a pixel)
    starts = (np.arange(size) * n) // size
    ends = np.maximum(((np.arange(1, size + 1) * n) // size), starts + 1)
    dropped = np.cumsum(np.concatenate([[0], timeline == DROPPED]))
    codes = np.where(dropped[np.minimum(ends, n)] - dropped[starts] > 0, DROPPED, codes)
    panel[-bar:, :] = colours[np.where(codes == FUTURE, 4, codes)][None, :, :]
    x = int(min(frame * size // max(n, 1), size - 1))
    panel[-2 * bar:-bar, max(x - 1, 0):x + 2] = (255, 255, 255)
