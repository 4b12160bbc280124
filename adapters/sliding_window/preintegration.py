"""On-manifold IMU preintegration with bias Jacobians (Forster et al., TRO 2017).

Between two keyframes i and j the IMU measurements are summarised, once, as relative
motion increments expressed in the body frame of i, independent of the (unknown) states
at i and j:

    dR_ij = prod Exp((w_k - bg) dt)                         (rotation, B_i <- B_j)
    dv_ij = sum dR_ik (a_k - ba) dt                          (m/s, in B_i)
    dp_ij = sum dv_ik dt + 1/2 dR_ik (a_k - ba) dt^2         (m,   in B_i)

with the first-order Jacobians of the increments with respect to the biases, so a small
bias change in the optimiser corrects the increments without re-integrating; and the
9x9 covariance of ``[dphi, dv, dp]`` propagated from the IMU noise densities.

The residual of a factor between states ``x_i = (R_i, p_i, v_i, bg_i, ba_i)`` and
``x_j`` is (world gravity ``GRAVITY_W`` along -z):

    r_R = Log( (dR_ij Exp(J_R^g dbg))^T R_i^T R_j )
    r_v = R_i^T (v_j - v_i - g dt_ij) - (dv_ij + J_v^g dbg + J_v^a dba)
    r_p = R_i^T (p_j - p_i - v_i dt_ij - 1/2 g dt_ij^2) - (dp_ij + J_p^g dbg + J_p^a dba)
    r_bg = bg_j - bg_i,   r_ba = ba_j - ba_i        (bias random walk)

with ``dbg = bg_i - bg_hat`` relative to the biases the increments were integrated
with. The state error convention (shared by the whole optimiser) is the 15-vector
``[dtheta, dp, dv, dbg, dba]`` with ``R <- R Exp(dtheta)`` (right, body-frame
perturbation) and additive world-frame position and velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.geometry import (
    GRAVITY_W,
    right_jacobian_so3,
    skew,
    so3_exp,
    so3_log,
)
from vio_gym.geometry import right_jacobian_inv_so3 as right_jacobian_so3_inv


def _exp_and_right_jacobian(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``exp([phi]x)`` and the right Jacobian ``J_r(phi)`` of rotation vectors (m, 3), the
    formulas of :func:`vio_gym.geometry.so3_exp` / ``right_jacobian_so3`` evaluated for
    all at once (the same series below their small-angle thresholds)."""
    theta = np.sqrt(np.einsum("ij,ij->i", phi, phi))
    K = skew(phi)
    KK = K @ K
    eye = np.eye(3)[None]
    t = np.where(theta < 1e-8, 1.0, theta)
    a = np.where(theta < 1e-8, 1.0, np.sin(t) / t)[:, None, None]
    b = np.where(theta < 1e-8, 0.5, (1.0 - np.cos(t)) / t**2)[:, None, None]
    R = eye + a * K + b * KK
    tj = np.where(theta < 1e-7, 1.0, theta)
    bj = np.where(theta < 1e-7, 0.5, (1.0 - np.cos(tj)) / tj**2)[:, None, None]
    cj = np.where(theta < 1e-7, 1.0 / 6.0, (tj - np.sin(tj)) / tj**3)[:, None, None]
    return R, eye - bj * K + cj * KK


def _prefix(x0: np.ndarray, increments: np.ndarray) -> np.ndarray:
    """``x0`` followed by its running sums with ``increments`` (m, ...): (m + 1, ...)."""
    return np.concatenate([x0[None], x0 + np.cumsum(increments, axis=0)])


#: Slices of the 15-dim state error ``[dtheta, dp, dv, dbg, dba]``.
THETA, POS, VEL, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
STATE_DIM = 15


@dataclass(frozen=True)
class ImuNoise:
    """Continuous-time IMU noise (Kalibr units), taken from ``ImuCalibration``.

    Args:
        gyro_noise: gyroscope white noise density, rad/s/sqrt(Hz).
        accel_noise: accelerometer white noise density, m/s^2/sqrt(Hz).
        gyro_walk: gyroscope bias random walk, rad/s^2/sqrt(Hz).
        accel_walk: accelerometer bias random walk, m/s^3/sqrt(Hz).
    """

    gyro_noise: float
    accel_noise: float
    gyro_walk: float
    accel_walk: float


