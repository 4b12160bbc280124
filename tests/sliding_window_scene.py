"""A known scene for the sliding-window tests: smooth trajectory, stereo rig, landmarks.

Not a test module: ``test_sliding_window_*`` files import it to build problems whose
truth is known (IMU from the analytic trajectory, exact projections of known points).
"""

from __future__ import annotations

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.geometry import GRAVITY_W, make_T, so3_exp, so3_log

# Camera looks along body +x (camera z), camera x right = body -y, camera y down = body -z.
R_B_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
BASELINE = 0.11
ZERO3 = np.zeros(3)


def calibration() -> Calibration:
    intr = (350.0, 350.0, 360.0, 270.0)
    cam0 = CameraCalibration(720, 540, intr, T_B_C=make_T(R_B_C, [0.05, 0.0, 0.0]), name="cam0")
    cam1 = CameraCalibration(
        720, 540, intr, T_B_C=make_T(R_B_C, R_B_C @ np.array([BASELINE, 0, 0]) + [0.05, 0, 0]), name="cam1"
    )
    imu = ImuCalibration(
        rate=200.0, gyro_noise_density=1.7e-4, gyro_random_walk=1.9e-5,
        accel_noise_density=2.0e-3, accel_random_walk=3.0e-3,
    )
    return Calibration(cameras=(cam0, cam1), imu=imu)


class Motion:
    """Body trajectory ``T_W_B(t)``; ``speed = 0`` and ``wobble = 0`` give a standstill."""

    def __init__(self, speed: float = 1.0, wobble: float = 1.0) -> None:
        self.speed, self.wobble = speed, wobble

    def R(self, t: float) -> np.ndarray:
        w = self.wobble
        return so3_exp(w * np.array([0.1 * np.sin(0.9 * t), 0.1 * np.sin(1.3 * t), 0.2 * np.sin(0.8 * t)]))

    def p(self, t: float) -> np.ndarray:
        w = self.wobble
        return np.array([self.speed * t, w * 0.3 * np.sin(1.1 * t), w * 0.1 * np.sin(1.7 * t)])

    def v(self, t: float) -> np.ndarray:
        w = self.wobble
        return np.array([self.speed, w * 0.33 * np.cos(1.1 * t), w * 0.17 * np.cos(1.7 * t)])

    def a(self, t: float) -> np.ndarray:
        w = self.wobble
        return np.array([0.0, -w * 0.363 * np.sin(1.1 * t), -w * 0.289 * np.sin(1.7 * t)])

    def imu(self, t0: float, t1: float, rate: float = 200.0, bg=ZERO3, ba=ZERO3, noise=None, seed: int = 0) -> np.ndarray:
        """IMU rows; ``noise`` (an ImuCalibration) adds white noise and bias random walks."""
        ts = np.arange(t0, t1 + 0.5 / rate, 1.0 / rate)
        h = 1e-5
        rows = []
        for t in ts:
            w = so3_log(self.R(t - h).T @ self.R(t + h)) / (2 * h)
            acc = self.R(t).T @ (self.a(t) - GRAVITY_W)
            rows.append(np.concatenate([[t], w + bg, acc + ba]))
        rows = np.array(rows)
        if noise is not None:
            rng = np.random.default_rng(seed + 1000)
            n = len(ts)
            rows[:, 1:4] += rng.normal(0, noise.gyro_noise_density * np.sqrt(rate), (n, 3))
            rows[:, 4:7] += rng.normal(0, noise.accel_noise_density * np.sqrt(rate), (n, 3))
            rows[:, 1:4] += np.cumsum(rng.normal(0, noise.gyro_random_walk / np.sqrt(rate), (n, 3)), axis=0)
            rows[:, 4:7] += np.cumsum(rng.normal(0, noise.accel_random_walk / np.sqrt(rate), (n, 3)), axis=0)
        return rows


