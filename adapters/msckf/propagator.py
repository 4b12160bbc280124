"""IMU propagation of the mean (by :mod:`vio_gym.imu`) and of the error-state covariance.

Continuous error dynamics for the local rotation error ``R = R_hat Exp(dtheta)``, with
``w = w_m - bg``, ``a = a_m - ba`` (OpenVINS / Sola, "Quaternion kinematics", sec. 5)::

    dtheta' = -[w]x dtheta - dbg - n_g
    dv'     = -R [a]x dtheta - R dba - R n_a
    dp'     = dv
    dbg'    = n_wg,   dba' = n_wa

Discretised per IMU interval (``dt``), with ``Jr`` the right Jacobian of SO(3)::

    Phi_tt = Exp(-w dt)          Phi_tbg = -Jr(w dt) dt
    Phi_vt = -R [a]x dt          Phi_vba = -R dt
    Phi_pt = -R [a]x dt^2 / 2    Phi_pv = I dt     Phi_pba = -R dt^2 / 2

and the discrete noise ``Q = int Phi G Qc G^T Phi^T`` to first order, from the
continuous-time noise densities of the (believed) :class:`~vio_gym.calibration.ImuCalibration`.
The products of all intervals between two frames are applied to the whole covariance
(IMU block and its cross terms with the clones) in one ``filterpy.kalman.predict``.

First-estimate Jacobians (OpenVINS's FEJ, written for this local error): the attitude
blocks of the frame-to-frame transition are replaced by their closed form in the state
difference, evaluated at the IMU state's first estimate ``(R_fej, p_fej, v_fej)`` (before
the last update) and the newly propagated ``(R', p', v')``::

    Phi_tt = R'^T R_fej
    Phi_vt = -[v' - v_fej - g T]x R_fej
    Phi_pt = -[p' - p_fej - v_fej T - g T^2/2]x R_fej

With these the yaw and position directions of the error state at the first estimate map
exactly onto those at the propagated state, so propagation adds no information about
them (the bias blocks, outside those directions, stay the sampled products).
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import predict
from vio_gym_adapters.msckf.state import BA, BG, IMU_DIM, POS, THETA, VEL, State

from vio_gym.calibration import ImuCalibration
from vio_gym.geometry import GRAVITY_W, right_jacobian_so3, skew, so3_exp
from vio_gym.imu import ImuState, integrate_states


def imu_chunk(rows: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """IMU rows covering [t0, t1]: a row interpolated at t0, those inside, one at t1.

    Samples are interpolated linearly between neighbours and held constant past the ends
    (a gap, or a time offset that reaches past the newest sample).
    """
    if rows.shape[0] == 0:
        raise ValueError("no IMU rows")
    t = rows[:, 0]
    inside = rows[(t > t0 + 1e-9) & (t < t1 - 1e-9)]

    def at(x: float) -> np.ndarray:
        return np.array([x] + [np.interp(x, t, rows[:, j]) for j in range(1, 7)])

    return np.vstack([at(t0), inside, at(t1)]) if t1 > t0 + 1e-9 else at(t0)[None]


class Propagator:
    """Propagates a :class:`State` from its time to a later time with IMU rows.

    Args:
        imu: believed IMU noise model (continuous-time densities).
        method: integration scheme of the mean (:data:`vio_gym.imu.METHODS`).
        fej: first-estimate Jacobians (module docstring); False: the sampled products.
    """

    def __init__(self, imu: ImuCalibration, method: str = "rk4", fej: bool = True) -> None:
        self.method = method
        self.fej = fej
        self.Qc = np.diag(
            [imu.gyro_noise_density**2] * 3
            + [imu.accel_noise_density**2] * 3
            + [imu.gyro_random_walk**2] * 3
            + [imu.accel_random_walk**2] * 3
        )

    def propagate(self, state: State, rows: np.ndarray, t_end: float) -> None:
        """Move ``state`` (mean and covariance) to ``t_end`` using the IMU ``rows``."""
        if t_end <= state.t + 1e-9:
            return
        (R, p, v), Phi, Qd = self.frame_transition(state, rows, t_end)
        n = state.dim
        F = np.eye(n)
        F[:IMU_DIM, :IMU_DIM] = Phi
        Q = np.zeros((n, n))
        Q[:IMU_DIM, :IMU_DIM] = Qd
        _, state.P = predict(np.zeros(n), state.P, F, Q)
        state.symmetrize()
        state.R, state.p, state.v, state.t = R, p, v, float(t_end)
        state.set_fej()

    def frame_transition(self, state: State, rows: np.ndarray, t_end: float):
        """The propagated mean ``(R, p, v)`` at ``t_end``, the IMU error-state transition
        ``Phi`` (15x15, first-estimate attitude blocks when ``fej``) and noise ``Qd``."""
        chunk = imu_chunk(rows, state.t, t_end)
        start = ImuState(state.t, state.R, state.p, state.v)
        _, Rs, ps, vs = integrate_states(
            start, chunk, bias_gyro=state.bg, bias_accel=state.ba, method=self.method
        )
        Phi, Qd = self.transition(chunk, Rs, state.bg, state.ba)
        if self.fej:
            T = float(t_end - state.t)
            Rf, pf, vf = state.R_fej, state.p_fej, state.v_fej
            Phi[THETA, THETA] = Rs[-1].T @ Rf
            Phi[VEL, THETA] = -skew(vs[-1] - vf - GRAVITY_W * T) @ Rf
            Phi[POS, THETA] = -skew(ps[-1] - pf - vf * T - 0.5 * GRAVITY_W * T * T) @ Rf
        return (Rs[-1], ps[-1], vs[-1]), Phi, Qd

    def transition(
        self, chunk: np.ndarray, Rs: np.ndarray, bg: np.ndarray, ba: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """State transition and discrete noise of the IMU error state over ``chunk``."""
        Phi = np.eye(IMU_DIM)
        Qd = np.zeros((IMU_DIM, IMU_DIM))
        I3 = np.eye(3)
        for k in range(chunk.shape[0] - 1):
            dt = chunk[k + 1, 0] - chunk[k, 0]
            w = 0.5 * (chunk[k, 1:4] + chunk[k + 1, 1:4]) - bg
            a = 0.5 * (chunk[k, 4:7] + chunk[k + 1, 4:7]) - ba
            R = Rs[k]
            Jr = right_jacobian_so3(w * dt)
            Ra = R @ skew(a)
            Fk = np.eye(IMU_DIM)
            Fk[THETA, THETA] = so3_exp(-w * dt)
            Fk[THETA, BG] = -Jr * dt
            Fk[VEL, THETA] = -Ra * dt
            Fk[VEL, BA] = -R * dt
            Fk[POS, THETA] = -0.5 * Ra * dt * dt
            Fk[POS, VEL] = I3 * dt
            Fk[POS, BA] = -0.5 * R * dt * dt
            G = np.zeros((IMU_DIM, 12))
            G[THETA, 0:3] = -Jr
            G[VEL, 3:6] = -R
            G[POS, 3:6] = -0.5 * R * dt
            G[BG, 6:9] = I3
            G[BA, 9:12] = I3
            Qk = G @ self.Qc @ G.T * dt
            Phi = Fk @ Phi
            Qd = Fk @ Qd @ Fk.T + Qk
        return Phi, Qd
