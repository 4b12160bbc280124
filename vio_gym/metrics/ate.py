"""Absolute trajectory error (evo's APE) in translation and rotation.

For associated pairs (reference pose Q_i = T_W_G, estimate P_i) after alignment A
(``x -> s R x + t``, see :mod:`vio_gym.metrics.alignment`):

    e_trans_i = || (s R p_est_i + t) - p_ref_i ||            (m)
    e_rot_i   = angle( (R R_est_i)^T R_ref_i )               (deg; angle of est^-1 ref)

and the statistics of :class:`~vio_gym.metrics.statistics.ErrorStats`. With ``T_B_G``
the estimated body poses T_W_B are first turned into ground-truth-frame poses
``T_W_B @ T_B_G``, so both trajectories describe the same frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.errors import TrajectoryError
from vio_gym.geometry import rotation_angle
from vio_gym.metrics.alignment import Alignment, fit_alignment
from vio_gym.metrics.association import DEFAULT_MAX_GAP, associate, interpolation_pairs
from vio_gym.metrics.statistics import ErrorStats
from vio_gym.trajectory import Trajectory


@dataclass(frozen=True)
class PosePairs:
    """Associated poses: ``ref[k]`` (reference) and ``est[k]`` (estimate, in the G frame).

    ``t`` are the reference times of the pairs; ``i_est`` indexes the estimate;
    ``i_ref`` indexes the reference (-1 where the reference was interpolated).
    """

    t: np.ndarray
    ref: np.ndarray
    est: np.ndarray
    i_ref: np.ndarray
    i_est: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


def _readonly(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


def pair_poses(
    gt: Trajectory,
    est: Trajectory,
    *,
    max_diff: float = 0.01,
    offset: float = 0.0,
    T_B_G: np.ndarray | None = None,
    interpolate: bool = False,
    max_gap: float = DEFAULT_MAX_GAP,
) -> PosePairs:
    """Associate ``gt`` and ``est`` (see :func:`associate`); raise if nothing pairs.

    With ``interpolate`` the reference is interpolated (linear position, slerp rotation)
    at every estimate stamp inside its span whose bracketing reference stamps are at most
    ``max_gap`` s apart; ``max_diff`` is then not used.
    """
    if T_B_G is not None:
        est = est.transform(right=np.asarray(T_B_G, dtype=np.float64))
    if interpolate:
        i_est, tq = interpolation_pairs(gt.t, est.t, max_gap=max_gap, offset=offset)
        if i_est.size == 0:
            raise TrajectoryError(_no_overlap(gt, est, f"interpolation (max_gap {max_gap} s)", offset))
        ref_T = gt.interpolate(tq).T.copy()
        i_ref = np.full(i_est.shape, -1, dtype=np.int64)
        t = tq
    else:
        i_ref, i_est = associate(gt.t, est.t, max_diff=max_diff, offset=offset)
        if i_ref.size == 0:
            raise TrajectoryError(_no_overlap(gt, est, f"max_diff {max_diff} s", offset))
        ref_T = gt.T[i_ref]
        t = gt.t[i_ref]
    est_T = est.T[i_est]
    _readonly(t, ref_T, est_T, i_ref, i_est)
    return PosePairs(t=t, ref=ref_T, est=est_T, i_ref=i_ref, i_est=i_est)


def _no_overlap(gt: Trajectory, est: Trajectory, how: str, offset: float = 0.0) -> str:
    def span(tr: Trajectory, shift: float = 0.0) -> str:
        return f"[{tr.t[0] + shift:.6f}, {tr.t[-1] + shift:.6f}] s" if len(tr) else "empty"

    shifted = f" (with offset {offset:+g} s)" if offset else ""
    return (f"no estimate pose matches the ground truth in time ({how}); ground truth "
            f"spans {span(gt)}, estimate{shifted} {span(est, offset)}{_why(gt, est, offset)}")


def _why(gt: Trajectory, est: Trajectory, offset: float) -> str:
    """Why two trajectories did not pair, when the stamps tell."""
    if not len(gt) or not len(est):
        return ""
    e0, e1 = est.t[0] + offset, est.t[-1] + offset
    a, b = float(np.max(np.abs(gt.t))), float(np.max(np.abs(est.t + offset)))
    if a > 0 and b > 0 and max(a / b, b / a) > 1e5:
        return ("; the stamps differ by a factor of about 1e9: one side looks like nanoseconds "
                "read as seconds (check its time unit: --time-unit / time_unit=)")
    if e1 < gt.t[0]:
        return f"; the estimate ends {gt.t[0] - e1:.3f} s before the ground truth begins (another clock? --offset)"
    if e0 > gt.t[-1]:
        return f"; the estimate begins {e0 - gt.t[-1]:.3f} s after the ground truth ends (another clock? --offset)"
    return ("; the spans overlap but no stamps are close enough: the ground truth is sampled at "
            "other instants (interpolate it: --interpolate / interpolate=True)")


def rotation_errors_deg(R_est: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """Angles (deg) of ``R_est_i^T R_ref_i`` for stacks of rotation matrices."""
    E = np.swapaxes(R_est, -1, -2) @ R_ref
    if E.shape[0] == 0:
        return np.zeros(0)
    return np.rad2deg(rotation_angle(E))


@dataclass(frozen=True, eq=False)
class AteResult:
    """ATE of one estimate against ground truth.

    Attributes:
        trans: translation error statistics (m).
        rot: rotation error statistics (deg).
        n_pairs: number of associated pose pairs.
        alignment: the alignment applied to the estimate.
        t: (n_pairs,) reference times of the pairs (s).
        errors: (n_pairs,) translation errors (m).
        rot_errors: (n_pairs,) rotation errors (deg).
        p_ref, p_est: (n_pairs,3) reference and aligned estimate positions (m).
    """

    trans: ErrorStats
    rot: ErrorStats
    n_pairs: int
    alignment: Alignment
    t: np.ndarray
    errors: np.ndarray
    rot_errors: np.ndarray
    p_ref: np.ndarray
    p_est: np.ndarray

    @property
    def rmse(self) -> float:
        """Translation RMSE (m), the paper's headline number."""
        return self.trans.rmse

    def to_dict(self, arrays: bool = False) -> dict:
        """Statistics, pair count and alignment; per-pair arrays too if ``arrays``."""
        return result_dict(self, arrays)


