"""Failure-aware metrics: coverage, drift-penalised RMSE, relative RMSE, thresholds.

The paper (Sec. IV) reports, besides the SE(3)-aligned ATE RMSE, the coverage ratio
C = d_track / d_total, an RMSE in which "a constant drift penalty of 0.025 m/s is
integrated for truncated segments", the RMSE relative to the unperturbed run, and failure
thresholds. It leaves the details open; the definitions used here are exact and are also
written in ``docs/metrics.md``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vio_gym.errors import TrajectoryError
from vio_gym.metrics.alignment import DegenerateAlignment
from vio_gym.metrics.ate import ate, pair_poses
from vio_gym.trajectory import Trajectory

#: Drift penalty of the paper (m/s).
PAPER_DRIFT_RATE = 0.025


def coverage_ratio(
    gt: Trajectory,
    failure_time: float | None,
    t_start: float | None = None,
    t_end: float | None = None,
) -> float:
    """Coverage C = d_track / d_total on the ground-truth path.

    With L(tau) the ground-truth path length from its first pose to time tau (linear
    interpolation between poses), t0 = ``t_start`` (default: first GT stamp) and
    t1 = ``t_end`` (default: last GT stamp):

        d_total = L(t1) - L(t0),   d_track = L(clip(t_f, t0, t1)) - L(t0),   C = d_track / d_total.

    ``failure_time`` None (the run never failed) gives 1.0. If the ground truth does not
    move (d_total = 0) the time fraction (clip(t_f) - t0) / (t1 - t0) is returned instead.
    """
    if len(gt) < 2:
        raise TrajectoryError("coverage needs a ground truth with at least two poses")
    if failure_time is None:
        return 1.0
    t0 = float(gt.t[0]) if t_start is None else float(t_start)
    t1 = float(gt.t[-1]) if t_end is None else float(t_end)
    if not t1 > t0:
        raise TrajectoryError(f"mission interval [{t0}, {t1}] is empty", field="t_start")
    tf = min(max(float(failure_time), t0), t1)
    cd = gt.cumulative_distance()
    L0, Lf, L1 = np.interp([t0, tf, t1], gt.t, cd)
    if L1 - L0 <= 0.0:
        return (tf - t0) / (t1 - t0)
    return float((Lf - L0) / (L1 - L0))


@dataclass(frozen=True, eq=False)
class PenalisedResult:
    """Errors behind a drift-penalised RMSE.

    Attributes:
        rmse: sqrt(mean(errors^2)) over all samples (m).
        t, errors: (N,) sample times (s) and errors (m): tracked part first, then penalty.
        n_tracked: samples from the aligned estimate (times <= failure time).
        n_penalised: samples after the failure time.
        failure_time: t_f (None if the run did not fail before ``t_end``).
        error_at_failure: e_f, the error the penalty starts from (m).
        penalty_start: the time the penalty grows from: t_f, or the mission start
            ``t_start`` when nothing was tracked (None without a failure).
    """

    rmse: float
    t: np.ndarray
    errors: np.ndarray
    n_tracked: int
    n_penalised: int
    failure_time: float | None
    error_at_failure: float
    penalty_start: float | None = None

    def to_dict(self) -> dict:
        return {
            "rmse": self.rmse,
            "n_tracked": self.n_tracked,
            "n_penalised": self.n_penalised,
            "failure_time": self.failure_time,
            "error_at_failure": self.error_at_failure,
            "penalty_start": self.penalty_start,
        }


def penalised_errors(
    gt: Trajectory,
    est: Trajectory,
    failure_time: float | None,
    *,
    rate: float = PAPER_DRIFT_RATE,
    t_start: float | None = None,
    t_end: float | None = None,
    times: np.ndarray | None = None,
    **ate_kw,
) -> PenalisedResult:
    """Errors of the mission with a drift penalty after failure (see :func:`penalised_rmse`)."""
    if rate < 0 or not np.isfinite(rate):
        raise TrajectoryError(f"drift rate must be finite and >= 0, got {rate}", field="rate")
    t1 = float(gt.t[-1]) if t_end is None else float(t_end)
    if failure_time is None or (failure_time >= t1 and len(est.slice(None, t1))):
        res = ate(gt, est.slice(None, t1), **ate_kw)
        err = np.array(res.errors)
        return PenalisedResult(res.trans.rmse, np.array(res.t), err, err.size, 0, None, 0.0)
    # (a failure at the very end with nothing tracked -- the data ended before the first
    # valid pose -- is penalised over the whole mission below)
    tf = min(float(failure_time), t1)
    head = est.slice(None, tf)
    head_t = np.zeros(0)
    head_e = np.zeros(0)
    e_f = 0.0
    if len(head):
        try:
            res = ate(gt, head, **ate_kw)
        except DegenerateAlignment:
            res = None  # too little tracked motion to align: counts as never tracked
        except TrajectoryError:
            # no tracked pose meets the ground truth; fine if later poses do (the estimate
            # started before the GT), an error if none ever does (wrong time base)
            ate_kw_pairs = {k: v for k, v in ate_kw.items() if k not in ("align", "n_align")}
            pair_poses(gt, est, **ate_kw_pairs)
            res = None
        if res is not None:
            head_t, head_e = np.array(res.t), np.array(res.errors)
            e_f = float(head_e[-1])
    elif len(est):
        # nothing before the failure, poses after it: they must meet the truth somewhere,
        # or the estimate is in another clock (an error, not a penalty)
        pair_poses(gt, est, **{k: v for k, v in ate_kw.items() if k not in ("align", "n_align")})
    sample_t = gt.t if times is None else np.asarray(times, dtype=np.float64).reshape(-1)
    if head_e.size:
        start = tf
        tail_t = sample_t[(sample_t > tf) & (sample_t <= t1)]
    else:
        # nothing tracked: the whole mission is unaccounted for, so the penalty grows from
        # its start (a run that never initialises cannot hide its init timeout)
        start = float(sample_t[0]) if t_start is None else min(float(t_start), tf)
        tail_t = sample_t[(sample_t >= start) & (sample_t <= t1)]
    tail_e = e_f + rate * (tail_t - start)
    t = np.concatenate([head_t, tail_t])
    e = np.concatenate([head_e, tail_e])
    rmse = float(np.sqrt(np.mean(e * e))) if e.size else float("nan")
    t.setflags(write=False)
    e.setflags(write=False)
    return PenalisedResult(rmse, t, e, head_e.size, tail_e.size, tf, e_f, start)


def penalised_rmse(
    gt: Trajectory,
    est: Trajectory,
    failure_time: float | None,
    *,
    rate: float = PAPER_DRIFT_RATE,
    t_start: float | None = None,
    t_end: float | None = None,
    times: np.ndarray | None = None,
    **ate_kw,
) -> float:
    """RMSE over the whole mission, the error after failure growing at ``rate`` m/s.

    Let t_f be ``failure_time``, t0 = ``t_start`` (default: the first sample time) and
    t1 = ``t_end`` (default: the last GT stamp).

    1. Tracked part: the estimate poses with t <= t_f are evaluated by :func:`ate`
       (``ate_kw``: ``align``, ``max_diff``, ``T_B_G``, ...; the alignment is fitted on
       these poses only, so nothing output after the failure counts). Their translation
       errors e_k are samples.
    2. e_f = the error of the last associated pose with t <= t_f.
    3. Penalty part: at each sample time tau with t_f < tau <= t1 — the GT stamps, or
       ``times`` (e.g. the frame stamps) if given —  e(tau) = e_f + rate * (tau - t_f).
       If no pose was tracked (or too few to align), nothing of the mission was measured:
       e_f = 0 and the penalty grows from the mission start, e(tau) = rate * (tau - t0)
       for t0 <= tau <= t1, so a run that never initialises scores worse than any run
       whose error stayed below that drift line.
    4. RMSE = sqrt( (sum_k e_k^2 + sum_tau e(tau)^2) / (n_tracked + n_penalised) ).

    Without a failure before t1 this is the plain ATE RMSE of the poses up to t1. Pass
    ``times=sequence.frame_times`` when the ground truth is denser than the estimate, so
    both parts are sampled at the same rate.
    """
    return penalised_errors(gt, est, failure_time, rate=rate, t_start=t_start, t_end=t_end,
                            times=times, **ate_kw).rmse


#: A final trajectory whose span covers less than this fraction of the mission's true path
#: is *partial* (e.g. the last map of a system that lost and re-initialised).
FULL_SPAN = 0.9


@dataclass(frozen=True)
class Span:
    """The part of a mission a (final) trajectory covers, and its ATE with that span.

    Attributes:
        t_first, t_last: first and last time (s) of the trajectory's poses paired with
            the ground truth inside the mission.
        poses: poses paired with the ground truth inside the mission.
        pose_fraction: ``poses`` / frames of the mission (capped at 1).
        coverage: the true path length between ``t_first`` and ``t_last`` over that of
            the mission (:func:`coverage_ratio` of the span).
        partial: ``coverage < FULL_SPAN``.
        rmse: the ATE RMSE over the span (m).
        penalised_rmse: the RMSE over the whole mission, the uncovered parts charged at
            the drift rate from the span's ends: at a sample time tau before ``t_first``,
            e_first + rate (t_first - tau); after ``t_last``, e_last + rate (tau - t_last)
            (m; equals ``rmse`` sampled at the mission times when the span is the mission).
    """

    t_first: float
    t_last: float
    poses: int
    pose_fraction: float
    coverage: float
    partial: bool
    rmse: float
    penalised_rmse: float

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def trajectory_span(
    gt: Trajectory,
    est: Trajectory,
    *,
    t_start: float,
    t_end: float,
    times: np.ndarray,
    rate: float = PAPER_DRIFT_RATE,
    **ate_kw,
) -> Span:
    """The span of ``est`` in the mission [t_start, t_end] and its penalised ATE (see :class:`Span`).

    ``times`` are the mission's sample times (the frame stamps). Raises
    :class:`TrajectoryError` if no pose of ``est`` meets the ground truth in the mission.
    """
    if rate < 0 or not np.isfinite(rate):
        raise TrajectoryError(f"drift rate must be finite and >= 0, got {rate}", field="rate")
    inside = est.slice(t_start - 1e-9, t_end + 1e-9)
    if not len(inside):
        raise TrajectoryError(f"no pose in the mission [{t_start:g}, {t_end:g}] s", field="final")
    res = ate(gt, inside, **ate_kw)
    t = np.asarray(res.t, dtype=np.float64)
    e = np.asarray(res.errors, dtype=np.float64)
    t_first, t_last = float(t[0]), float(t[-1])
    sample = np.asarray(times, dtype=np.float64).reshape(-1)
    sample = sample[(sample >= t_start - 1e-9) & (sample <= t_end + 1e-9)]
    before = sample[sample < t_first]
    after = sample[sample > t_last]
    head = float(e[0]) + rate * (t_first - before)
    tail = float(e[-1]) + rate * (after - t_last)
    all_e = np.concatenate([head, e, tail])
    covered = (coverage_ratio(gt, t_last, t_start=t_start, t_end=t_end)
               - coverage_ratio(gt, t_first, t_start=t_start, t_end=t_end))
    covered = float(min(max(covered, 0.0), 1.0))
    n = int(e.size)
    frac = min(1.0, n / sample.size) if sample.size else 1.0
    return Span(t_first, t_last, n, float(frac), covered, covered < FULL_SPAN,
                float(res.trans.rmse), float(np.sqrt(np.mean(all_e * all_e))))


def relative_rmse(rmse: float, baseline_rmse: float) -> float:
    """RMSE / baseline RMSE (the unperturbed run of the same sequence, estimator, seed).

    0/0 = 1.0 (both perfect); x/0 = inf for x > 0; NaN in, NaN out.
    """
    rmse, base = float(rmse), float(baseline_rmse)
    if np.isnan(rmse) or np.isnan(base):
        return float("nan")
    if base == 0.0:
        return 1.0 if rmse == 0.0 else float("inf")
    return rmse / base


@dataclass(frozen=True)
class Threshold:
    """Failure threshold of a level curve around a nominal value.

    Walking from ``nominal`` outwards on each side, ``lower``/``upper`` is the first level
    whose run fails (None if none fails on that side) and ``lower_bracket`` /
    ``upper_bracket`` is ``(last passing level, first failing level)`` (either may be None:
    no passing level between nominal and the failure, or no failure). If the nominal run
    fails, ``nominal_failed`` is True and both thresholds equal the nominal level.
    """

    nominal: float
    lower: float | None
    upper: float | None
    lower_bracket: tuple[float | None, float | None]
    upper_bracket: tuple[float | None, float | None]
    nominal_failed: bool = False

    @property
    def nearest(self) -> float | None:
        """The failing level closest to nominal (ties: the upper one); None if none fails."""
        cands = [v for v in (self.upper, self.lower) if v is not None]
        if not cands:
            return None
        return min(cands, key=lambda v: abs(v - self.nominal))

    def to_dict(self) -> dict:
        return {
            "nominal": self.nominal,
            "lower": self.lower,
            "upper": self.upper,
            "lower_bracket": list(self.lower_bracket),
            "upper_bracket": list(self.upper_bracket),
            "nominal_failed": self.nominal_failed,
            "nearest": self.nearest,
        }


def _level_failures(levels, failed, relative_rmse, factor, aggregate):
    levels = np.asarray(levels, dtype=np.float64).reshape(-1)
    bad = np.asarray(failed, dtype=bool).reshape(-1)
    if bad.shape != levels.shape:
        raise TrajectoryError(f"{levels.size} levels but {bad.size} failure flags",
                              field="failed")
    if not np.all(np.isfinite(levels)):
        raise TrajectoryError("levels must be finite", field="levels")
    if (relative_rmse is None) != (factor is None):
        raise TrajectoryError("relative_rmse and factor go together", field="factor")
    if relative_rmse is not None:
        rel = np.asarray(relative_rmse, dtype=np.float64).reshape(-1)
        if rel.shape != levels.shape:
            raise TrajectoryError(f"{levels.size} levels but {rel.size} relative RMSEs",
                                  field="relative_rmse")
        with np.errstate(invalid="ignore"):
            bad = bad | (rel > float(factor))
    uniq, inv = np.unique(levels, return_inverse=True)
    n_bad = np.bincount(inv, weights=bad.astype(float), minlength=uniq.size)
    n_all = np.bincount(inv, minlength=uniq.size)
    if aggregate == "any":
        level_bad = n_bad > 0
    elif aggregate == "all":
        level_bad = n_bad == n_all
    elif aggregate == "majority":
        level_bad = 2 * n_bad > n_all
    else:
        raise TrajectoryError(f"aggregate must be any, all or majority, not {aggregate!r}",
                              field="aggregate")
    return uniq, level_bad


def failure_threshold(
    levels,
    failed,
    nominal: float,
    *,
    relative_rmse=None,
    factor: float | None = None,
    aggregate: str = "any",
) -> Threshold:
    """Failure threshold of one parameter's level curve.

    A run fails if ``failed`` (by the failure rule) or, when given, its relative RMSE
    exceeds ``factor``. Runs at the same level (seeds) are combined by ``aggregate``:
    the level fails if ``any`` (default), ``all`` or a strict ``majority`` of them fail.
    On each side of ``nominal`` (levels < nominal, levels > nominal), walking outwards,
    the threshold is the first failing level and the bracket is
    ``(last passing level, first failing level)``; see :class:`Threshold`.
    """
    uniq, level_bad = _level_failures(levels, failed, relative_rmse, factor, aggregate)
    nominal = float(nominal)
    at_nominal = uniq == nominal
    if np.any(level_bad[at_nominal]):
        return Threshold(nominal, nominal, nominal, (None, nominal), (None, nominal), True)
    passing0 = nominal if np.any(at_nominal) else None

    def side(order: np.ndarray) -> tuple[float | None, tuple[float | None, float | None]]:
        last_pass = passing0
        if order.size == 0:
            return None, (last_pass, None)
        bad = level_bad[order]
        if not np.any(bad):
            return None, (float(uniq[order[-1]]), None)
        k = int(np.argmax(bad))
        if k > 0:
            last_pass = float(uniq[order[k - 1]])
        first_fail = float(uniq[order[k]])
        return first_fail, (last_pass, first_fail)

    above = np.flatnonzero(uniq > nominal)              # increasing: outwards
    below = np.flatnonzero(uniq < nominal)[::-1]        # decreasing: outwards
    upper, upper_br = side(above)
    lower, lower_br = side(below)
    return Threshold(nominal, lower, upper, lower_br, upper_br, False)
