"""Hunting failure thresholds: bisection on one axis, hypothesis on a box, worst cases.

- :class:`Evaluator`: runs an estimator under a perturbation stack and judges the run by
  a :class:`Criterion` (ATE bound, coverage bound, no failure), caching runs and
  optionally writing them to a sweep's :class:`~vio_gym.sweep.ResultStore`.
- :func:`find_threshold`: bracket then bisect the passing/failing boundary of one axis.
- :func:`find_failure`: hypothesis search of a box; shrinking tells which axes matter,
  then :func:`find_threshold` refines each.
- :func:`worst_case`: maximise the drift-penalised RMSE in a box under a run budget.
- :func:`find_schedule_failure`: a hypothesis state machine building sequences of events
  (which perturbation, level, onset, duration) under a :class:`ScheduleBudget`, shrunk
  to a minimal failing schedule.

Example:
    >>> from vio_gym.search import Evaluator, find_threshold
    >>> ev = Evaluator("vio_gym.testing.scripted:ScriptedReplay", "synthetic/tunnel",
    ...                estimator_config={"max_rotation_deg": 0.7},
    ...                sequence_options={"duration": 2.0, "imu_noise": False, "imu_bias": False})
    >>> th = find_threshold(ev, "ExtrinsicRotationError.angle", 2.0, tol=0.01)
    >>> round(th.threshold, 2), th.bracket[0] <= 0.7 < th.bracket[1]
    (0.7, True)
"""

from vio_gym.search.failure import Counterexample, FailureSearch, find_failure
from vio_gym.search.schedule import (
    ScheduleBudget,
    ScheduledEvent,
    ScheduleSearch,
    find_schedule_failure,
)
from vio_gym.search.space import Axis, Dimension, dimension, parse_dimension
from vio_gym.search.threshold import Threshold, find_threshold
from vio_gym.search.trials import Criterion, Evaluator, RunCache, Trial
from vio_gym.search.worst import WorstCase, worst_case

__all__ = [
    "Axis", "Counterexample", "Criterion", "Dimension", "Evaluator", "FailureSearch", "RunCache",
    "ScheduleBudget", "ScheduleSearch", "ScheduledEvent", "Threshold", "Trial", "WorstCase", "dimension",
    "find_failure", "find_schedule_failure", "find_threshold", "parse_dimension", "worst_case",
]
