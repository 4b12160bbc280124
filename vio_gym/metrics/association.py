"""Time association of a reference (ground truth) and an estimated trajectory.

Nearest-stamp association with evo's semantics: the trajectory with fewer poses is
walked, and each of its poses is paired with the nearest-in-time pose of the other
(ties go to the earlier stamp) if the two stamps differ by at most ``max_diff`` seconds.
Unmatched poses are dropped. Like evo, a pose of the longer trajectory can serve twice
when the shorter one is locally denser; with strictly increasing stamps on both sides
and ``max_diff`` below half the sampling period the pairing is one-to-one.

For ground truth sampled at other instants (CERBERUS: LiDAR-timed), the reference can
instead be interpolated at the estimate's stamps (:func:`interpolation_pairs`).
"""

from __future__ import annotations

import numpy as np

from vio_gym.errors import TrajectoryError


def _stamps(t: np.ndarray, name: str) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size and not np.all(np.isfinite(t)):
        raise TrajectoryError("timestamps must be finite", field=name)
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise TrajectoryError("timestamps must increase strictly", field=name)
    return t


def _check_seconds(value: float, name: str, signed: bool = False) -> None:
    if not np.isfinite(value) or (not signed and value < 0):
        want = "a finite number" if signed else "a finite number >= 0"
        raise TrajectoryError(f"{name} must be {want}, got {value}", field=name)


def _nearest_within(
    short: np.ndarray, long: np.ndarray, max_diff: float
) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i_short, i_long) pairing each short stamp with its nearest long stamp."""
    n = long.size
    if short.size == 0 or n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    in_range = (short >= long[0] - max_diff) & (short <= long[-1] + max_diff)
    upper = np.minimum(np.searchsorted(long, short, side="right"), n - 1)
    diff_up = long[upper] - short
    diff_low = np.full(short.shape, np.inf)
    has_low = upper > 0
    diff_low[has_low] = short[has_low] - long[upper[has_low] - 1]
    take_up = (diff_up <= max_diff) & (diff_up < diff_low)
    take_low = ~take_up & (diff_low <= max_diff) & (diff_low <= diff_up)
    keep = in_range & (take_up | take_low)
    best = np.where(take_up, upper, upper - 1)
    return np.flatnonzero(keep).astype(np.int64), best[keep].astype(np.int64)


def associate(
    t_ref: np.ndarray,
    t_est: np.ndarray,
    max_diff: float = 0.01,
    offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Pair reference and estimate stamps by nearest time (evo's ``associate_trajectories``).

    The estimate's clock is ``t_est + offset``. The shorter stamp list is walked; each stamp
    ``s`` is paired with the stamp ``l`` of the longer list that minimises ``|l - s|``
    (ties: the earlier one) when ``|l - s| <= max_diff``.

    Args:
        t_ref: (N,) reference stamps (s), strictly increasing.
        t_est: (M,) estimate stamps (s), strictly increasing.
        max_diff: largest accepted time difference (s).
        offset: time offset added to the estimate's stamps (s).

    Returns:
        ``(i_ref, i_est)``: int64 index arrays of equal length, increasing in the shorter
        trajectory's index. Empty arrays if nothing matches.
    """
    t_ref = _stamps(t_ref, "t_ref")
    t_est = _stamps(t_est, "t_est")
    _check_seconds(max_diff, "max_diff")
    _check_seconds(offset, "offset", signed=True)
    if t_est.size > t_ref.size:
        i_ref, i_est = _nearest_within(t_ref, t_est + offset, max_diff)
    else:
        i_est, i_ref = _nearest_within(t_est, t_ref - offset, max_diff)
    return i_ref, i_est


def interpolation_pairs(
    t_ref: np.ndarray,
    t_est: np.ndarray,
    max_gap: float = 1.0,
    offset: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Estimate poses at which the reference can be interpolated, and the times to use.

    An estimate pose at ``s = t_est + offset`` is kept when ``s`` lies inside the reference
    span and the two reference stamps bracketing it are at most ``max_gap`` seconds apart
    (a reference stamp equal to ``s`` always qualifies), so ground truth is never bridged
    across a dropout.

    Returns:
        ``(i_est, t_query)``: indices into the estimate and the query times in the
        reference clock (``t_est[i_est] + offset``).
    """
    t_ref = _stamps(t_ref, "t_ref")
    t_est = _stamps(t_est, "t_est")
    _check_seconds(max_gap, "max_gap")
    _check_seconds(offset, "offset", signed=True)
    if t_ref.size < 2 or t_est.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    s = t_est + offset
    inside = (s >= t_ref[0]) & (s <= t_ref[-1])
    k = np.clip(np.searchsorted(t_ref, s, side="right"), 1, t_ref.size - 1)
    exact = (t_ref[k - 1] == s) | (t_ref[k] == s)
    gap_ok = (t_ref[k] - t_ref[k - 1]) <= max_gap
    keep = inside & (exact | gap_ok)
    i_est = np.flatnonzero(keep).astype(np.int64)
    return i_est, s[i_est]
