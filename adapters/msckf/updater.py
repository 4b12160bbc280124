"""MSCKF feature update: triangulate, linearise, project onto the left nullspace, gate, compress, update.

For a feature seen in clones ``i`` by cameras ``k`` (measurement ``z`` = undistorted
normalised coordinates, believed noise ``pixel_noise / fx_k``)::

    P_B = R_i^T (p_f - p_i),   P_C = R_CkB P_B + p_CkB,   z = pi(P_C) + n
    dz/dtheta_i = dpi R_CkB [P_B]x,   dz/dp_i = -dpi R_CkB R_i^T,   dz/dp_f = dpi R_CkB R_i^T

The Jacobians are evaluated at each clone's first estimate (FEJ, :mod:`.state`); the
residual at the current estimate. The stacked, whitened residual ``r = H_x dx + H_f dp_f + n`` is multiplied by the left
nullspace ``N`` of ``H_f`` (``N^T H_f = 0``), which removes the feature from the problem
(Mourikis & Roumeliotis 2007). Each feature passes a chi-square test of
``r_o^T (H_o P H_o^T + I)^-1 r_o`` against the 95 % quantile of its dimension (times
``chi2_multiplier``). The accepted rows are compressed by a thin QR when they outnumber
the state, and the update itself is ``filterpy.kalman.update`` on the error state
(prior ``dx = 0``; Joseph form).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import update
from scipy.stats import chi2
from vio_gym_adapters.msckf.state import CLONE_DIM, State
from vio_gym_adapters.msckf.triangulation import triangulate

from vio_gym.geometry import skew


@dataclass(frozen=True)
class FeatureTrack:
    """Observations of one feature: clone frames, camera index and measurement per row."""

    id: int
    frames: np.ndarray  # (m,) clone frame numbers
    cams: np.ndarray  # (m,) 0 = left, 1 = right
    z: np.ndarray  # (m,2)


@dataclass
class UpdateReport:
    """What one update did, for diagnostics."""

    n_features: int = 0
    n_triangulated: int = 0
    n_accepted: int = 0
    n_rows: int = 0
    info_rank: int = 0
    info_dim: int = 0
    jacobian_cond: float = float("nan")
    hessian_min_eig: float = float("nan")


class FeatureUpdater:
    """Updates a :class:`State` with MSCKF feature tracks.

    Args:
        T_C_B: per camera, the IMU-to-camera transform (inverse of the believed T_B_C).
        sigma: per camera, measurement noise in normalised units (pixel_noise / fx).
        fej: linearise at the clones' first estimates (:mod:`.state`).
    """

    def __init__(
        self,
        T_C_B: list[np.ndarray],
        sigma: list[float],
        *,
        chi2_multiplier: float = 1.0,
        max_reprojection_error: float = 3.0,
        min_depth: float = 0.2,
        max_depth: float = 60.0,
        iterations: int = 4,
        fej: bool = True,
    ) -> None:
        self.R_CB = np.array([T[:3, :3] for T in T_C_B])
        self.p_CB = np.array([T[:3, 3] for T in T_C_B])
        self.sigma = np.asarray(sigma, dtype=np.float64)
        self.chi2_multiplier = chi2_multiplier
        self.max_rms = max_reprojection_error * float(np.max(self.sigma))  # px -> normalised
        self.min_depth, self.max_depth, self.iterations = min_depth, max_depth, iterations
        self.fej = fej
        self._chi2 = chi2.ppf(0.95, np.arange(1, 500))

    def update(self, state: State, tracks: list[FeatureTrack]) -> UpdateReport:
        report = UpdateReport(n_features=len(tracks), info_dim=state.dim)
        if not tracks:
            return report
        index = {c.frame: i for i, c in enumerate(state.clones)}
        ci = np.concatenate([[index[f] for f in tr.frames] for tr in tracks]).astype(np.int64)
        cam = np.concatenate([tr.cams for tr in tracks]).astype(np.int64)
        z = np.concatenate([tr.z for tr in tracks])
        counts = np.array([len(tr.frames) for tr in tracks])
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        R_WB = np.array([c.R for c in state.clones])[ci]
        p_WB = np.array([c.p for c in state.clones])[ci]
        R_CB, p_CB = self.R_CB[cam], self.p_CB[cam]
        R_BW = np.swapaxes(R_WB, 1, 2)
        R_CW = R_CB @ R_BW
        t_CW = p_CB - np.einsum("kij,kj->ki", R_CW, p_WB)
        tri = triangulate(
            R_CW, t_CW, z, starts, iterations=self.iterations, min_depth=self.min_depth,
            max_depth=self.max_depth, max_rms=self.max_rms,
        )
        report.n_triangulated = int(tri.valid.sum())
        feat = np.repeat(np.arange(len(tracks)), counts)
        p_f = tri.p_W[feat]
        P_C = _in_camera(p_f, R_BW, p_WB, R_CB, p_CB)
        Z = P_C[:, 2]
        Zs = np.where(np.abs(Z) < 1e-6, 1e-6, Z)
        r = (z - P_C[:, :2] / Zs[:, None]) / self.sigma[cam][:, None]
        if self.fej:
            # Jacobians at the clones' first estimates (the residual stays at the current one)
            R_BW = np.swapaxes(np.array([c.R_fej for c in state.clones])[ci], 1, 2)
            p_WB = np.array([c.p_fej for c in state.clones])[ci]
            P_C = _in_camera(p_f, R_BW, p_WB, R_CB, p_CB)
            Zs = np.where(np.abs(P_C[:, 2]) < 1e-6, 1e-6, P_C[:, 2])
        P_B = np.einsum("kij,kj->ki", R_BW, p_f - p_WB)
        Jpi = np.zeros((len(z), 2, 3))
        Jpi[:, 0, 0] = 1.0 / Zs
        Jpi[:, 1, 1] = 1.0 / Zs
        Jpi[:, 0, 2] = -P_C[:, 0] / Zs**2
        Jpi[:, 1, 2] = -P_C[:, 1] / Zs**2
        Jpi /= self.sigma[cam][:, None, None]
        JR = Jpi @ R_CB  # d z / d P_B
        H_theta = JR @ skew(P_B)
        H_f = JR @ R_BW
        H_p = -H_f
        n = state.dim
        P = state.P
        # per observation: [dz/dtheta_i | dz/dp_i] and the first column of clone i
        H_obs = np.concatenate([H_theta, H_p], axis=2)  # (K,2,6)
        col0 = np.array([State.clone_slice(int(i)).start for i in range(len(state.clones))])[ci]
        rows_H: list[np.ndarray] = []
        rows_r: list[np.ndarray] = []
        valid = np.flatnonzero(tri.valid)
        # features with the same number of observations are projected together (stacked QR)
        for m in np.unique(counts[valid]):
            js = valid[counts[valid] == m]
            G = len(js)
            obs = starts[js][:, None] + np.arange(m)[None, :]  # (G,m)
            Hf = H_f[obs].reshape(G, 2 * m, 3)
            rj = r[obs].reshape(G, 2 * m)
            Hx = np.zeros((G, m, n, 2))
            gi = np.broadcast_to(np.arange(G)[:, None, None], (G, m, CLONE_DIM))
            qi = np.broadcast_to(np.arange(m)[None, :, None], (G, m, CLONE_DIM))
            cc = col0[obs][:, :, None] + np.arange(CLONE_DIM)[None, None, :]
            Hx[gi, qi, cc, :] = np.swapaxes(H_obs[obs], 2, 3)
            Hx = np.swapaxes(Hx, 2, 3).reshape(G, 2 * m, n)
            Q, _ = np.linalg.qr(Hf, mode="complete")
            N = Q[:, :, 3:]  # left nullspace of each H_f
            Ho = np.swapaxes(N, 1, 2) @ Hx
            ro = np.einsum("gji,gj->gi", N, rj)
            dof = 2 * m - 3
            S = Ho @ P @ np.swapaxes(Ho, 1, 2) + np.eye(dof)[None]
            gamma = np.einsum("gi,gi->g", ro, np.linalg.solve(S, ro[..., None])[..., 0])
            ok = gamma <= self.chi2_multiplier * self._chi2[min(dof, len(self._chi2)) - 1]
            rows_H.extend(Ho[ok])
            rows_r.extend(ro[ok])
        report.n_accepted = len(rows_H)
        if not rows_H:
            return report
        H = np.vstack(rows_H)
        res = np.concatenate(rows_r)
        report.n_rows = H.shape[0]
        if H.shape[0] > n:  # measurement compression (thin QR)
            Qc, Rc = np.linalg.qr(H)
            H, res = Rc, Qc.T @ res
        dx, state.P = update(np.zeros(n), state.P, res, np.eye(H.shape[0]), H)
        state.symmetrize()
        state.correct(dx)
        _diagnose(report, H, state.P)
        return report


def _in_camera(p_f, R_BW, p_WB, R_CB, p_CB) -> np.ndarray:
    """World points (K,3) in the observing cameras of clones ``(R_BW, p_WB)``."""
    P_B = np.einsum("kij,kj->ki", R_BW, p_f - p_WB)
    return np.einsum("kij,kj->ki", R_CB, P_B) + p_CB


def _diagnose(report: UpdateReport, H: np.ndarray, P_post: np.ndarray) -> None:
    """Rank of the data information H^T H; conditioning and smallest eigenvalue of the
    posterior information P^-1 (= prior information + H^T H), the filter's Hessian,
    over the error state without the newest clone."""
    s = np.linalg.svd(H, compute_uv=False)
    report.info_rank = int(np.sum(s > s[0] * 1e-8)) if s.size else 0
    # the newest clone is an exact copy of the IMU pose (P is singular by construction):
    # leave it out so the numbers describe the information, not the bookkeeping
    keep = np.r_[0 : P_post.shape[0] - CLONE_DIM]
    lam = np.linalg.eigvalsh(P_post[np.ix_(keep, keep)])
    lam_min, lam_max = float(lam[0]), float(lam[-1])
    report.hessian_min_eig = 1.0 / lam_max if lam_max > 0 else float("-inf")
    # the prior-whitened stacked Jacobian [P^-1/2; H] has cond = sqrt(cond(P_post^-1))
    report.jacobian_cond = float(np.sqrt(lam_max / lam_min)) if lam_min > 0 else float("inf")