def landmarks(n: int = 400, seed: int = 0, length: float = 25.0) -> np.ndarray:
    """Points on the walls of a 4 m x 3 m box tunnel along +x."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, length, n)
    side = rng.integers(0, 4, n)
    u = rng.uniform(-1.0, 1.0, n)
    y = np.where(side == 0, 2.0, np.where(side == 1, -2.0, 2.0 * u))
    z = np.where(side == 2, 1.5, np.where(side == 3, -1.5, 1.5 * u))
    return np.stack([x, y, z], axis=1)


def observe(calib: Calibration, T_W_B: np.ndarray, P_W: np.ndarray, max_depth: float = 15.0):
    """Normalised stereo coordinates of visible points: ``(ids, xy0, xy1)``."""
    out = []
    for cam in calib.cameras:
        T_C_W = np.linalg.inv(T_W_B @ cam.T_B_C)
        P_C = P_W @ T_C_W[:3, :3].T + T_C_W[:3, 3]
        uv, ok = cam.project(P_C)
        ok &= P_C[:, 2] < max_depth
        out.append((P_C[:, :2] / np.where(ok, P_C[:, 2], 1.0)[:, None], ok))
    ok = out[0][1] & out[1][1]
    ids = np.flatnonzero(ok)
    return ids, out[0][0][ids], out[1][0][ids]


def _to_belief(xy: np.ndarray, true_cam, belief_cam) -> np.ndarray:
    """Normalised coordinates as a front-end believing ``belief_cam`` would compute them."""
    fx, fy, cx, cy = true_cam.intrinsics
    bx, by, bcx, bcy = belief_cam.intrinsics
    u, v = fx * xy[:, 0] + cx, fy * xy[:, 1] + cy
    return np.stack([(u - bcx) / bx, (v - bcy) / by], axis=1)


def frame_features(t: float, calib: Calibration, T_W_B: np.ndarray, P_W: np.ndarray, rng=None, pixel_noise=0.0,
                   belief: Calibration | None = None):
    """A :class:`FrameFeatures` as the front-end would give it, from exact projections."""
    from vio_gym_adapters.frontend import FrameFeatures

    ids, xy0, xy1 = observe(calib, T_W_B, P_W)
    if pixel_noise > 0 and rng is not None:
        f = calib.cameras[0].intrinsics[0]
        xy0 = xy0 + rng.normal(0, pixel_noise / f, xy0.shape)
        xy1 = xy1 + rng.normal(0, pixel_noise / f, xy1.shape)
    if belief is not None:
        xy0 = _to_belief(xy0, calib.cameras[0], belief.cameras[0])
        xy1 = _to_belief(xy1, calib.cameras[1], belief.cameras[1])
    n = len(ids)
    cam0, cam1 = (belief or calib).cameras[:2]
    uv0 = xy0 * cam0.intrinsics[:2] + cam0.intrinsics[2:]  # pixels (the rig is undistorted)
    uv1 = xy1 * cam1.intrinsics[:2] + cam1.intrinsics[2:]
    return FrameFeatures(t, ids.astype(np.int64), xy0, xy1, np.ones(n, bool), uv0, uv1, np.ones(n, np.int64))


def run(estimator, motion: Motion, duration: float, *, rate: float = 20.0, pixel_noise: float = 0.5, seed: int = 0,
        calib: Calibration | None = None, belief: Calibration | None = None, points: np.ndarray | None = None,
        imu_noise: bool = False, blackout: tuple[float, float] | None = None):
    """Drive ``estimator.process`` with synthetic features; returns (times, estimates, truths).

    ``belief`` is the calibration handed to the estimator (data stay true); ``blackout``
    ``(t0, t1)`` removes all features in that interval.
    """
    calib = calib or calibration()
    estimator.reset(belief or calib, seed=seed)
    P_W = landmarks(length=motion.speed * duration + 20.0) if points is None else points
    rng = np.random.default_rng(seed)
    imu = motion.imu(0.0, duration + 0.1, noise=calib.imu if imu_noise else None, seed=seed)
    times = np.arange(0.0, duration, 1.0 / rate)
    out, truth = [], []
    t_prev = -1.0
    for t in times:
        rows = imu[(imu[:, 0] > t_prev) & (imu[:, 0] <= t + 1e-9)]
        T = make_T(motion.R(t), motion.p(t))
        feats = frame_features(float(t), calib, T, P_W, rng, pixel_noise, belief)
        if blackout is not None and blackout[0] <= t < blackout[1]:
            feats = type(feats).empty(float(t))
        est = estimator.process(float(t), rows, feats)
        out.append(est)
        truth.append(T)
        t_prev = t
    return times, out, np.array(truth)
