"""The worst combination of perturbations inside a box, by a black-box optimiser.

:func:`worst_case` first runs every dimension alone at each of its bounds (the
one-at-a-time answer), then maximises the objective (by default the drift-penalised
RMSE, which stays finite when a run fails) over the whole box with scipy's differential
evolution, seeded with the corner that combines each dimension's worse bound. Points
are snapped to each dimension's grid, so revisits come from the run cache; the run
budget counts every episode actually run, the single-axis ones included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.errors import VioGymError
from vio_gym.search.space import as_dimensions, stack_of
from vio_gym.search.trials import Evaluator, Trial


@dataclass(frozen=True)
class WorstCase:
    """The result of :func:`worst_case`.

    Attributes:
        levels: the worst point found, ``{label: level}`` (identity levels included).
        perturbations: its stack.
        value: its objective value.
        trial: its trial.
        single_axis: ``{label: [trial at low bound, trial at high bound]}`` (a bound equal
            to the identity is skipped).
        single_axis_best: the largest objective among the single-axis runs.
        exceeds_single_axis: True if the worst point beats every single-axis run.
        objective: the metric maximised.
        runs: every trial asked for; executed: episodes actually run (budget used).
    """

    levels: dict[str, float]
    perturbations: tuple[dict[str, Any], ...]
    value: float
    trial: Trial | None
    single_axis: dict[str, list[Trial]]
    single_axis_best: float
    exceeds_single_axis: bool
    objective: str
    runs: tuple[Trial, ...] = field(default=())
    executed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "levels": self.levels, "perturbations": list(self.perturbations), "value": self.value,
            "single_axis": {k: [{"perturbations": list(t.perturbations), "value": t.metric(self.objective),
                                 "status": t.status} for t in v] for k, v in self.single_axis.items()},
            "single_axis_best": self.single_axis_best, "exceeds_single_axis": self.exceeds_single_axis,
            "objective": self.objective, "runs": len(self.runs), "executed": self.executed,
        }

    def __str__(self) -> str:
        verdict = ("beats" if self.exceeds_single_axis else "does not beat")
        return (f"worst {self.objective} {self.value:.4g} at {self.levels} ({verdict} the best single-axis run, "
                f"{self.single_axis_best:.4g}; {self.executed} runs)")


class _BudgetSpent(Exception):
    pass


def worst_case(
    evaluate: Evaluator,
    space: Any,
    *,
    budget: int = 40,
    objective: str = "penalised_rmse",
    seed: int = 0,
    rng: int = 0,
    single_axis: bool = True,
) -> WorstCase:
    """Maximise ``objective`` over the box ``space`` within ``budget`` runs.

    Args:
        evaluate: runs a stack (:class:`~vio_gym.search.Evaluator`); only its metrics
            matter here, not its criterion.
        space: dimensions (see :func:`~vio_gym.search.find_failure`).
        budget: episodes to run at most (cache hits are free).
        objective: the metric to maximise (NaN counts as 0).
        seed: the episode seed of every run.
        rng: seed of the optimiser.
        single_axis: run each dimension alone at its bounds first (and compare).
    """
    from scipy.optimize import differential_evolution
    from scipy.stats import qmc

    from vio_gym.search.trials import check_metric

    check_metric(objective, "objective")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise VioGymError(f"must be an integer >= 1, got {budget!r}", field="budget")
    dims = as_dimensions(space)
    if not dims:
        raise VioGymError("the box has no dimension", field="space")
    first, executed0 = len(evaluate.runs), evaluate.executed
    best: dict[str, Any] = {"value": -math.inf, "x": None, "trial": None}

    def spent() -> int:
        return evaluate.executed - executed0

    def value_of(trial: Trial) -> float:
        v = trial.metric(objective)
        return v if math.isfinite(v) else 0.0

    def run(values: list[float], **tags: Any) -> Trial:
        stack = stack_of(dims, values)
        trial = evaluate(list(stack), seed=seed, **tags)
        v = value_of(trial)
        if v > best["value"]:
            best.update(value=v, x=list(values), trial=trial)
        return trial

    identity = [d.identity for d in dims]
    singles: dict[str, list[Trial]] = {}
    worse_bound = list(identity)
    for i, d in enumerate(dims):
        if not single_axis:
            worse_bound[i] = d.high if d.high - d.identity >= d.identity - d.low else d.low
            continue
        singles[d.label] = []
        best_v = -math.inf
        for bound in (d.low, d.high):
            if bound == d.identity or spent() >= budget:
                continue
            x = list(identity)
            x[i] = bound
            t = run(x, parameter=d.label, level=bound)
            singles[d.label].append(t)
            if value_of(t) > best_v:
                best_v, worse_bound[i] = value_of(t), bound
    single_best = best["value"]

    calls = [0]

    def negative(u: np.ndarray) -> float:
        calls[0] += 1
        if spent() >= budget or calls[0] > 50 * budget:  # the second: only cache hits left
            raise _BudgetSpent
        x = [d.snap(v) for d, v in zip(dims, u)]
        levels = {d.label: v for d, v in zip(dims, x)}
        return -value_of(run(x, axes=levels))

    left = budget - spent()
    if left > 0:
        n = len(dims)
        popsize = max(2, left // (2 * n))
        init = qmc.LatinHypercube(d=n, seed=rng).random(max(5, popsize * n))
        lows = np.array([d.low for d in dims])
        highs = np.array([d.high for d in dims])
        init = lows + init * (highs - lows)
        init[0] = worse_bound
        try:
            differential_evolution(
                negative, list(zip(lows, highs)), init=init, popsize=popsize, maxiter=10_000, tol=0.0,
                atol=0.0, polish=False, seed=rng, updating="immediate",
            )
        except _BudgetSpent:
            pass
    x = best["x"] if best["x"] is not None else identity
    levels = {d.label: v for d, v in zip(dims, x)}
    return WorstCase(
        levels=levels, perturbations=stack_of(dims, x), value=best["value"], trial=best["trial"],
        single_axis=singles, single_axis_best=single_best,
        exceeds_single_axis=bool(singles) and best["value"] > single_best,
        objective=objective, runs=tuple(evaluate.runs[first:]), executed=spent(),
    )
