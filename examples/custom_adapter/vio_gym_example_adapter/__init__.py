"""A third-party estimator for vio_gym: strapdown IMU integration from a levelled rest start.

It is deliberately simple — the point is the plug-in contract. After
``pip install -e examples/custom_adapter`` it is found by name::

    vio-gym list estimators          # shows strapdown
    vio-gym run strapdown synthetic/straight --duration 3

and ``vio_gym.testing.check_estimator(Strapdown)`` passes.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration
from vio_gym.estimator import Estimate, Observation, Status
from vio_gym.geometry import GRAVITY_W, make_T

__all__ = ["Strapdown"]


class Strapdown:
    """Integrates gyro and accelerometer (Euler steps) from rest, levelled by the first samples.

    Args:
        gyro_bias, accel_bias: constant biases (3 values each, rad/s and m/s^2) subtracted
            from every sample.
    """

    deterministic = True

    def __init__(self, gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.gyro_bias = np.asarray(gyro_bias, dtype=np.float64).reshape(3)
        self.accel_bias = np.asarray(accel_bias, dtype=np.float64).reshape(3)
        self._state: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None  # t, R, v, p

    @staticmethod
    def available() -> tuple[bool, str]:
        return True, "pure Python"

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        self._state = None

    def step(self, observation: Observation) -> Estimate:
        imu = np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7)
        if self._state is None:
            if len(imu) == 0:
                return Estimate.not_initialized()
            R = _level(imu[:, 4:7].mean(axis=0) - self.accel_bias)
            self._state = (float(imu[-1, 0]), R, np.zeros(3), np.zeros(3))
            return Estimate(make_T(R, np.zeros(3)), Status.OK)
        t, R, v, p = self._state
        for row in imu:
            dt = row[0] - t
            if dt <= 0:
                continue
            a_w = R @ (row[4:7] - self.accel_bias) + GRAVITY_W
            p = p + v * dt + 0.5 * a_w * dt * dt
            v = v + a_w * dt
            R = R @ Rotation.from_rotvec((row[1:4] - self.gyro_bias) * dt).as_matrix()
            t = float(row[0])
        self._state = (t, R, v, p)
        return Estimate(make_T(R, p), Status.OK)

    def close(self) -> None:
        self._state = None


def _level(specific_force: np.ndarray) -> np.ndarray:
    """R_W_B that maps the measured 'up' (specific force at rest) onto -gravity."""
    up_b = specific_force / np.linalg.norm(specific_force)
    up_w = -GRAVITY_W / np.linalg.norm(GRAVITY_W)
    rot, _ = Rotation.align_vectors([up_w], [up_b])
    return rot.as_matrix()
