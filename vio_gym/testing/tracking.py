"""``assert_tracks``: the one-line property of an estimator under a perturbation stack."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from vio_gym.search.trials import Criterion, Evaluator, RunCache, Trial

#: The run cache :func:`assert_tracks` shares within a process (hypothesis's shrinking
#: and its final replay of the failing example hit it instead of rerunning).
DEFAULT_CACHE = RunCache()


class TrackingError(AssertionError):
    """An estimator did not track under a perturbation; ``.trial`` holds the run.

    Pickles with its trial, and ``TrackingError(err)`` copies ``err`` (how process pools
    and ``AsyncVectorEnv`` hand a worker's error back).
    """

    def __init__(self, message: str | BaseException, trial: Trial | None = None) -> None:
        if isinstance(message, TrackingError):
            trial = message.trial if trial is None else trial
        super().__init__(str(message))
        self.trial = trial

    def __reduce__(self):
        return (type(self), (str(self), self.trial))


def normalise_stack(perturbation: Any) -> list[dict[str, Any]]:
    """A perturbation stack as canonical spec entries: a list, one entry, a mapping of
    entries or a YAML path (validated and converted to canonical units)."""
    from vio_gym.wrappers.spec import parse_spec

    if perturbation is None:
        return []
    if isinstance(perturbation, Mapping) and "name" in perturbation:
        perturbation = [perturbation]
    return [e.to_dict() for e in parse_spec(perturbation)]


def assert_tracks(
    estimator: Any,
    env_id: Any,
    perturbation: Any = None,
    *,
    max_rmse: float | None = None,
    min_coverage: float | None = 1.0,
    metric: str = "ate_rmse",
    allow_failure: bool = False,
    seed: int = 0,
    estimator_config: Mapping[str, Any] | None = None,
    sequence_options: Mapping[str, Any] | None = None,
    failure_rule: Mapping[str, Any] | None = None,
    cache: RunCache | bool | None = None,
) -> Trial:
    """Run ``estimator`` on ``env_id`` under ``perturbation`` and assert that it tracks.

    Tracking means: no failure by the environment's rule (unless ``allow_failure``),
    ``metric <= max_rmse`` and ``coverage >= min_coverage``. On failure raises
    :class:`TrackingError` saying what happened (ATE, coverage, failure time and reason)
    and the perturbation spec and seed that reproduce it.

    Args:
        estimator: a registered name or ``module:Class`` (with ``estimator_config``), an
            estimator class or factory, or an instance.
        env_id: a sequence id or gymnasium id (with ``sequence_options``), an
            environment factory, or an environment.
        perturbation: a spec stack (list of entries), one entry, or a YAML path.
        max_rmse, min_coverage, metric, allow_failure: the criterion (see
            :class:`~vio_gym.search.Criterion`).
        seed: the episode seed (perturbation directions ``"seed"`` follow it).
        cache: the run cache (default: :data:`DEFAULT_CACHE`; False: none).

    Returns:
        The :class:`~vio_gym.search.Trial`, for further checks.

    Example:
        >>> from vio_gym.testing import assert_tracks
        >>> trial = assert_tracks("gt_replay", "synthetic/tunnel", [{"name": "FocalLengthError", "scale": 1.05}],
        ...                       max_rmse=0.01, sequence_options={"duration": 2.0})
        >>> trial.coverage
        1.0
    """
    stack = normalise_stack(perturbation)
    evaluator = Evaluator(
        estimator, env_id, estimator_config=estimator_config, sequence_options=sequence_options,
        failure_rule=failure_rule,
        criterion=Criterion(max_rmse=max_rmse, min_coverage=min_coverage, metric=metric,
                            allow_failure=allow_failure),
        cache=DEFAULT_CACHE if cache is None or cache is True else cache,
    )
    trial = evaluator(stack, seed=seed)
    if not trial.passed:
        raise TrackingError(failure_message(evaluator, trial), trial)
    return trial


def failure_message(evaluator: Evaluator, trial: Trial) -> str:
    """What went wrong in ``trial`` and how to reproduce it."""
    c = evaluator.criterion
    n = len(trial.perturbations)
    lines = [f"{evaluator.describe()} did not track under {n} perturbation{'s' if n != 1 else ''} "
             f"(seed {trial.seed}):"]
    lines += [f"  - {v}" for v in trial.violations]
    bound = f" (max_rmse {c.max_rmse:g} m)" if c.max_rmse is not None else ""
    lines.append(f"  ATE RMSE {trial.rmse:.4g} m{bound}, coverage {trial.coverage:.3f}, "
                 f"penalised RMSE {trial.penalised_rmse:.4g} m, final ATE {trial.metric('final_ate_rmse'):.4g} m")
    if trial.failed:
        when = "" if trial.failure_time is None else f" at {trial.failure_time:.3f} s"
        lines.append(f"  failure{when}: {trial.reason}")
    lines.append("reproduce with:")
    lines.append(f"  perturbations = {json.dumps([dict(p) for p in trial.perturbations])}")
    lines.append(f"  assert_tracks(..., perturbations, seed={trial.seed})")
    return "\n".join(lines)
