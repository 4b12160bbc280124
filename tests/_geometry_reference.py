"""The numpy / scipy formulations the fast single-pose paths of vio_gym.geometry replaced.

Oracles for ``tests/test_core_types.py`` and the baseline of ``bench/bench_geometry.py``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def is_rigid_numpy(T: np.ndarray, tol: float) -> bool:
    """``is_rigid`` as it was: ``np.allclose`` on R^T R and the last row, numpy det."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=tol)
        and abs(np.linalg.det(R) - 1.0) < tol
        and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=tol)
    )


def quaternion_scipy(T: np.ndarray) -> np.ndarray:
    """``qx qy qz qw`` with qw >= 0 of one pose, through scipy."""
    q = Rotation.from_matrix(np.asarray(T, dtype=np.float64)[:3, :3]).as_quat()
    return -q if q[3] < 0 else q
