"""The failure threshold of one perturbation axis: bracket, then bisect.

Assumes that along the axis, from the identity toward ``limit``, runs pass up to a
boundary and fail beyond it (a monotone cliff). The search walks out from the identity
in doubling steps until a level fails (the bracket), then halves the bracket until it is
narrower than ``tol``. Each level is run with every seed in ``seeds`` (repeats, for
nondeterministic estimators or direction-by-seed perturbations) and counts as failing
when at least ``fail_fraction`` of its runs break the criterion.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vio_gym.errors import VioGymError
from vio_gym.search.space import Axis
from vio_gym.search.trials import Evaluator, Trial, judge


@dataclass(frozen=True)
class Threshold:
    """The result of :func:`find_threshold`.

    Attributes:
        axis: the axis searched (its label).
        threshold: estimate of the boundary, the middle of ``bracket`` (None if no level
            up to ``limit`` failed; ``identity`` if the unperturbed run already fails).
        bracket: ``(last passing level, first failing level)``; either end is None when
            there is none (no failure up to the limit / failure at the identity).
        identity, limit: where the search started and how far it could go.
        levels: ``(level, failed)`` of every level judged, in the order judged.
        runs: every trial run for it (all seeds of all levels).
    """

    axis: str
    threshold: float | None
    bracket: tuple[float | None, float | None]
    identity: float
    limit: float
    levels: tuple[tuple[float, bool], ...]
    runs: tuple[Trial, ...]

    @property
    def found(self) -> bool:
        """True if a failing level was found."""
        return self.bracket[1] is not None

    @property
    def width(self) -> float:
        lo, hi = self.bracket
        return math.inf if lo is None or hi is None else abs(hi - lo)

    def to_dict(self) -> dict[str, Any]:
        return {
            "axis": self.axis, "threshold": self.threshold, "bracket": list(self.bracket),
            "identity": self.identity, "limit": self.limit,
            "levels": [list(lv) for lv in self.levels], "runs": len(self.runs),
        }

    def __str__(self) -> str:
        lo, hi = self.bracket
        if hi is None:
            return f"{self.axis}: no failure up to {self.limit:g} ({len(self.runs)} runs)"
        if lo is None:
            return f"{self.axis}: fails unperturbed ({len(self.runs)} runs)"
        return (f"{self.axis}: threshold {self.threshold:.6g}, bracket [{lo:.6g} passes, {hi:.6g} fails] "
                f"({len(self.runs)} runs)")


def find_threshold(
    evaluate: Evaluator,
    axis: Any,
    limit: float,
    *,
    start: float | None = None,
    tol: float | None = None,
    seeds: Iterable[int] | None = None,
    repeats: int = 1,
    fail_fraction: float = 0.5,
    others: Sequence[Mapping[str, Any]] = (),
    max_runs: int = 500,
) -> Threshold:
    """The level of ``axis`` between ``identity`` and ``limit`` where runs start failing.

    Args:
        evaluate: runs and judges a perturbation stack (:class:`Evaluator`).
        axis: ``"Name.argument"``, a template entry with ``"$level"``, or an :class:`Axis`.
        limit: the farthest level to try (its sign gives the direction).
        start: first step away from the identity (default ``(limit - identity) / 8``).
        tol: bracket width to stop at (default ``|limit - identity| / 1000``).
        seeds: the seeds each level is run with (default ``range(repeats)``).
        repeats: runs per level when ``seeds`` is not given.
        fail_fraction: a level fails when at least this fraction of its runs fail.
        others: perturbations held fixed below the axis (e.g. an interaction partner).
        max_runs: stop (with the bracket so far) after this many runs.
    """
    ax = Axis.parse(axis)
    identity = ax.identity
    limit = float(limit)
    span = limit - identity
    if span == 0:
        raise VioGymError(f"limit {limit:g} equals the identity of {ax.label}", field="limit")
    tol = abs(span) / 1000.0 if tol is None else abs(float(tol))
    step = span / 8.0 if start is None else math.copysign(abs(float(start)), span)
    if step == 0 or abs(step) > abs(span):
        raise VioGymError(f"start must be between 0 and {abs(span):g}, got {start!r}", field="start")
    seeds = list(range(max(int(repeats), 1))) if seeds is None else [int(s) for s in seeds]
    fixed = [dict(p) for p in others]
    first = len(evaluate.runs)
    judged: list[tuple[float, bool]] = []

    def fails(level: float) -> bool:
        # TimeOffset re-reads the IMU: it must sit below (before) the other IMU wrappers
        stack = sorted(fixed + [ax.entry(level)], key=lambda e: 0 if e["name"] == "TimeOffset" else 1)
        trials = [evaluate(stack, seed=s, parameter=ax.label, level=level) for s in seeds]
        bad = judge(trials, fail_fraction)
        judged.append((level, bad))
        return bad

    def result(lo: float | None, hi: float | None) -> Threshold:
        mid = None if hi is None else (hi if lo is None else 0.5 * (lo + hi))
        return Threshold(ax.label, mid, (lo, hi), identity, limit, tuple(judged), tuple(evaluate.runs[first:]))

    def budget_left() -> bool:
        return len(evaluate.runs) - first + len(seeds) <= max_runs

    if fails(identity):
        return result(None, identity)
    lo, hi = identity, None
    k = 0
    while budget_left():
        level = limit if abs(step) * 2**k >= abs(span) else _tidy(identity + step * 2**k)
        if fails(level):
            hi = level
            break
        lo = level
        if level == limit:
            return result(limit, None)
        k += 1
    if hi is None:
        return result(lo, None)
    while abs(hi - lo) > tol and budget_left():
        mid = _tidy(0.5 * (lo + hi))
        if fails(mid):
            hi = mid
        else:
            lo = mid
    return result(lo, hi)


def _tidy(x: float) -> float:
    """``x`` rounded to 12 significant digits (1.05, not 1.0499999999999998)."""
    return float(f"{x:.12g}")
