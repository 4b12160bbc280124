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
- ``silent_divergence`` (only with ``silent_divergence_fails``): the estimator says OK
  while its error exceeds a fraction of the distance travelled (below);
- ``estimator_error``: the estimator raised or produced an invalid estimate (reported by
  the episode runner through :meth:`vio_gym.env.VioEnv.fail`).

Silent divergence is always *detected* and recorded (the episode record's
``silent_divergence``, the run's metric of that name); whether it also fails the run is
the rule's choice. Within a tracking segment starting at frame s, with ``E`` the
estimates and ``G`` the true body poses, the error at frame k is the position error of
the estimated motion since the segment start, ``e_k = ||trans(E_s^-1 E_k) - trans(G_s^-1
G_k)||`` (m; no alignment, so it is known online and immune to the estimator's choice of
world frame), and the distance travelled is the true path length since s, ``d_k``. The run
*silently diverges* at the first OK frame with ``e_k > silent_divergence * d_k`` and
``e_k > silent_divergence_min_error``: an estimator that tracks keeps ``e_k`` at a few per
cent of ``d_k`` (``msckf`` on 20 s of the synthetic tunnel: under 2 %).

The rule is a frozen dataclass so it is recorded with every result.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vio_gym.errors import VioGymError

#: True displacement (m, straight line from the segment's first frame) below which the
#: truth counts as standing still, so a still estimate holds (:attr:`FailureRule.hold_motion`);
#: beyond it the estimate must move with the truth. A chord, not the path length, so the
#: jitter of a real ground truth at rest does not accumulate.
HOLD_MIN_TRAVEL = 0.02

#: Tolerance (s) on time comparisons, so 10.0 s + 1.0 s fires at the frame stamped 11.0 s.
TIME_EPS = 1e-9

REASONS = ("lost", "init_timeout", "not_initialized", "divergence", "silent_divergence",
           "estimator_error")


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
        silent_divergence: the fraction of the distance travelled (since the tracking
            segment began) the error of an OK estimate may reach before the run is flagged
            as silently diverged (default 0.3; ``inf`` disables the flag).
        silent_divergence_min_error: metres the error must exceed as well, so a short
            distance travelled (a standstill start) cannot raise the flag (default 1 m).
        silent_divergence_fails: a silent divergence ends the track: the run fails there
            (reason ``silent_divergence``), so its coverage stops and the drift penalty
            grows from that frame, as for a declared divergence (default True; False is the
            behaviour before issue 27: flagged in the metrics, not failed).
        hold_frames: consecutive valid poses a tracking segment needs before it *holds*
            (default 3). Only a track that holds initialises the run and ends a lost
            stretch: an estimator that re-initialises every frame or two never tracks, and
            fails by ``init_timeout`` / ``lost`` (1 restores the behaviour before issue 27:
            any valid pose counts).
        hold_motion: a segment does not hold while its estimated displacement is below this
            fraction of the true displacement since it began, once the truth has moved
            more than :data:`HOLD_MIN_TRAVEL` m from there (default 0.5): OK poses standing
            still while the truth moves are no track.
    """

    lost_timeout: float = 1.0
    init_timeout: float = 10.0
    divergence: float = 50.0
    silent_divergence: float = 0.3
    silent_divergence_min_error: float = 1.0
    silent_divergence_fails: bool = True
    hold_frames: float = 3.0
    hold_motion: float = 0.5

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            where = f"failure_rule.{f.name}"
            if f.type in (bool, "bool"):
                if not isinstance(v, (bool, np.bool_)):
                    raise VioGymError(f"must be true or false, got {v!r}", field=where)
                object.__setattr__(self, f.name, bool(v))
                continue
            try:
                v = float(v)
            except (TypeError, ValueError, OverflowError):
                raise VioGymError(f"must be a number, got {v!r}", field=where) from None
            if math.isnan(v) or v <= 0:
                raise VioGymError(f"must be positive, got {v}", field=where)
            object.__setattr__(self, f.name, v)

    def to_dict(self) -> dict[str, float | bool]:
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


@dataclass(frozen=True)
class SilentDivergence:
    """The first frame at which an OK estimate's error passed the rule's bound.

    Args:
        time: frame time (s).
        frame_index: index of that frame in the sequence.
        error: the segment error ``e_k`` (m; see the module docstring).
        travelled: the true distance travelled since the segment began, ``d_k`` (m).
    """

    time: float
    frame_index: int
    error: float
    travelled: float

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
        self.segment_pose = None  # (R_s^T, p_s) of the estimate at the segment start
        self.segment_truth = None  # (R_s^T, p_s) of the truth there
        self.silent: SilentDivergence | None = None  # first silent divergence, if any
        self.frames_seen = 0
        self.segment_n = 0  # consecutive valid frames in the current segment
        self.segment_held = False
        self.segment_t0 = t_start
        self.segment_hold_origin = None
        self.segment_hold_truth0 = None

    def update(
        self, t: float, index: int, valid: bool, position=None, true_path: float | None = None,
        pose=None, truth=None,
    ) -> Failure | None:
        """Account for the estimate of frame ``index`` at time ``t``; the failure, if any.

        Args:
            valid: the estimate is OK (a finite rigid pose).
            position: estimated position (3,) when valid.
            true_path: true path length (m) from the sequence start to ``t``, or None
                where the truth is unknown (skips the divergence tests).
            pose: the estimate ``T_W_B`` (4x4) when valid, for the silent-divergence test.
            truth: the true body pose (4x4) at ``t``, or None where it is unknown.
        """
        self.frames_seen += 1
        if valid:
            if self.segment_n == 0:
                self.segment_t0, self.segment_hold_origin = t, position
                self.segment_hold_truth0 = None if truth is None else truth[:3, 3].copy()
            self.segment_n += 1
            if not self.segment_held and self._holds(position, truth):
                self.segment_held = True
                if not self.initialized:
                    self.initialized = True
                    self.init_time = self.segment_t0
                self.invalid_since = None
            failure = self._divergence(t, index, position, true_path, pose, truth)
            if failure is not None or self.segment_held:
                return failure
            # OK frames of a track that does not hold (yet) do not end the wait
            return self._timeouts(t, index)
        self.segment_origin = None
        self.segment_pose = self.segment_truth = None
        self.segment_n, self.segment_held = 0, False
        if self.initialized and self.invalid_since is None:
            self.invalid_since = t
        return self._timeouts(t, index)

    def _holds(self, position, truth) -> bool:
        """True when the current tracking segment holds (see :class:`FailureRule`)."""
        rule = self.rule
        if self.segment_n < rule.hold_frames - TIME_EPS:
            return False
        if truth is None or self.segment_hold_truth0 is None or position is None:
            return True  # the truth is unknown here: the count alone decides
        d = truth[:3, 3] - self.segment_hold_truth0
        true_moved = math.sqrt(float(d @ d))
        if true_moved <= HOLD_MIN_TRAVEL:
            return True
        d = position - self.segment_hold_origin
        return math.sqrt(float(d @ d)) >= rule.hold_motion * true_moved

    def _timeouts(self, t: float, index: int) -> Failure | None:
        rule = self.rule
        if not self.initialized:
            if t - self.t_start >= rule.init_timeout - TIME_EPS:
                return Failure(
                    t, "init_timeout", index,
                    f"no track held within {rule.init_timeout:g} s of the start (a track holds "
                    f"after {rule.hold_frames:g} consecutive valid poses that follow the motion)",
                )
            return None
        if self.invalid_since is not None and t - self.invalid_since >= rule.lost_timeout - TIME_EPS:
            return Failure(
                t, "lost", index,
                f"no valid pose since t={self.invalid_since:.3f} s "
                f"(lost timeout {rule.lost_timeout:g} s)",
            )
        return None

    def _divergence(self, t: float, index: int, position, true_path, pose, truth) -> Failure | None:
        """The divergence tests of an OK estimate (declared bound, then silent)."""
        rule = self.rule
        if true_path is None:
            return None
        if self.segment_origin is None:  # a new tracking segment starts here
            self.segment_origin, self.segment_path0 = position, true_path
            if pose is not None and truth is not None:
                self.segment_pose = (pose[:3, :3].T, pose[:3, 3])
                self.segment_truth = (truth[:3, :3].T, truth[:3, 3])
            return None
        travelled = true_path - self.segment_path0
        if math.isfinite(rule.divergence):
            d = position - self.segment_origin
            moved = math.sqrt(float(d @ d))
            if not math.isfinite(moved) or moved > travelled + rule.divergence:
                return Failure(
                    t, "divergence", index,
                    f"estimate moved {moved:.3g} m while the truth travelled "
                    f"{travelled:.3g} m (bound +{rule.divergence:g} m)",
                )
        if self.segment_pose is not None and truth is not None and math.isfinite(rule.silent_divergence):
            return self._silent(t, index, pose, truth, travelled)
        return None

    def _silent(self, t: float, index: int, pose, truth, travelled: float) -> Failure | None:
        """The silent-divergence test of an OK estimate (see the module docstring)."""
        rule = self.rule
        Re, pe = self.segment_pose
        Rg, pg = self.segment_truth
        e = Re @ (pose[:3, 3] - pe) - Rg @ (truth[:3, 3] - pg)
        error = math.sqrt(float(e @ e))
        if error <= rule.silent_divergence_min_error or error <= rule.silent_divergence * travelled:
            return None
        if self.silent is None:
            self.silent = SilentDivergence(t, index, error, travelled)
        if rule.silent_divergence_fails:
            return Failure(
                t, "silent_divergence", index,
                f"error {error:.3g} m after {travelled:.3g} m travelled while reporting OK "
                f"(bound {rule.silent_divergence:g} of the distance, at least "
                f"{rule.silent_divergence_min_error:g} m)",
            )
        return None

    def at_end(self, t: float, index: int) -> Failure | None:
        """The failure to record when the data ends (no track held), if any.

        Data shorter than ``hold_frames`` frames, all of them valid, holds: the count could
        not be reached."""
        if (not self.initialized and self.segment_n and self.segment_n == self.frames_seen
                and self.frames_seen < self.rule.hold_frames - TIME_EPS):
            self.initialized, self.init_time = True, self.segment_t0
        if not self.initialized:
            return Failure(t, "not_initialized", index, "the data ended before any track held")
        return None
