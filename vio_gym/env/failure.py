"""The failure rule: when has a run failed?

A run fails (the episode *terminates*) at the first frame where one of these holds:

- ``lost``: after initialisation, the estimator has given no valid (OK) pose for
  ``lost_timeout`` seconds — measured from the first frame of the current invalid stretch,
  so an estimator reporting LOST from t = 10 s fails at t = 10 s + ``lost_timeout``;
- ``init_timeout``: no valid pose within ``init_timeout`` seconds of the episode start;
- ``not_initialized``: the data ended before any valid pose;
- ``divergence``: within a tracking segment (consecutive valid poses), the estimated
  position is farther from the segment's first estimated position than the true path
  length travelled since then plus ``divergence`` metres. The test needs no alignment
  and tolerates the world-frame jumps some estimators make when they re-initialise;
- ``estimator_error``: the estimator raised or produced an invalid estimate (reported by
  the episode runner through :meth:`vio_gym.env.VioEnv.fail`).

The rule is a frozen dataclass so it is recorded with every result.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from vio_gym.errors import VioGymError

#: Tolerance (s) on time comparisons, so 10.0 s + 1.0 s fires at the frame stamped 11.0 s.
TIME_EPS = 1e-9

REASONS = ("lost", "init_timeout", "not_initialized", "divergence", "estimator_error")


@dataclass(frozen=True)
class FailureRule:
    """Parameters of the failure rule.

    Args:
        lost_timeout: seconds without a valid pose, after initialisation, before the run
            fails (paper: 1 s).
        init_timeout: seconds from the episode start within which the first valid pose
            must come (default 10 s: stereo-inertial systems need a few seconds of motion).
        divergence: metres by which the estimated displacement may exceed the true
            path length of a tracking segment (default 50 m; ``inf`` disables the test).
    """

    lost_timeout: float = 1.0
    init_timeout: float = 10.0
    divergence: float = 50.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise VioGymError(f"must be a number, got {v!r}", field=f"failure_rule.{f.name}") from None
            if math.isnan(v) or v <= 0:
                raise VioGymError(f"must be positive, got {v}", field=f"failure_rule.{f.name}")
            object.__setattr__(self, f.name, v)

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> FailureRule:
        d = dict(d or {})
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise VioGymError(f"unknown key(s) {sorted(unknown)}", field="failure_rule")
        return cls(**d)


@dataclass(frozen=True)
class Failure:
    """Why and when a run failed.

    Args:
        time: frame time (s) at which the rule fired.
        reason: one of :data:`REASONS`.
        frame_index: index of that frame in the sequence.
        detail: a human-readable sentence (for ``estimator_error``, the exception).
    """

    time: float
    reason: str
    frame_index: int
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class FailureMonitor:
    """Applies a :class:`FailureRule` frame by frame (state of one episode)."""

    def __init__(self, rule: FailureRule, t_start: float) -> None:
        self.rule = rule
        self.t_start = float(t_start)
        self.initialized = False
        self.init_time: float | None = None
        self.invalid_since: float | None = None
        self.segment_origin = None  # estimated position at the start of the segment
        self.segment_path0 = 0.0  # true path length at the start of the segment

    def update(
        self, t: float, index: int, valid: bool, position=None, true_path: float | None = None
    ) -> Failure | None:
        """Account for the estimate of frame ``index`` at time ``t``; the failure, if any.

        Args:
            valid: the estimate is OK (a finite rigid pose).
            position: estimated position (3,) when valid.
            true_path: true path length (m) from the sequence start to ``t``, or None
                where the truth is unknown (skips the divergence test).
        """
        rule = self.rule
        if valid:
            if not self.initialized:
                self.initialized = True
                self.init_time = t
            self.invalid_since = None
            if true_path is None or not math.isfinite(rule.divergence):
                return None
            if self.segment_origin is None:  # a new tracking segment starts here
                self.segment_origin, self.segment_path0 = position, true_path
                return None
            d = position - self.segment_origin
            moved = math.sqrt(float(d @ d))
            travelled = true_path - self.segment_path0
            if not math.isfinite(moved) or moved > travelled + rule.divergence:
                return Failure(
                    t, "divergence", index,
                    f"estimate moved {moved:.3g} m while the truth travelled "
                    f"{travelled:.3g} m (bound +{rule.divergence:g} m)",
                )
            return None
        self.segment_origin = None
        if not self.initialized:
            if t - self.t_start >= rule.init_timeout - TIME_EPS:
                return Failure(
                    t, "init_timeout", index,
                    f"no valid pose within {rule.init_timeout:g} s of the start",
                )
            return None
        if self.invalid_since is None:
            self.invalid_since = t
        if t - self.invalid_since >= rule.lost_timeout - TIME_EPS:
            return Failure(
                t, "lost", index,
                f"no valid pose since t={self.invalid_since:.3f} s "
                f"(lost timeout {rule.lost_timeout:g} s)",
            )
        return None

    def at_end(self, t: float, index: int) -> Failure | None:
        """The failure to record when the data ends (never initialised), if any."""
        if not self.initialized:
            return Failure(t, "not_initialized", index, "the data ended before any valid pose")
        return None
