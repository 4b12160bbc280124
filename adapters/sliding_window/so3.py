"""Fast single-vector SO(3) maps for the optimiser's inner loops.

Same convention and results as :func:`vio_gym.geometry.so3_exp`, ``so3_log`` and
``right_jacobian_so3`` (checked in the tests); these skip scipy's ``Rotation`` object,
which costs ~50 us per call, because preintegration and the IMU factors call them
thousands of times per second.
"""

from __future__ import annotations

import math

import numpy as np

from vio_gym.geometry import so3_log as _so3_log_reference


def hat(v: np.ndarray) -> np.ndarray:
    """[v]x of one 3-vector."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([phi]x) (Rodrigues)."""
    theta = math.sqrt(float(phi[0]) ** 2 + float(phi[1]) ** 2 + float(phi[2]) ** 2)
    K = hat(phi)
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (math.sin(theta) / theta) * K + ((1.0 - math.cos(theta)) / theta**2) * K @ K


def log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R; falls back to the reference near pi."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = min(1.0, max(-1.0, c))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if c > 1.0 - 1e-10:
        return 0.5 * w
    theta = math.acos(c)
    if theta > math.pi - 1e-3:
        return _so3_log_reference(R)
    return (0.5 * theta / math.sin(theta)) * w


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian J_r(phi)."""
    theta = math.sqrt(float(phi[0]) ** 2 + float(phi[1]) ** 2 + float(phi[2]) ** 2)
    K = hat(phi)
    if theta < 1e-7:
        return np.eye(3) - 0.5 * K + K @ K / 6.0
    return np.eye(3) - ((1.0 - math.cos(theta)) / theta**2) * K + ((theta - math.sin(theta)) / theta**3) * K @ K


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse of the right Jacobian."""
    theta = math.sqrt(float(phi[0]) ** 2 + float(phi[1]) ** 2 + float(phi[2]) ** 2)
    K = hat(phi)
    if theta < 1e-7:
        return np.eye(3) + 0.5 * K + K @ K / 12.0
    # 1/theta^2 - (1 + cos) / (2 theta sin), written with cot(theta/2) to stay finite.
    coef = 1.0 / theta**2 - 0.5 / (theta * math.tan(0.5 * theta))
    return np.eye(3) + 0.5 * K + coef * K @ K
