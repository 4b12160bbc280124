"""Trajectory generators shared by the metrics tests (smooth, random, reproducible)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.geometry import make_T
from vio_gym.trajectory import Trajectory


def smooth_trajectory(n: int, rate: float = 20.0, seed: int = 0, t0: float = 1000.0,
                      jitter: float = 0.0) -> Trajectory:
    """A wandering 3-D path with smoothly varying orientation, ``n`` poses at ``rate`` Hz."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate
    if jitter:
        t = t + rng.uniform(-jitter, jitter, n) / rate
    s = np.arange(n) / rate
    freqs = rng.uniform(0.05, 0.4, (3, 3))
    amps = rng.uniform(0.5, 5.0, (3, 3))
    phases = rng.uniform(0, 2 * np.pi, (3, 3))
    p = np.stack([
        np.sum(amps[k] * np.sin(2 * np.pi * freqs[k] * s[:, None] + phases[k]), axis=1)
        for k in range(3)
    ], axis=1) + np.outer(s, rng.normal(0, 0.5, 3))
    rv = np.stack([
        0.8 * np.sin(2 * np.pi * freqs[k, 0] * s + phases[k, 1]) for k in range(3)
    ], axis=1)
    return Trajectory(t, make_T(Rotation.from_rotvec(rv).as_matrix(), p))


def random_rigid(seed: int, scale: float = 1.0) -> np.ndarray:
    """A random similarity [[s R, t], [0, 1]] as (R, t, s)."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    t = rng.normal(0, 10.0, 3)
    return R, t, scale


def perturbed_estimate(gt: Trajectory, seed: int, *, scale: float = 1.0, noise: float = 0.05,
                       rot_noise: float = 0.02, time_jitter: float = 0.004,
                       drop: float = 0.1) -> Trajectory:
    """``gt`` seen in another world frame (and scale), noisy, jittered in time, with gaps."""
    rng = np.random.default_rng(seed + 1000)
    R, t, s = random_rigid(seed, scale)
    keep = rng.random(len(gt)) > drop
    T = gt.T[keep]
    times = gt.t[keep] + rng.uniform(-time_jitter, time_jitter, keep.sum())
    p = T[:, :3, 3] + rng.normal(0, noise, (keep.sum(), 3))
    Rn = Rotation.from_rotvec(rng.normal(0, rot_noise, (keep.sum(), 3))).as_matrix()
    R_est = R.T @ T[:, :3, :3] @ Rn
    p_est = ((p - t) @ R) / s          # inverse of x -> s R x + t
    order = np.argsort(times)
    times, R_est, p_est = times[order], R_est[order], p_est[order]
    ok = np.concatenate([[True], np.diff(times) > 0])
    return Trajectory(times[ok], make_T(R_est[ok], p_est[ok]))


def to_evo(tr: Trajectory):
    """The same trajectory as an evo PoseTrajectory3D (oracle only)."""
    from evo.core.trajectory import PoseTrajectory3D

    q = tr.quaternions
    return PoseTrajectory3D(positions_xyz=tr.positions, orientations_quat_wxyz=q[:, [3, 0, 1, 2]],
                            timestamps=np.array(tr.t))
