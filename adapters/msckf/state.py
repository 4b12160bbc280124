"""The filter state: IMU mean, clone window, and the error-state covariance helper.

Error state (OpenVINS order, right/local rotation perturbation ``R = R_hat Exp(dtheta)``)::

    [ dtheta (3) | dp (3) | dv (3) | dbg (3) | dba (3) | clone_1 [dtheta, dp] | ... ]

``R`` is R_WB (body = IMU to world), ``p`` = p_WB, ``v`` in W. A clone is the body pose at
a camera time; clone ``i``'s error occupies columns ``15 + 6 i`` .. ``15 + 6 i + 6``.

First-estimate Jacobians (OpenVINS ``do_fej``): the IMU state keeps ``R_fej, p_fej,
v_fej``, its estimate as propagated to the current time before any update there, and
each clone keeps the pose it had when it was cloned. The propagator and the feature
updater linearise at these, so the linearised system keeps the four directions a VIO
cannot observe (global position, yaw) unobservable: no spurious information enters
them, and the covariance stays consistent over long runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vio_gym.geometry import so3_exp

IMU_DIM = 15
CLONE_DIM = 6
THETA, POS, VEL, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)


@dataclass
class Clone:
    """Body pose at camera frame ``frame`` (time ``t``, IMU clock); ``R_fej, p_fej`` the
    pose when cloned (its first estimate)."""

    frame: int
    t: float
    R: np.ndarray
    p: np.ndarray
    R_fej: np.ndarray | None = None
    p_fej: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.R_fej is None:
            self.R_fej = self.R.copy()
        if self.p_fej is None:
            self.p_fej = self.p.copy()


@dataclass
class State:
    """Mean of the IMU state and clones, plus the covariance ``P`` of the error state."""

    t: float
    R: np.ndarray
    p: np.ndarray
    v: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    P: np.ndarray
    clones: list[Clone] = field(default_factory=list)
    R_fej: np.ndarray | None = None
    p_fej: np.ndarray | None = None
    v_fej: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.set_fej()

    def set_fej(self) -> None:
        """The current IMU estimate becomes the first estimate (after a propagation)."""
        self.R_fej, self.p_fej, self.v_fej = self.R.copy(), self.p.copy(), self.v.copy()

    @property
    def dim(self) -> int:
        return IMU_DIM + CLONE_DIM * len(self.clones)

    def clone_index(self, frame: int) -> int:
        for i, c in enumerate(self.clones):
            if c.frame == frame:
                return i
        raise KeyError(frame)

    @staticmethod
    def clone_slice(i: int) -> slice:
        s = IMU_DIM + CLONE_DIM * i
        return slice(s, s + CLONE_DIM)

    # -- window operations ---------------------------------------------------------------
    def augment(self, frame: int) -> None:
        """Clone the current IMU pose; the new clone's error equals [dtheta, dp] (OpenVINS
        ``StateHelper::augment_clone``): P_new = [[P, P J^T], [J P, J P J^T]]."""
        n = self.dim
        J = np.zeros((CLONE_DIM, n))
        J[0:3, THETA] = np.eye(3)
        J[3:6, POS] = np.eye(3)
        PJ = self.P @ J.T
        P = np.empty((n + CLONE_DIM, n + CLONE_DIM))
        P[:n, :n] = self.P
        P[:n, n:] = PJ
        P[n:, :n] = PJ.T
        P[n:, n:] = J @ PJ
        self.P = P
        self.clones.append(Clone(frame, self.t, self.R.copy(), self.p.copy()))

    def marginalize(self, i: int) -> None:
        """Drop clone ``i`` from the window (its rows and columns of P)."""
        s = self.clone_slice(i)
        keep = np.r_[0 : s.start, s.stop : self.dim]
        self.P = self.P[np.ix_(keep, keep)]
        del self.clones[i]

    def correct(self, dx: np.ndarray) -> None:
        """Apply an error-state correction (boxplus) to the mean."""
        self.R = self.R @ so3_exp(dx[THETA])
        self.p = self.p + dx[POS]
        self.v = self.v + dx[VEL]
        self.bg = self.bg + dx[BG]
        self.ba = self.ba + dx[BA]
        for i, c in enumerate(self.clones):
            d = dx[self.clone_slice(i)]
            c.R = c.R @ so3_exp(d[:3])
            c.p = c.p + d[3:]

    def symmetrize(self) -> None:
        self.P = 0.5 * (self.P + self.P.T)

    def pose_covariance(self) -> np.ndarray:
        """6x6 covariance of [dtheta, dp] of the current IMU pose."""
        idx = np.r_[0:6]
        return self.P[np.ix_(idx, idx)]
