"""Time association of a reference (ground truth) and an estimated trajectory.

Nearest-stamp association with evo's semantics: the trajectory with fewer poses is
walked, and each of its poses is paired with the nearest-in-time pose of the other
(ties go to the earlier stamp) if the two stamps differ by at most ``max_diff`` seconds;
of a run of repeated stamps, a stamp below the run pairs with its first pose and one at
or above it with its last, as evo's binary search pairs them. Unmatched poses are dropped. Like evo, a pose of the longer
trajectory can serve twice when the shorter one is locally denser or repeats a stamp;
with strictly increasing stamps on both sides and ``max_diff`` below half the sampling
period the pairing is one-to-one.

For ground truth sampled at other instants (CERBERUS: LiDAR-timed, 10 Hz, off the camera
frames), the reference is instead interpolated at the estimate's stamps
(:func:`interpolation_pairs`), never across a gap longer than ``max_gap``.
:class:`GroundTruthAssociation` is the choice between the two that episode scoring makes
(and records): ``auto`` keeps nearest-stamp association where the ground truth has a
sample at every frame time (the synthetic tunnel, EuRoC) and interpolates otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vio_gym.errors import TrajectoryError

#: Longest ground-truth gap (s) interpolation bridges by default: ten LiDAR periods, well
#: below a legged robot's stride-scale motion changes; a longer dropout is not scored.
DEFAULT_MAX_GAP = 1.0
#: A frame "has" a ground-truth sample when one lies this close (s): whole-nanosecond
#: files and float rounding of 200 Hz / 20 Hz clocks, nothing a robot moves in.
SHARED_STAMP_TOLERANCE = 1e-6
ASSOCIATION_MODES = ("auto", "nearest", "interpolate")


def _stamps(t: np.ndarray, name: str) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size and not np.all(np.isfinite(t)):
        raise TrajectoryError("timestamps must be finite", field=name)
    if t.size > 1 and not np.all(np.diff(t) >= 0):
        raise TrajectoryError("timestamps must not decrease", field=name)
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
    # repeated stamps: 'upper' is the first pose of a run of equal stamps above ``short``,
    # 'upper - 1' the last pose of the run at or below it, exactly as evo's binary search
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
        t_ref: (N,) reference stamps (s), non-decreasing.
        t_est: (M,) estimate stamps (s), non-decreasing.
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
    max_gap: float = DEFAULT_MAX_GAP,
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
    t_ref = np.unique(_stamps(t_ref, "t_ref"))  # repeated stamps bracket nothing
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


def has_sample_at(t_ref: np.ndarray, times: np.ndarray, tol: float = SHARED_STAMP_TOLERANCE) -> np.ndarray:
    """(M,) bool: a reference stamp lies within ``tol`` s of each of ``times``."""
    t_ref = np.asarray(t_ref, dtype=np.float64).reshape(-1)
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if t_ref.size == 0:
        return np.zeros(times.shape, dtype=bool)
    k = np.clip(np.searchsorted(t_ref, times), 1, max(t_ref.size - 1, 1))
    near = np.minimum(np.abs(t_ref[k] - times), np.abs(t_ref[k - 1] - times))
    return near <= tol


@dataclass(frozen=True)
class GroundTruthAssociation:
    """How episode scores pair the ground truth with the estimate, and the bounds used.

    Args:
        mode: ``auto`` (default): nearest-stamp association if the ground truth has a
            sample (within :data:`SHARED_STAMP_TOLERANCE`) at every frame time inside its
            span, else interpolation; ``nearest``: always nearest stamp within
            ``max_diff`` (evo's rule; ground truth off the frames then pairs nothing);
            ``interpolate``: always interpolate.
        max_diff: largest stamp difference of a nearest-stamp pair (s).
        max_gap: interpolation never bridges ground-truth gaps longer than this (s).
    """

    mode: str = "auto"
    max_diff: float = 0.01
    max_gap: float = DEFAULT_MAX_GAP

    def __post_init__(self) -> None:
        if self.mode not in ASSOCIATION_MODES:
            raise TrajectoryError(f"must be one of {', '.join(ASSOCIATION_MODES)}, got {self.mode!r}",
                                  field="ground_truth.mode")
        for name in ("max_diff", "max_gap"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not np.isfinite(v) or v <= 0:
                raise TrajectoryError(f"must be a finite number of seconds > 0, got {v!r}",
                                      field=f"ground_truth.{name}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def from_any(cls, value: Any) -> GroundTruthAssociation:
        """From an instance, None (the default), a mode name or a mapping of the fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            return cls(mode=value)
        if isinstance(value, dict):
            unknown = sorted(set(value) - {"mode", "max_diff", "max_gap"})
            if unknown:
                raise TrajectoryError(f"unknown key(s) {unknown}; known: mode, max_diff, max_gap",
                                      field="ground_truth")
            return cls(**value)
        raise TrajectoryError(f"expected a mode or a mapping, got {value!r}", field="ground_truth")

    def interpolates(self, t_ref: np.ndarray, frame_times: np.ndarray) -> bool:
        """Whether scoring against ground truth stamped ``t_ref`` at ``frame_times`` interpolates."""
        if self.mode != "auto":
            return self.mode == "interpolate"
        t_ref = np.asarray(t_ref, dtype=np.float64).reshape(-1)
        ft = np.asarray(frame_times, dtype=np.float64).reshape(-1)
        if t_ref.size < 2 or ft.size == 0:
            return False
        inside = ft[(ft >= t_ref[0]) & (ft <= t_ref[-1])]
        return bool(inside.size) and not bool(np.all(has_sample_at(t_ref, inside)))

    def ate_options(self, t_ref: np.ndarray, frame_times: np.ndarray) -> dict[str, Any]:
        """Keyword options of :func:`vio_gym.metrics.ate` for this choice."""
        if self.interpolates(t_ref, frame_times):
            return {"interpolate": True, "max_gap": self.max_gap}
        return {"interpolate": False, "max_diff": self.max_diff}

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "max_diff": self.max_diff, "max_gap": self.max_gap}
