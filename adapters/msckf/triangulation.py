"""Batched multi-view triangulation of features from the clone window (both cameras).

Each feature has observations ``z`` (undistorted normalised coordinates) in cameras with
known poses ``T_C_W``. The point is first the least-squares intersection of the bearing
rays (midpoint method: minimise the summed squared distance to the rays, a 3x3 system
per feature), then refined by Gauss-Newton on the normalised reprojection error. All
features are solved together: observations are stored contiguously per feature and
reduced with ``np.add.reduceat``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Result: world points (F,3), a validity mask (F,), RMS reprojection error (F,) [normalised]."""

    p_W: np.ndarray
    valid: np.ndarray
    rms: np.ndarray


def _reduce(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    return np.add.reduceat(values, starts, axis=0)


def triangulate(
    R_CW: np.ndarray,
    t_CW: np.ndarray,
    z: np.ndarray,
    starts: np.ndarray,
    *,
    iterations: int = 4,
    min_depth: float = 0.2,
    max_depth: float = 60.0,
    max_rms: float = 0.01,
) -> Triangulation:
    """Triangulate F features from K observations.

    Args:
        R_CW, t_CW: (K,3,3), (K,3) world-to-camera transform of each observation's camera.
        z: (K,2) undistorted normalised measurements.
        starts: (F,) index of each feature's first observation (observations contiguous).
        iterations: Gauss-Newton iterations.
        min_depth, max_depth: accepted depth in every observing camera [m].
        max_rms: accepted RMS reprojection error [normalised units].
    """
    K = z.shape[0]
    counts = np.diff(np.append(starts, K))
    feat = np.repeat(np.arange(len(starts)), counts)
    # rays in the world: centre c = -R^T t, direction u = R^T [z, 1]
    R_WC = np.swapaxes(R_CW, 1, 2)
    c = -np.einsum("kij,kj->ki", R_WC, t_CW)
    u = np.einsum("kij,kj->ki", R_WC, np.column_stack([z, np.ones(K)]))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    M = np.eye(3)[None] - u[:, :, None] * u[:, None, :]
    A = _reduce(M, starts)
    b = _reduce(np.einsum("kij,kj->ki", M, c), starts)
    A_reg = A + 1e-9 * np.eye(3)[None]
    p = np.linalg.solve(A_reg, b[..., None])[..., 0]
    for _ in range(iterations):
        P = np.einsum("kij,kj->ki", R_CW, p[feat]) + t_CW
        Z = np.where(np.abs(P[:, 2]) < 1e-6, 1e-6, P[:, 2])
        e = P[:, :2] / Z[:, None] - z
        Jpi = np.zeros((K, 2, 3))
        Jpi[:, 0, 0] = 1.0 / Z
        Jpi[:, 1, 1] = 1.0 / Z
        Jpi[:, 0, 2] = -P[:, 0] / Z**2
        Jpi[:, 1, 2] = -P[:, 1] / Z**2
        J = Jpi @ R_CW
        H = _reduce(np.einsum("kai,kaj->kij", J, J), starts)
        g = _reduce(np.einsum("kai,ka->ki", J, e), starts)
        H += 1e-9 * np.trace(H, axis1=1, axis2=2)[:, None, None] * np.eye(3)[None]
        p = p - np.linalg.solve(H, g[..., None])[..., 0]
    P = np.einsum("kij,kj->ki", R_CW, p[feat]) + t_CW
    depth_ok = (P[:, 2] > min_depth) & (P[:, 2] < max_depth)
    Z = np.where(np.abs(P[:, 2]) < 1e-6, 1e-6, P[:, 2])
    e2 = np.sum((P[:, :2] / Z[:, None] - z) ** 2, axis=1)
    rms = np.sqrt(_reduce(e2, starts) / counts)
    all_depth_ok = _reduce(depth_ok.astype(np.int64), starts) == counts
    valid = all_depth_ok & (rms < max_rms) & np.all(np.isfinite(p), axis=1)
    return Triangulation(p_W=p, valid=valid, rms=rms)
