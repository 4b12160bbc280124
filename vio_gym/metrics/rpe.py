"""Relative pose error (evo's RPE) over frame, distance or time windows.

For a window (i, j) of associated, aligned pairs with reference poses Q and estimate
poses P:

    E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j),   e_trans = || trans(E) || (m),   e_rot = angle(rot(E)) (deg).

Windows (``delta`` in ``delta_unit``), chosen on the aligned estimate's poses (or the
reference's with ``pairs_from_reference``), as evo does:

- ``frames``: consecutive: i = 0, delta, 2 delta, ... and j the next one; all pairs:
  (i, i + delta) for every i.
- ``m`` (path length, evo's ``-u m``): consecutive: from i, the path is summed step by
  step; j is the first pose where the sum reaches ``delta``; the next window starts at j.
  All pairs: for every i, j > i minimising | d_j - d_i - delta | (d: accumulated path),
  kept if that is at most ``rel_tol * delta``.
- ``s`` (time; not in evo, same rules on timestamps): consecutive: j is the first pose
  with t_j - t_i >= delta; all pairs: t_j - t_i nearest delta, within ``rel_tol * delta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.errors import TrajectoryError
from vio_gym.geometry import inv_T
from vio_gym.metrics.alignment import Alignment, fit_alignment
from vio_gym.metrics.association import DEFAULT_MAX_GAP
from vio_gym.metrics.ate import pair_poses, result_dict, rotation_errors_deg
from vio_gym.metrics.statistics import ErrorStats
from vio_gym.trajectory import Trajectory

DELTA_UNITS = ("frames", "m", "s")


def _first_reaching(values: np.ndarray, start: int, delta: float, guess: int) -> int:
    """Smallest k > start with sum(values[start:k]) >= delta, summed left to right from 0.

    ``guess`` comes from a global cumulative sum; the local left-to-right sum (what a loop
    adding one step at a time computes) decides, so rounding matches a sequential sum.
    Returns -1 if the sum never reaches ``delta``.
    """
    n = values.size
    stop = min(n, max(guess + 2, start + 1))
    while True:
        local = np.cumsum(values[start:stop])
        hit = np.flatnonzero(local >= delta)
        if hit.size:
            return start + int(hit[0]) + 1
        if stop >= n:
            return -1
        stop = min(n, start + 2 * (stop - start) + 16)


def _consecutive_by_sum(steps: np.ndarray, delta: float) -> np.ndarray:
    """Windows (i, j) where the steps summed from i first reach ``delta`` at pose j."""
    cum = np.concatenate([[0.0], np.cumsum(steps)])
    ids = [0]
    i = 0
    while True:
        guess = int(np.searchsorted(cum, cum[i] + delta, side="left"))
        j = _first_reaching(steps, i, delta, guess)
        if j < 0:
            break
        ids.append(j)
        i = j
    ids_a = np.asarray(ids, dtype=np.int64)
    return np.stack([ids_a[:-1], ids_a[1:]], axis=1)


def _all_pairs_nearest(d: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """For each i: j > i with |(d_j - d_i) - delta| minimal (first such j), within ``tol``."""
    n = d.size
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    i = np.arange(n - 1)
    target = d[i] + delta
    hi = np.searchsorted(d, target, side="right")            # first d > target
    lo = hi - 1                                               # last d <= target
    lo_first = np.searchsorted(d, d[np.maximum(lo, 0)], side="left")  # start of its plateau
    cand_lo = np.maximum(lo_first, i + 1)
    cand_hi = np.maximum(np.searchsorted(d, d[np.minimum(hi, n - 1)], side="left"), i + 1)
    cand_hi = np.minimum(cand_hi, n - 1)
    cand_lo = np.minimum(cand_lo, n - 1)
    err_lo = np.abs((d[cand_lo] - d[i]) - delta)
    err_hi = np.abs((d[cand_hi] - d[i]) - delta)
    take_hi = (err_hi < err_lo) | ((err_hi == err_lo) & (cand_hi < cand_lo))
    j = np.where(take_hi, cand_hi, cand_lo)
    err = np.where(take_hi, err_hi, err_lo)
    keep = err <= tol
    return np.stack([i[keep], j[keep]], axis=1).astype(np.int64)


def window_pairs(T: np.ndarray, t: np.ndarray, delta: float, delta_unit: str = "m", *,
                 all_pairs: bool = False, rel_tol: float = 0.1) -> np.ndarray:
    """(K,2) index pairs (i, j) of the RPE windows on poses ``T`` at times ``t``."""
    n = T.shape[0]
    if delta_unit not in DELTA_UNITS:
        raise TrajectoryError(f"delta_unit must be one of {DELTA_UNITS}, not {delta_unit!r}",
                              field="delta_unit")
    if not delta > 0:
        raise TrajectoryError(f"delta must be > 0, got {delta}", field="delta")
    if delta_unit == "frames":
        if float(delta) != int(delta):
            raise TrajectoryError(f"delta in frames must be an integer, got {delta}",
                                  field="delta")
        k = int(delta)
        if all_pairs:
            i = np.arange(max(n - k, 0))
            return np.stack([i, i + k], axis=1)
        ids = np.arange(0, n, k)
        return np.stack([ids[:-1], ids[1:]], axis=1)
    if delta_unit == "m":
        p = T[:, :3, 3]
        if all_pairs:
            d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(p[:-1] - p[1:], axis=1))])
            return _all_pairs_nearest(d, delta, delta * rel_tol)
        steps = np.linalg.norm(p[1:] - p[:-1], axis=1)
        return _consecutive_by_sum(steps, delta) if n > 1 else np.zeros((0, 2), np.int64)
    # seconds
    t = np.asarray(t, dtype=np.float64)
    if all_pairs:
        return _all_pairs_nearest(t, delta, delta * rel_tol)
    ids = [0]
    while True:
        j = int(np.searchsorted(t, t[ids[-1]] + delta, side="left"))
        if j >= n:
            break
        ids.append(j)
    ids_a = np.asarray(ids, dtype=np.int64)
    return np.stack([ids_a[:-1], ids_a[1:]], axis=1)


@dataclass(frozen=True, eq=False)
class RpeResult:
    """RPE of one estimate.

    Attributes:
        trans: translation error statistics (m); rot: rotation error statistics (deg).
        n_pairs: number of windows; delta, delta_unit: the window.
        alignment: alignment applied to the estimate before windowing.
        windows: (n_pairs,2) indices (i, j) into the associated pose pairs.
        t: (n_pairs,) reference time of each window's end pose (s).
        errors, rot_errors: per-window errors (m, deg).
    """

    trans: ErrorStats
    rot: ErrorStats
    n_pairs: int
    delta: float
    delta_unit: str
    alignment: Alignment
    windows: np.ndarray
    t: np.ndarray
    errors: np.ndarray
    rot_errors: np.ndarray

    @property
    def rmse(self) -> float:
        return self.trans.rmse

    def to_dict(self, arrays: bool = False) -> dict:
        return result_dict(self, arrays, delta=self.delta, delta_unit=self.delta_unit)


def rpe(
    gt: Trajectory,
    est: Trajectory,
    *,
    delta: float = 1.0,
    delta_unit: str = "m",
    all_pairs: bool = False,
    rel_tol: float = 0.1,
    pairs_from_reference: bool = False,
    align: str = "none",
    max_diff: float = 0.01,
    offset: float = 0.0,
    n_align: int | None = None,
    T_B_G: np.ndarray | None = None,
    interpolate: bool = False,
    max_gap: float = DEFAULT_MAX_GAP,
) -> RpeResult:
    """Relative pose error of ``est`` (T_W_B) against ``gt`` (T_W_G).

    Association, ``T_B_G`` and alignment as in :func:`~vio_gym.metrics.ate`; windows and
    errors as in this module's docstring. Equal to ``evo_rpe tum gt est -d DELTA -u
    {f,m} [--all_pairs] [-a|-as]`` for ``frames`` and ``m``.

    Raises:
        TrajectoryError: no time overlap, or no window fits in the trajectory.
    """
    pairs = pair_poses(gt, est, max_diff=max_diff, offset=offset, T_B_G=T_B_G,
                       interpolate=interpolate, max_gap=max_gap)
    alignment = fit_alignment(pairs.est[:, :3, 3], pairs.ref[:, :3, 3], align, n_align)
    P = alignment.apply(pairs.est)
    Q = pairs.ref
    W = window_pairs(Q if pairs_from_reference else P, pairs.t, delta, delta_unit,
                     all_pairs=all_pairs, rel_tol=rel_tol)
    if W.shape[0] == 0:
        raise TrajectoryError(
            f"delta = {delta} {delta_unit} gives no window on {len(pairs)} poses; "
            "use a smaller delta or a larger tolerance", field="delta")
    i, j = W[:, 0], W[:, 1]
    Q_rel = inv_T(Q[i]) @ Q[j]
    P_rel = inv_T(P[i]) @ P[j]
    E = inv_T(Q_rel) @ P_rel
    errors = np.linalg.norm(E[:, :3, 3], axis=1)
    rot_errors = rotation_errors_deg(np.broadcast_to(np.eye(3), E[:, :3, :3].shape),
                                     E[:, :3, :3])
    t = np.array(pairs.t[j])
    for a in (W, t, errors, rot_errors):
        a.setflags(write=False)
    return RpeResult(
        trans=ErrorStats.of(errors), rot=ErrorStats.of(rot_errors), n_pairs=int(W.shape[0]),
        delta=float(delta), delta_unit=delta_unit, alignment=alignment, windows=W, t=t,
        errors=errors, rot_errors=rot_errors,
    )
