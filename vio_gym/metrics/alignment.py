"""Trajectory alignment: Umeyama SE(3) / Sim(3) and 4-DoF position + yaw.

All methods find the transform ``x -> s R x + t`` that maps estimated positions onto
reference positions in the least-squares sense (positions only, as evo does):

    minimise  sum_i || p_ref_i - (s R p_est_i + t) ||^2

- ``se3``: R in SO(3), s = 1 (Umeyama 1991 without scale; evo ``-a``);
- ``sim3``: R in SO(3), s > 0 (Umeyama with scale; evo ``-as``);
- ``posyaw``: R a rotation about the gravity axis z by yaw angle psi, s = 1 — the 4-DoF
  alignment natural for VIO, where roll and pitch are observable from gravity;
- ``none``: identity.

An aligned pose is ``T' = [[R, t], [0, 1]] @ [[R_est, s p_est], [0, 1]]``: positions
become ``s R p + t``, orientations ``R R_est`` (the scale touches positions only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.errors import TrajectoryError

ALIGNMENTS = ("se3", "sim3", "posyaw", "none")


class DegenerateAlignment(TrajectoryError):
    """Too few, or collinear, points: the alignment rotation is not determined."""


def _points(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise TrajectoryError(f"points must be (N,3), got {a.shape}", field=name)
    return a


def umeyama(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity (or rigid) transform mapping ``src`` points onto ``dst``.

    With means mu_s, mu_d, variance sigma_s^2 = (1/N) sum ||src_i - mu_s||^2 and covariance
    C = (1/N) sum (dst_i - mu_d)(src_i - mu_s)^T = U D V^T (SVD), and
    S = diag(1, 1, det(U) det(V) < 0 ? -1 : 1):

        R = U S V^T,  s = tr(D S) / sigma_s^2  (1 without scale),  t = mu_d - s R mu_s.

    Args:
        src: (N,3) points to move (estimate positions).
        dst: (N,3) target points (reference positions).
        with_scale: also estimate the scale s (Sim(3)).

    Returns:
        ``(R (3,3), t (3,), s)`` with ``dst ~ s R src + t``.

    Raises:
        TrajectoryError: shapes differ, or the covariance has rank < 2 (fewer than three
            non-collinear points: the rotation is not determined).
    """
    src = _points(src, "src")
    dst = _points(dst, "dst")
    if src.shape != dst.shape:
        raise TrajectoryError(f"src {src.shape} and dst {dst.shape} differ in shape")
    n = src.shape[0]
    if n == 0:
        raise DegenerateAlignment("cannot align zero points")
    mu_s = src.mean(axis=0)
    mu_d = dst.mean(axis=0)
    src_c = src - mu_s
    dst_c = dst - mu_d
    var_s = float(np.einsum("ij,ij->", src_c, src_c)) / n
    cov = dst_c.T @ src_c / n
    U, d, Vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise DegenerateAlignment(
            f"degenerate alignment: {n} point(s) do not span a plane (covariance rank < 2)"
        )
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0.0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * (R @ mu_s)
    return R, t, s


def yaw_alignment(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares translation + rotation about z (4-DoF) mapping ``src`` onto ``dst``.

    With centred points a_i = src_i - mu_s, b_i = dst_i - mu_d:

        psi = atan2( sum (a_x b_y - a_y b_x), sum (a_x b_x + a_y b_y) ),
        R = Rz(psi),  t = mu_d - R mu_s,  s = 1.

    Returns ``(R, t, 1.0)``; psi = 0 when the points have no horizontal spread.
    """
    src = _points(src, "src")
    dst = _points(dst, "dst")
    if src.shape != dst.shape or src.shape[0] == 0:
        raise TrajectoryError(f"cannot align src {src.shape} onto dst {dst.shape}")
    mu_s = src.mean(axis=0)
    mu_d = dst.mean(axis=0)
    a = src - mu_s
    b = dst - mu_d
    sin_part = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    cos_part = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    psi = float(np.arctan2(sin_part, cos_part))
    c, s_ = np.cos(psi), np.sin(psi)
    R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    t = mu_d - R @ mu_s
    return R, t, 1.0


@dataclass(frozen=True, eq=False)
class Alignment:
    """The transform ``x -> scale * R x + t`` applied to the estimate.

    Attributes:
        method: ``se3``, ``sim3``, ``posyaw`` or ``none``.
        R: (3,3) rotation; t: (3,) translation (m); scale: s (1 unless ``sim3``).
        n_used: number of pose pairs the alignment was fitted on.
    """

    method: str
    R: np.ndarray
    t: np.ndarray
    scale: float
    n_used: int

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=np.float64).reshape(3, 3)
        t = np.array(self.t, dtype=np.float64).reshape(3)
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def matrix(self) -> np.ndarray:
        """4x4 similarity ``[[s R, t], [0, 1]]`` acting on positions."""
        M = np.eye(4)
        M[:3, :3] = self.scale * self.R
        M[:3, 3] = self.t
        return M

    def apply(self, T: np.ndarray) -> np.ndarray:
        """Aligned poses (N,4,4): positions ``s R p + t``, rotations ``R R_i``."""
        T = np.asarray(T, dtype=np.float64)
        out = np.empty_like(T)
        out[..., :3, :3] = self.R @ T[..., :3, :3]
        out[..., :3, 3] = self.scale * (T[..., :3, 3] @ self.R.T) + self.t
        out[..., 3, :] = (0.0, 0.0, 0.0, 1.0)
        return out

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "scale": self.scale,
            "n_used": self.n_used,
        }


def fit_alignment(
    p_est: np.ndarray, p_ref: np.ndarray, method: str = "se3", n: int | None = None
) -> Alignment:
    """Fit ``method`` on the first ``n`` position pairs (all if None)."""
    if method not in ALIGNMENTS:
        raise TrajectoryError(f"unknown alignment {method!r}; use one of {ALIGNMENTS}",
                              field="align")
    p_est = _points(p_est, "p_est")
    p_ref = _points(p_ref, "p_ref")
    if n is not None:
        if n < 1:
            raise TrajectoryError(f"n_align must be >= 1, got {n}", field="n_align")
        p_est, p_ref = p_est[:n], p_ref[:n]
    used = int(p_est.shape[0])
    if method == "none":
        return Alignment("none", np.eye(3), np.zeros(3), 1.0, 0)
    if method == "posyaw":
        R, t, s = yaw_alignment(p_est, p_ref)
    else:
        R, t, s = umeyama(p_est, p_ref, with_scale=method == "sim3")
    return Alignment(method, R, t, s, used)
