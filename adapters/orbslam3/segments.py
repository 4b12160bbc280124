"""Live ORB-SLAM3 poses as one continuous trajectory: cut at world-frame jumps, re-anchor.

ORB-SLAM3 redefines its world frame while it runs (at IMU initialisation, after the
inertial refinements, when it starts a new map), and its live poses jump with it; it does
not flag these jumps. Aligning all live poses at once then gives metres of bogus error.
:class:`WorldJumpSegmenter` detects a jump from the step between consecutive live poses —
its rotation against the gyroscope's, its translation against a constant-velocity
prediction — starts a new segment there, and expresses the new segment in the previous
segment's world, bridging the jump step with the gyro rotation and the last velocity.
The output is what an online consumer of the poses would keep: one odometry trajectory.

The gyroscope is the one the estimator is given, so it may carry a perturbation's bias
or noise: a bias of 1 rad/s turns every 20 Hz step by 2.9 deg against the live poses, so
a fixed tolerance would call every step a jump and replace ORB-SLAM3's poses by the
biased gyro's dead reckoning (metres and a hundred degrees off: the harness's error,
not ORB-SLAM3's). So the segmenter tracks the gyro's disagreement with the live steps
over the last :attr:`WorldJumpSegmenter.window` steps (its median: a jump is one step, a
bias is every step): where that median would take a quarter of the tolerance in a step
and is steady (3 times its spread), the gyro is corrected by it, and where the disagreement's spread (MAD) is large (a
noisy gyro) the tolerance widens to 5 of its standard deviations. With the gyro the
sequence gives (bias 0.01 rad/s, 0.03 deg a step) neither is used and the test is the
fixed tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vio_gym.geometry import inv_T, make_T, rotation_angle, so3_exp, so3_log


def gyro_rotation(imu: np.ndarray, t0: float, t1: float) -> np.ndarray | None:
    """Body rotation ``R_B0_B1`` over (t0, t1] from gyro rows ``[t, wx, wy, wz, ...]``, or None."""
    rows = np.asarray(imu, dtype=np.float64).reshape(-1, 7)
    rows = rows[(rows[:, 0] > t0) & (rows[:, 0] <= t1 + 1e-9)]
    if len(rows) == 0:
        return None
    R = np.eye(3)
    prev = t0
    for r in rows:
        R = R @ so3_exp(r[1:4] * (r[0] - prev))
        prev = r[0]
    if t1 > prev:  # hold the last rate to the frame time
        R = R @ so3_exp(rows[-1, 1:4] * (t1 - prev))
    return R


@dataclass
class Segment:
    """A run of live poses in one ORB-SLAM3 world; ``anchor`` maps it into the output world."""

    start: float
    end: float
    anchor: np.ndarray
    cause: str = "start"
    frames: int = 0

    def to_dict(self) -> dict:
        return {"start": self.start, "end": self.end, "cause": self.cause, "frames": self.frames}


@dataclass
class WorldJumpSegmenter:
    """Detects world-frame jumps in live poses and re-anchors each segment.

    Args:
        translation: a step whose translation differs from the constant-velocity
            prediction by more than this (m) is a jump.
        rotation_deg: a step whose rotation differs from the gyro's by more than this
            (deg) is a jump.
        max_gap: longest run of frames without a pose (s) bridged with the last velocity;
                after a longer gap the new segment keeps the previous anchor.
        window: steps over which the gyro's disagreement with the live steps is tracked
            (its median corrects a gyro bias, its spread widens the rotation tolerance).
    """

    translation: float = 0.05
    rotation_deg: float = 1.5
    max_gap: float = 1.0
    window: int = 40
    segments: list[Segment] = field(default_factory=list)
    #: per step (most recent last): the rate (rad/s, body frame) by which the gyro's
    #: rotation differs from the live poses' step
    _disagreement: list = field(default_factory=list)
    _last: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, T_live, T_out)
    _velocity: tuple[np.ndarray, float] | None = None  # (body-frame step, dt) of the last step
    _imu: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))

    def reset(self) -> None:
        self.segments = []
        self._last = None
        self._velocity = None
        self._imu = np.zeros((0, 7))
        self._disagreement = []

    def add_imu(self, imu: np.ndarray) -> None:
        rows = np.asarray(imu, dtype=np.float64).reshape(-1, 7)
        if len(rows):
            self._imu = np.vstack([self._imu, rows])[-4000:]

    def update(self, t: float, T_live: np.ndarray) -> np.ndarray:
        """The output pose for live pose ``T_live`` at ``t`` (call for valid poses only)."""
        T_live = np.asarray(T_live, dtype=np.float64)
        if self._last is None:
            self.segments.append(Segment(t, t, np.eye(4)))
            return self._emit(t, T_live, T_live)
        t_prev, L_prev, O_prev = self._last
        dt = t - t_prev
        step = inv_T(L_prev) @ T_live
        R_gyro = raw = gyro_rotation(self._imu, t_prev, t)
        tolerance = self.rotation_deg
        if raw is not None and dt > 0:
            R_gyro, tolerance = self._corrected(raw, dt)
            self._disagreement.append(so3_log(step[:3, :3].T @ raw) / dt)
            del self._disagreement[:-self.window]
        pred = self._predict(dt, R_gyro)
        seg = self.segments[-1]
        cause = None
        if pred is not None and np.linalg.norm(step[:3, 3] - pred[:3, 3]) > self.translation:
            cause = "translation jump"
        if R_gyro is not None and math.degrees(rotation_angle(step[:3, :3].T @ R_gyro)) > tolerance:
            cause = "rotation jump" if cause is None else "rotation and translation jump"
        if dt > self.max_gap:
            cause = "gap"
        if cause is None:
            return self._emit(t, T_live, seg.anchor @ T_live)
        if pred is None:  # nothing to bridge with: keep the previous anchor
            self.segments.append(Segment(t, t, seg.anchor, cause))
            return self._emit(t, T_live, seg.anchor @ T_live)
        T_out = O_prev @ pred
        self.segments.append(Segment(t, t, T_out @ inv_T(T_live), cause))
        return self._emit(t, T_live, T_out)

    def _corrected(self, R_gyro: np.ndarray, dt: float) -> tuple[np.ndarray, float]:
        """The gyro rotation over a step of ``dt`` s less the gyro's tracked disagreement
        with the live poses where that is a bias, and the rotation tolerance (deg) for
        the step (widened for a noisy gyro); from the steps before this one, from step 6
        on (before it: the raw gyro and the fixed tolerance). The bias is corrected only
        where it is steady (3 times its spread). Steps 2-5 of a run under a large bias
        are still cut and bridged with the biased gyro (a constant offset from the start,
        which an alignment of the whole trajectory takes out).

        With the sequence's own gyro neither correction applies (at 20 Hz the bias gate is
        7.5 deg/s of sustained disagreement, the spread's 0.1 rad/s; the sequence's bias is
        0.01 rad/s), so the test is the fixed tolerance and the poses are what they were
        before the correction existed."""
        if len(self._disagreement) < 5:
            return R_gyro, self.rotation_deg
        rates = np.asarray(self._disagreement)
        bias = np.median(rates, axis=0)
        spread = float(np.linalg.norm(1.4826 * np.median(np.abs(rates - bias), axis=0)))  # rad/s
        tolerance = max(self.rotation_deg, math.degrees(5.0 * spread * dt))
        b = float(np.linalg.norm(bias))
        # a bias is steady: large against the tolerance and against its own spread (a few
        # jumpy first poses are neither)
        if math.degrees(b * dt) > 0.25 * self.rotation_deg and b > 3.0 * spread:
            R_gyro = R_gyro @ so3_exp(-bias * dt)
        return R_gyro, tolerance

    def _predict(self, dt: float, R_gyro: np.ndarray | None) -> np.ndarray | None:
        if self._velocity is None:
            return None
        step, dt_v = self._velocity
        if dt_v <= 0 or dt > self.max_gap:
            return None
        p = step[:3, 3] * (dt / dt_v)
        R = R_gyro if R_gyro is not None else step[:3, :3]
        return make_T(R, p)

    def _emit(self, t: float, T_live: np.ndarray, T_out: np.ndarray) -> np.ndarray:
        if self._last is not None:
            t_prev, _, O_prev = self._last
            self._velocity = (inv_T(O_prev) @ T_out, t - t_prev)
        seg = self.segments[-1]
        seg.end = t
        seg.frames += 1
        self._last = (t, T_live, T_out)
        return T_out
