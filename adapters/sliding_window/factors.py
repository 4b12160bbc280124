"""Factors of the sliding-window graph: keyframe states, stereo reprojection, prior.

Error convention (see :mod:`.preintegration`): a keyframe state's error is the 15-vector
``[dtheta, dp, dv, dbg, dba]`` with ``R <- R Exp(dtheta)``; a landmark is a world point
``P_W`` (m) with additive error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.geometry import so3_exp, so3_log

from .preintegration import STATE_DIM


@dataclass
class KeyframeState:
    """Navigation state of one keyframe: body pose, velocity and IMU biases.

    Args:
        t: frame time (s, camera clock).
        R: body orientation ``R_W_B``.
        p: body position in W (m).
        v: body velocity in W (m/s).
        bg: gyroscope bias (rad/s). ba: accelerometer bias (m/s^2).
    """

    t: float
    R: np.ndarray
    p: np.ndarray
    v: np.ndarray
    bg: np.ndarray
    ba: np.ndarray

    def as_tuple(self):
        return (self.R, self.p, self.v, self.bg, self.ba)

    def retract(self, d: np.ndarray) -> KeyframeState:
        return KeyframeState(
            self.t,
            self.R @ so3_exp(d[0:3]),
            self.p + d[3:6],
            self.v + d[6:9],
            self.bg + d[9:12],
            self.ba + d[12:15],
        )

    def minus(self, other: KeyframeState) -> np.ndarray:
        """``self ⊟ other``: the error that retracts ``other`` onto ``self``."""
        return np.concatenate(
            [
                so3_log(other.R.T @ self.R),
                self.p - other.p,
                self.v - other.v,
                self.bg - other.bg,
                self.ba - other.ba,
            ]
        )

    def copy(self) -> KeyframeState:
        return KeyframeState(self.t, self.R.copy(), self.p.copy(), self.v.copy(), self.bg.copy(), self.ba.copy())

    @property
    def T_W_B(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.p
        return T


@dataclass(frozen=True)
class StereoRig:
    """Camera extrinsics and measurement weights, all from the believed calibration.

    Args:
        R_CB, t_CB: (n_cam, 3, 3) and (n_cam, 3): body-to-camera transforms
            (``P_C = R_CB P_B + t_CB``), the inverse of each ``T_B_C``.
        sqrt_info: (n_cam, 2): ``(fx, fy) / sigma_px``, whitening of a residual in
            normalised image coordinates.
    """

    R_CB: np.ndarray
    t_CB: np.ndarray
    sqrt_info: np.ndarray

    @classmethod
    def from_calibration(cls, calibration: Calibration, pixel_sigma: float) -> StereoRig:
        R, t, s = [], [], []
        for cam in calibration.cameras[:2]:
            T_C_B = cam.T_C_B
            R.append(T_C_B[:3, :3])
            t.append(T_C_B[:3, 3])
            s.append(np.array(cam.intrinsics[:2]) / pixel_sigma)
        return cls(np.array(R), np.array(t), np.array(s))


@dataclass
class Observations:
    """Flat stereo observations: one row per (keyframe, landmark, camera).

    Args:
        state: (M,) index of the observing keyframe state.
        landmark: (M,) landmark index.
        cam: (M,) camera index (0 left, 1 right).
        xy: (M, 2) undistorted normalised image coordinates.
    """

    state: np.ndarray
    landmark: np.ndarray
    cam: np.ndarray
    xy: np.ndarray

    def __len__(self) -> int:
        return int(self.state.shape[0])

    def select(self, mask: np.ndarray) -> Observations:
        return Observations(self.state[mask], self.landmark[mask], self.cam[mask], self.xy[mask])

    @classmethod
    def empty(cls) -> Observations:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))


def huber_weights(e: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """IRLS weights and robust cost ``rho(e^2)`` of whitened residual norms ``e``."""
    inlier = e <= k
    w = np.where(inlier, 1.0, k / np.maximum(e, 1e-12))
    cost = np.where(inlier, e * e, 2.0 * k * e - k * k)
    return w, cost


def reprojection(
    R: np.ndarray,
    p: np.ndarray,
    P_W: np.ndarray,
    obs: Observations,
    rig: StereoRig,
    *,
    jacobians: bool = True,
    min_depth: float = 0.05,
):
    """Whitened stereo reprojection residuals and their Jacobians, vectorised.

    Args:
        R, p: (K,3,3), (K,3) keyframe body poses ``R_W_B, p_W``.
        P_W: (L,3) landmarks in W.
        obs: the observations.
        rig: extrinsics and whitening.

    Returns:
        ``(r (M,2), valid (M,), J_pose (M,2,6) [dtheta, dp], J_lm (M,2,3))``; invalid rows
        (point behind the camera) have zero residual and Jacobians.
    """
    k, lm, c = obs.state, obs.landmark, obs.cam
    M = len(k)
    if M == 0:
        z0 = np.zeros((0, 2))
        return (z0, np.zeros(0, bool), None, None) if not jacobians else (z0, np.zeros(0, bool), np.zeros((0, 2, 6)), np.zeros((0, 2, 3)))
    # per (keyframe, camera) world-to-camera transforms (2K small products), then one
    # gather: every per-observation quantity below is component arithmetic on (M, 3)
    # arrays, not batched 3x3 matrix products (several times faster in numpy)
    n_cam = rig.R_CB.shape[0]
    RT = np.transpose(R, (0, 2, 1))  # R_B_W per keyframe
    R_CW = np.einsum("cij,kjl->kcil", rig.R_CB, RT).reshape(-1, 3, 3)
    t_CW = (np.einsum("cij,kj->kci", rig.R_CB, -np.einsum("kij,kj->ki", RT, p)) + rig.t_CB[None]).reshape(-1, 3)
    sc = k * n_cam + c
    Rg = R_CW[sc]  # (M, 3, 3)
    P = P_W[lm]
    P_C = np.einsum("mij,mj->mi", Rg, P) + t_CW[sc]
    z = P_C[:, 2]
    valid = z > min_depth
    zs = np.where(valid, z, 1.0)
    inv_z = 1.0 / zs
    proj = P_C[:, :2] * inv_z[:, None]
    s = rig.sqrt_info[c]
    r = (proj - obs.xy) * s
    r[~valid] = 0.0
    if not jacobians:
        return r, valid, None, None
    # d r / d P_C = s * [[1/z, 0, -x/z], [0, 1/z, -y/z]] (x, y = projection), zero if invalid
    a0 = np.where(valid, s[:, 0] * inv_z, 0.0)[:, None]
    a1 = np.where(valid, s[:, 1] * inv_z, 0.0)[:, None]
    J_lm = np.empty((M, 2, 3))
    J_lm[:, 0] = a0 * (Rg[:, 0] - proj[:, 0:1] * Rg[:, 2])  # d r / d P_W = (d r / d P_C) R_CW
    J_lm[:, 1] = a1 * (Rg[:, 1] - proj[:, 1:2] * Rg[:, 2])
    Rcb = rig.R_CB[c]
    A0 = a0 * (Rcb[:, 0] - proj[:, 0:1] * Rcb[:, 2])  # d r / d P_B rows
    A1 = a1 * (Rcb[:, 1] - proj[:, 1:2] * Rcb[:, 2])
    P_B = np.einsum("mji,mj->mi", R[k], P - p[k])
    J_pose = np.empty((M, 2, 6))
    # rotation (right perturbation): d r / d theta = (d r / d P_B) skew(P_B), row a -> a x P_B
    for row, a in ((0, A0), (1, A1)):
        J_pose[:, row, 0] = a[:, 1] * P_B[:, 2] - a[:, 2] * P_B[:, 1]
        J_pose[:, row, 1] = a[:, 2] * P_B[:, 0] - a[:, 0] * P_B[:, 2]
        J_pose[:, row, 2] = a[:, 0] * P_B[:, 1] - a[:, 1] * P_B[:, 0]
    J_pose[:, :, 3:6] = -J_lm
    return r, valid, J_pose, J_lm


@dataclass
class Prior:
    """A linear(ised) prior ``r = r0 + J (x ⊟ x_lin)`` on some keyframe states.

    It is the result of marginalisation (or the initial gauge prior). ``J`` is kept at
    the linearisation point ``x_lin`` (first-estimate Jacobians); the rotation part of
    ``x ⊟ x_lin`` is ``Log(R_lin^T R)``, whose Jacobian ``Jr^-1`` is taken as identity —
    exact at the linearisation point and the documented approximation elsewhere.

    Args:
        keys: keyframe ids (not window positions) the prior is over, in block order.
        x_lin: their states at linearisation.
        J: (n, 15 * len(keys)) square-root information.
        r0: (n,) residual at ``x_lin``.
    """

    keys: list[int]
    x_lin: list[KeyframeState]
    J: np.ndarray
    r0: np.ndarray

    def residual(self, states: list[KeyframeState]) -> np.ndarray:
        d = np.concatenate([s.minus(lin) for s, lin in zip(states, self.x_lin)])
        return self.r0 + self.J @ d

    @classmethod
    def from_information(
        cls, keys: list[int], x_lin: list[KeyframeState], H: np.ndarray, b: np.ndarray, eps: float = 1e-10
    ) -> Prior:
        """Square-root form of the quadratic ``1/2 d^T H d + b^T d`` (+ const).

        ``J^T J = H`` and ``J^T r0 = b`` on the range of H; directions with eigenvalue
        below ``eps * max`` carry no information and are dropped.
        """
        H = 0.5 * (H + H.T)
        w, V = np.linalg.eigh(H)
        keep = w > max(eps * max(w.max(), 0.0), 1e-14)
        sw = np.sqrt(w[keep])
        J = sw[:, None] * V[:, keep].T
        r0 = (V[:, keep].T @ b) / sw
        return cls(list(keys), [x.copy() for x in x_lin], J, r0)

    @property
    def information(self) -> np.ndarray:
        """``J^T J`` (constant: the Jacobian stays at the linearisation point), computed once."""
        info = self.__dict__.get("_information")
        if info is None:
            info = self.__dict__["_information"] = self.J.T @ self.J
        return info

    @property
    def dim(self) -> int:
        return STATE_DIM * len(self.keys)