def result_dict(res, arrays: bool, **extra) -> dict:
    """The JSON form of an ATE or RPE result: statistics, pairs, ``extra``, alignment."""
    d = {"trans": res.trans.to_dict(), "rot": res.rot.to_dict(), "n_pairs": res.n_pairs,
         **extra, "alignment": res.alignment.to_dict()}
    if arrays:
        d.update(t=res.t.tolist(), errors=res.errors.tolist(), rot_errors=res.rot_errors.tolist())
    return d


def ate_of_pairs(pairs: PosePairs, *, align: str = "se3", n_align: int | None = None) -> AteResult:
    """ATE of already associated pairs (see :func:`ate`)."""
    alignment = fit_alignment(pairs.est[:, :3, 3], pairs.ref[:, :3, 3], align, n_align)
    est_al = alignment.apply(pairs.est)
    p_ref = pairs.ref[:, :3, 3].copy()
    p_est = est_al[:, :3, 3].copy()
    errors = np.linalg.norm(p_est - p_ref, axis=1)
    rot_errors = rotation_errors_deg(est_al[:, :3, :3], pairs.ref[:, :3, :3])
    t = np.array(pairs.t)
    _readonly(t, errors, rot_errors, p_ref, p_est)
    return AteResult(
        trans=ErrorStats.of(errors),
        rot=ErrorStats.of(rot_errors),
        n_pairs=len(pairs),
        alignment=alignment,
        t=t,
        errors=errors,
        rot_errors=rot_errors,
        p_ref=p_ref,
        p_est=p_est,
    )


def path_percent(result: AteResult, gt: Trajectory) -> tuple[float, float]:
    """``(100 * rmse / L, L)``: the ATE RMSE as a percentage of the path it was measured on.

    ``L`` is the ground truth's path length (m) between the first and the last associated
    pair, the span the ATE covers (for a run that failed, up to its last tracked pose);
    the percentage is NaN when the truth did not move there (``L = 0``).
    """
    if len(gt) < 2 or result.n_pairs == 0:
        return float("nan"), 0.0
    cd = gt.cumulative_distance()
    L0, L1 = np.interp([float(result.t[0]), float(result.t[-1])], gt.t, cd)
    length = float(L1 - L0)
    return (100.0 * result.trans.rmse / length if length > 0.0 else float("nan")), length


def ate(
    gt: Trajectory,
    est: Trajectory,
    *,
    align: str = "se3",
    max_diff: float = 0.01,
    offset: float = 0.0,
    n_align: int | None = None,
    T_B_G: np.ndarray | None = None,
    interpolate: bool = False,
    max_gap: float = DEFAULT_MAX_GAP,
) -> AteResult:
    """Absolute trajectory error of ``est`` (body poses T_W_B) against ``gt`` (T_W_G).

    Steps: (1) with ``T_B_G``, compare ``T_W_B @ T_B_G``; (2) associate by nearest stamp
    within ``max_diff`` s (estimate clock shifted by ``offset``), or interpolate the
    reference (``interpolate=True``); (3) fit ``align`` (``se3`` | ``sim3`` | ``posyaw`` |
    ``none``) on the first ``n_align`` pairs (all if None) and apply it to every estimate
    pose; (4) translation and rotation errors of every pair. Equal to
    ``evo_ape tum gt est -a [-s] [-n N]`` for ``se3``/``sim3``.

    Raises:
        TrajectoryError: no pair within ``max_diff`` (no time overlap), or a degenerate
            alignment.
    """
    pairs = pair_poses(gt, est, max_diff=max_diff, offset=offset, T_B_G=T_B_G,
                       interpolate=interpolate, max_gap=max_gap)
    return ate_of_pairs(pairs, align=align, n_align=n_align)
