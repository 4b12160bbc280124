"""Finding a failure with hypothesis, then its threshold on the axes that matter.

Hypothesis draws a level on every dimension of the box (identity the simplest), steers
toward larger error with ``target()``, and once a run breaks the criterion shrinks the
example: the dimensions still away from their identity in the shrunk example are the
ones the failure needs. Those dimensions are then taken out of the box and the search
repeats, so independent failure causes are all found; finally
:func:`~vio_gym.search.find_threshold` refines each cause's boundary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from vio_gym.search.space import Dimension, as_dimensions, stack_of
from vio_gym.search.threshold import Threshold, find_threshold
from vio_gym.search.trials import Evaluator, Trial


@dataclass(frozen=True)
class Counterexample:
    """A shrunk failing stack: its levels per dimension label, the stack and its trial."""

    levels: dict[str, float]
    perturbations: tuple[dict[str, Any], ...]
    trial: Trial

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(self.levels)


@dataclass(frozen=True)
class FailureSearch:
    """The result of :func:`find_failure`.

    Attributes:
        examples: shrunk counterexamples, one per failure cause found.
        axes: labels of the dimensions some failure needs (in the order found).
        thresholds: ``{label: Threshold}`` refined on each of those dimensions (the
            others of a joint cause held at the example's levels).
        runs: every trial asked for (hypothesis, shrinking and thresholds).
        executed: episodes actually run (the rest came from the run cache).
    """

    examples: tuple[Counterexample, ...]
    axes: tuple[str, ...]
    thresholds: dict[str, Threshold] = field(default_factory=dict)
    runs: tuple[Trial, ...] = ()
    executed: int = 0

    @property
    def found(self) -> bool:
        return bool(self.examples)

    def to_dict(self) -> dict[str, Any]:
        return {
            "axes": list(self.axes),
            "examples": [{"levels": e.levels, "perturbations": list(e.perturbations),
                          "violations": list(e.trial.violations)} for e in self.examples],
            "thresholds": {k: t.to_dict() for k, t in self.thresholds.items()},
            "runs": len(self.runs), "executed": self.executed,
        }


class _Found(Exception):
    def __init__(self, levels: dict[str, float], stack: tuple[dict, ...], trial: Trial) -> None:
        super().__init__(f"fails at {levels}")
        self.example = Counterexample(levels, stack, trial)


def find_failure(
    evaluate: Evaluator,
    space: Any,
    *,
    seed: int = 0,
    max_examples: int = 100,
    metric: str = "penalised_rmse",
    derandomize: bool = True,
    thresholds: bool = True,
    tol: float | Sequence[float] | None = None,
    seeds: Sequence[int] | None = None,
    max_causes: int | None = None,
) -> FailureSearch:
    """Search the box ``space`` for runs that break ``evaluate``'s criterion.

    Args:
        evaluate: runs and judges a stack (:class:`~vio_gym.search.Evaluator`).
        space: dimensions (:class:`Dimension`, their text forms, or
            ``{label: (axis, low, high[, resolution])}``).
        seed: the episode seed of every run.
        max_examples: hypothesis examples per cause searched (shrinking runs extra).
        metric: the error hypothesis's ``target()`` maximises.
        derandomize: hypothesis's derandomised mode (the same search every time).
        thresholds: refine each cause with :func:`find_threshold`.
        tol: threshold tolerance (one value, or one per dimension; default: the
            dimension's resolution).
        seeds: seeds of the threshold runs (default: ``[seed]``).
        max_causes: stop after this many causes (default: as many as there are dimensions).
    """
    from vio_gym.errors import VioGymError
    from vio_gym.search.trials import check_metric

    if isinstance(max_examples, bool) or not isinstance(max_examples, int) or max_examples < 1:
        raise VioGymError(f"must be an integer >= 1, got {max_examples!r}", field="max_examples")
    check_metric(metric, "metric")
    dims = as_dimensions(space)
    first = len(evaluate.runs)
    executed0 = evaluate.executed
    active = list(dims)
    examples: list[Counterexample] = []
    while active and (max_causes is None or len(examples) < max_causes):
        example = _hypothesis_search(evaluate, active, seed, max_examples, metric, derandomize)
        if example is None:
            break
        examples.append(example)
        active = [d for d in active if d.label not in example.levels]
    axes: list[str] = []
    for e in examples:
        axes.extend(a for a in e.axes if a not in axes)
    found: dict[str, Threshold] = {}
    if thresholds:
        by_label = {d.label: (i, d) for i, d in enumerate(dims)}
        for e in examples:
            for label, value in e.levels.items():
                i, d = by_label[label]
                limit = d.high if value > d.identity else d.low
                partners = [by_label[k][1].axis.entry(v) for k, v in e.levels.items() if k != label]
                t = tol[i] if isinstance(tol, Sequence) else (tol if tol is not None else d.resolution)
                found[label] = find_threshold(evaluate, d.axis, limit, tol=t, others=partners,
                                              seeds=[seed] if seeds is None else seeds)
    return FailureSearch(tuple(examples), tuple(axes), found, tuple(evaluate.runs[first:]),
                         evaluate.executed - executed0)


def _hypothesis_search(
    evaluate: Evaluator, dims: list[Dimension], seed: int, max_examples: int, metric: str, derandomize: bool,
) -> Counterexample | None:
    from hypothesis import HealthCheck, Phase, Verbosity, given, settings, target
    from hypothesis import strategies as st

    @settings(
        max_examples=max_examples, deadline=None, database=None, derandomize=derandomize,
        suppress_health_check=list(HealthCheck), verbosity=Verbosity.quiet, report_multiple_bugs=False,
        phases=(Phase.explicit, Phase.generate, Phase.target, Phase.shrink),
    )
    @given(st.tuples(*(d.strategy() for d in dims)))
    def probe(values: tuple[float, ...]) -> None:
        levels = {d.label: v for d, v in zip(dims, values) if v != d.identity}
        stack = stack_of(dims, values)
        trial = evaluate(list(stack), seed=seed, axes=levels)
        value = trial.metric(metric)
        if math.isfinite(value):
            target(value, label=metric)
        if not trial.passed:
            raise _Found(levels, stack, trial)

    try:
        probe()
    except _Found as found:
        return found.example
    return None