def imu_segment(samples: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Piecewise-linear IMU signal on ``[t0, t1]`` as midpoint intervals.

    Args:
        samples: (n, 7) rows ``[t, wx, wy, wz, ax, ay, az]`` covering ``[t0, t1]`` (a
            sample at or before t0 and one at or after t1 give exact boundaries; missing
            ones are held constant).
        t0, t1: interval on the IMU clock (s).

    Returns:
        ``(dt (m,), gyro (m,3), accel (m,3))``: the interval split at every sample time,
        each piece with the mean of the linearly interpolated signal at its ends.
    """
    s = np.asarray(samples, dtype=np.float64)
    if s.shape[0] == 0 or t1 <= t0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
    t = s[:, 0]
    inner = t[(t > t0) & (t < t1)]
    knots = np.concatenate([[t0], inner, [t1]])
    vals = np.stack([np.interp(knots, t, s[:, c]) for c in range(1, 7)], axis=1)
    mid = 0.5 * (vals[1:] + vals[:-1])
    return np.diff(knots), mid[:, :3], mid[:, 3:]


class Preintegration:
    """IMU increments between two keyframes, their covariance and bias Jacobians.

    Args:
        bg, ba: the bias estimates (linearisation point) the increments use.
        noise: IMU noise densities.
    """

    def __init__(self, bg: np.ndarray, ba: np.ndarray, noise: ImuNoise) -> None:
        self.bg = np.array(bg, dtype=np.float64)
        self.ba = np.array(ba, dtype=np.float64)
        self.noise = noise
        self.dt = 0.0
        self.dR = np.eye(3)
        self.dv = np.zeros(3)
        self.dp = np.zeros(3)
        self.cov = np.zeros((9, 9))  # order [dphi, dv, dp]
        self.J_R_bg = np.zeros((3, 3))
        self.J_v_bg = np.zeros((3, 3))
        self.J_v_ba = np.zeros((3, 3))
        self.J_p_bg = np.zeros((3, 3))
        self.J_p_ba = np.zeros((3, 3))
        self._segments: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._information: np.ndarray | None = None

    # -- integration ------------------------------------------------------------------
    def integrate(self, dt: np.ndarray, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Add IMU pieces (durations (m,), body rates (m,3), specific forces (m,3))."""
        dt = np.asarray(dt, dtype=np.float64)
        gyro = np.asarray(gyro, dtype=np.float64)
        accel = np.asarray(accel, dtype=np.float64)
        self._segments.append((dt.copy(), gyro.copy(), accel.copy()))
        self._information = None
        ng2 = self.noise.gyro_noise**2
        na2 = self.noise.accel_noise**2
        use = dt > 0.0
        if not np.any(use):
            return
        dt, gyro, accel = dt[use], gyro[use], accel[use]
        h = dt[:, None, None]
        w_c = gyro - self.bg
        a_c = accel - self.ba
        dR_all, Jr_all = _exp_and_right_jacobian(w_c * dt[:, None])
        half_all, Jr_half_all = _exp_and_right_jacobian(0.5 * w_c * dt[:, None])
        # The recursion of Forster et al. with the specific force rotated by the
        # mid-interval attitude (second-order accurate; the plain step biases dv by
        # w*a*dt/2 per step), written for all samples at once: only the attitude product
        # and the covariance are sequential, every other increment and bias Jacobian is a
        # cumulative sum (the attitude Jacobian after rotating it into the start frame:
        # D_k J_k = D_0 J_0 - sum_{i<k} D_{i+1} Jr_i h_i, with D_k the attitude before k).
        m = len(dt)
        D = np.empty((m + 1, 3, 3))
        D[0] = self.dR
        for k in range(m):
            D[k + 1] = D[k] @ dR_all[k]
        R_mid = D[:-1] @ half_all
        DJ = _prefix(self.dR @ self.J_R_bg, -(D[1:] @ Jr_all) * h)
        J_R = D.transpose(0, 2, 1) @ DJ  # J_R_bg before each sample, and after the last
        J_Rmid_bg = half_all.transpose(0, 2, 1) @ J_R[:-1] - Jr_half_all * (0.5 * h)
        Ra = R_mid @ skew(a_c)
        RaJ = Ra @ J_Rmid_bg
        J_v_ba = _prefix(self.J_v_ba, -R_mid * h)
        J_v_bg = _prefix(self.J_v_bg, -RaJ * h)
        self.J_p_ba = _prefix(self.J_p_ba, J_v_ba[:-1] * h - 0.5 * R_mid * h * h)[-1]
        self.J_p_bg = _prefix(self.J_p_bg, J_v_bg[:-1] * h - 0.5 * RaJ * h * h)[-1]
        self.J_v_ba, self.J_v_bg, self.J_R_bg = J_v_ba[-1], J_v_bg[-1], J_R[-1]
        # covariance of [dphi, dv, dp]: x_{k+1} = A_k x_k + Bg_k n_g + Ba_k n_a
        A = np.zeros((m, 9, 9))
        A[:, 0:3, 0:3] = dR_all.transpose(0, 2, 1)
        A[:, 3:6, 0:3] = -Ra * h
        A[:, 6:9, 0:3] = -0.5 * Ra * h * h
        A[:, 3:6, 3:6] = np.eye(3)
        A[:, 6:9, 6:9] = np.eye(3)
        A[:, 6:9, 3:6] = np.eye(3) * h
        Ba = np.concatenate([R_mid * h, 0.5 * R_mid * h * h], axis=1)  # rows 3:9
        Q = np.zeros((m, 9, 9))
        Q[:, 0:3, 0:3] = ng2 * h * (Jr_all @ Jr_all.transpose(0, 2, 1))
        Q[:, 3:9, 3:9] = (na2 / h) * (Ba @ Ba.transpose(0, 2, 1))
        AT = A.transpose(0, 2, 1)
        cov = self.cov
        for k in range(m):
            cov = A[k] @ cov @ AT[k] + Q[k]
        self.cov = cov
        # mean increments
        Rm_a = (R_mid @ a_c[:, :, None])[:, :, 0]
        hv = dt[:, None]
        dv = _prefix(self.dv, Rm_a * hv)
        self.dp = _prefix(self.dp, dv[:-1] * hv + 0.5 * Rm_a * hv * hv)[-1]
        self.dv = dv[-1]
        self.dR = D[-1]
        self.dt += float(dt.sum())

    def repropagate(self, bg: np.ndarray, ba: np.ndarray) -> None:
        """Integrate the stored measurements again about new bias estimates."""
        segments = self._segments
        self.__init__(bg, ba, self.noise)
        if segments:  # one batch: the same recursion, sample by sample
            self.integrate(*(np.concatenate(parts) for parts in zip(*segments)))

    def merged(self, other: Preintegration) -> Preintegration:
        """A new preintegration i->k from this one (i->j) and ``other`` (j->k), re-integrated."""
        out = Preintegration(self.bg, self.ba, self.noise)
        segments = self._segments + other._segments
        if segments:
            out.integrate(*(np.concatenate(parts) for parts in zip(*segments)))
        return out

    # -- bias-corrected increments ------------------------------------------------------
    def corrected(self, bg: np.ndarray, ba: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dR, dv, dp)`` corrected to first order for biases ``bg, ba``."""
        dbg = np.asarray(bg) - self.bg
        dba = np.asarray(ba) - self.ba
        dR = self.dR @ so3_exp(self.J_R_bg @ dbg)
        dv = self.dv + self.J_v_bg @ dbg + self.J_v_ba @ dba
        dp = self.dp + self.J_p_bg @ dbg + self.J_p_ba @ dba
        return dR, dv, dp

    def predict(self, R_i, p_i, v_i, bg, ba) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State at j predicted from state at i: ``(R_j, p_j, v_j)``."""
        dR, dv, dp = self.corrected(bg, ba)
        T = self.dt
        R_j = R_i @ dR
        v_j = v_i + GRAVITY_W * T + R_i @ dv
        p_j = p_i + v_i * T + 0.5 * GRAVITY_W * T * T + R_i @ dp
        return R_j, p_j, v_j

    # -- factor ----------------------------------------------------------------------------
    def information(self) -> np.ndarray:
        """15x15 information of the residual ``[r_R, r_p, r_v, r_bg, r_ba]``."""
        if self._information is not None:
            return self._information
        cov = np.zeros((15, 15))
        # reorder [dphi, dv, dp] -> [r_R, r_p, r_v]
        order = np.r_[0:3, 6:9, 3:6]
        cov[:9, :9] = self.cov[np.ix_(order, order)]
        T = max(self.dt, 1e-6)
        cov[BG, BG] = np.eye(3) * self.noise.gyro_walk**2 * T
        cov[BA, BA] = np.eye(3) * self.noise.accel_walk**2 * T
        cov[:9, :9] += np.eye(9) * 1e-12
        self._information = np.linalg.inv(cov)
        return self._information

    def residual(self, xi, xj) -> np.ndarray:
        """The 15-dim residual ``[r_R, r_p, r_v, r_bg, r_ba]`` between states ``xi, xj``.

        States are tuples ``(R, p, v, bg, ba)``.
        """
        return self.residual_and_jacobians(xi, xj, jacobians=False)[0]

    def residual_and_jacobians(self, xi, xj, jacobians: bool = True):
        """Residual (15,) and its Jacobians (15x15 each) w.r.t. the errors of ``xi``, ``xj``."""
        R_i, p_i, v_i, bg_i, ba_i = xi
        R_j, p_j, v_j, bg_j, ba_j = xj
        T = self.dt
        g = GRAVITY_W
        dbg = bg_i - self.bg
        dba = ba_i - self.ba
        dR_corr = self.dR @ so3_exp(self.J_R_bg @ dbg)
        dv = self.dv + self.J_v_bg @ dbg + self.J_v_ba @ dba
        dp = self.dp + self.J_p_bg @ dbg + self.J_p_ba @ dba
        RiT = R_i.T
        vel_term = RiT @ (v_j - v_i - g * T)
        pos_term = RiT @ (p_j - p_i - v_i * T - 0.5 * g * T * T)
        E = dR_corr.T @ RiT @ R_j
        r_R = so3_log(E)
        r = np.concatenate([r_R, pos_term - dp, vel_term - dv, bg_j - bg_i, ba_j - ba_i])
        if not jacobians:
            return r, None, None
        Jri = right_jacobian_so3_inv(r_R)
        Ji = np.zeros((15, 15))
        Jj = np.zeros((15, 15))
        Ji[THETA, THETA] = -Jri @ R_j.T @ R_i
        Jj[THETA, THETA] = Jri
        Ji[THETA, BG] = -Jri @ E.T @ right_jacobian_so3(self.J_R_bg @ dbg) @ self.J_R_bg
        Ji[POS, THETA] = skew(pos_term)
        Ji[POS, POS] = -RiT
        Jj[POS, POS] = RiT
        Ji[POS, VEL] = -RiT * T
        Ji[POS, BG] = -self.J_p_bg
        Ji[POS, BA] = -self.J_p_ba
        Ji[VEL, THETA] = skew(vel_term)
        Ji[VEL, VEL] = -RiT
        Jj[VEL, VEL] = RiT
        Ji[VEL, BG] = -self.J_v_bg
        Ji[VEL, BA] = -self.J_v_ba
        Ji[BG, BG] = -np.eye(3)
        Jj[BG, BG] = np.eye(3)
        Ji[BA, BA] = -np.eye(3)
        Jj[BA, BA] = np.eye(3)
        return r, Ji, Jj


def _right_jacobian_inv_batch(phi: np.ndarray) -> np.ndarray:
    """:func:`~vio_gym.geometry.right_jacobian_inv_so3` of rotation vectors (F, 3)."""
    theta = np.sqrt(np.einsum("ij,ij->i", phi, phi))
    K = skew(phi)
    t = np.where(theta < 1e-7, 1.0, theta)
    coef = np.where(theta < 1e-7, 1.0 / 12.0, 1.0 / t**2 - 0.5 / (t * np.tan(0.5 * t)))
    return np.eye(3)[None] + 0.5 * K + coef[:, None, None] * (K @ K)


def _log_batch(R: np.ndarray) -> np.ndarray:
    """:func:`~vio_gym.geometry.so3_log` of rotation matrices (F, 3, 3), its formulas
    (the antisymmetric part near identity, scipy near pi) for all at once."""
    c = np.clip(0.5 * (np.einsum("fii->f", R) - 1.0), -1.0, 1.0)
    w = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    theta = np.arccos(c)
    scale = np.where(c > 1.0 - 1e-10, 0.5, 0.5 * theta / np.sin(np.where(c > 1.0 - 1e-10, 1.0, theta)))
    out = scale[:, None] * w
    far = theta > np.pi - 1e-3
    if np.any(far):
        out[far] = np.array([so3_log(Rf) for Rf in R[far]])
    return out


def batch_residuals_and_jacobians(factors: list[Preintegration], xi: list, xj: list,
                                  jacobians: bool = True):
    """:meth:`Preintegration.residual_and_jacobians` of F factors at once.

    ``xi``, ``xj``: the F state tuples ``(R, p, v, bg, ba)`` at each factor's ends.
    Returns residuals (F, 15) and, with ``jacobians``, Jacobians (F, 15, 15) each.
    """
    F = len(factors)
    R_i, p_i, v_i, bg_i, ba_i = (np.array(a) for a in zip(*xi))
    R_j, p_j, v_j, bg_j, ba_j = (np.array(a) for a in zip(*xj))
    T = np.array([f.dt for f in factors])[:, None]
    g = GRAVITY_W
    J_R_bg = np.array([f.J_R_bg for f in factors])
    J_v_bg, J_v_ba = np.array([f.J_v_bg for f in factors]), np.array([f.J_v_ba for f in factors])
    J_p_bg, J_p_ba = np.array([f.J_p_bg for f in factors]), np.array([f.J_p_ba for f in factors])
    dbg = (bg_i - np.array([f.bg for f in factors]))[:, :, None]
    dba = (ba_i - np.array([f.ba for f in factors]))[:, :, None]
    phi = (J_R_bg @ dbg)[:, :, 0]
    Exp_phi, Jr_phi = _exp_and_right_jacobian(phi)
    dR_corr = np.array([f.dR for f in factors]) @ Exp_phi
    dv = np.array([f.dv for f in factors]) + (J_v_bg @ dbg + J_v_ba @ dba)[:, :, 0]
    dp = np.array([f.dp for f in factors]) + (J_p_bg @ dbg + J_p_ba @ dba)[:, :, 0]
    RiT = R_i.transpose(0, 2, 1)
    vel_term = (RiT @ (v_j - v_i - g * T)[:, :, None])[:, :, 0]
    pos_term = (RiT @ (p_j - p_i - v_i * T - 0.5 * g * T * T)[:, :, None])[:, :, 0]
    E = dR_corr.transpose(0, 2, 1) @ RiT @ R_j
    r_R = _log_batch(E)
    r = np.concatenate([r_R, pos_term - dp, vel_term - dv, bg_j - bg_i, ba_j - ba_i], axis=1)
    if not jacobians:
        return r, None, None
    Jri = _right_jacobian_inv_batch(r_R)
    eye = np.eye(3)[None]
    Ji = np.zeros((F, 15, 15))
    Jj = np.zeros((F, 15, 15))
    Ji[:, THETA, THETA] = -Jri @ R_j.transpose(0, 2, 1) @ R_i
    Jj[:, THETA, THETA] = Jri
    Ji[:, THETA, BG] = -Jri @ E.transpose(0, 2, 1) @ Jr_phi @ J_R_bg
    Ji[:, POS, THETA] = skew(pos_term)
    Ji[:, POS, POS] = -RiT
    Jj[:, POS, POS] = RiT
    Ji[:, POS, VEL] = -RiT * T[:, :, None]
    Ji[:, POS, BG] = -J_p_bg
    Ji[:, POS, BA] = -J_p_ba
    Ji[:, VEL, THETA] = skew(vel_term)
    Ji[:, VEL, VEL] = -RiT
    Jj[:, VEL, VEL] = RiT
    Ji[:, VEL, BG] = -J_v_bg
    Ji[:, VEL, BA] = -J_v_ba
    Ji[:, BG, BG] = -eye
    Jj[:, BG, BG] = eye
    Ji[:, BA, BA] = -eye
    Jj[:, BA, BA] = eye
    return r, Ji, Jj
