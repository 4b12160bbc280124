"""One failure criterion -- when a run counts as *tolerated* -- for card, report and gate.

A run is tolerated when it tracks (status ``ok``, no silent divergence) and its
drift-penalised RMSE is within a bound, which is either

- **relative** (default): ``factor`` x the penalised RMSE of the *reference's*
  unperturbed run of the same sequence and seed (at least ``floor`` m). The reference is
  the folder itself for a card or a report, and always BASE in a comparison: both sides
  of ``vio-gym compare`` are held to BASE's nominal, never each to its own (an estimator
  eleven times worse unperturbed must not look more robust because its own nominal is
  worse); or
- **absolute**: ``max_error`` metres, the same for every run.

:func:`judge_runs` is the one function that applies it; :func:`judge_parameter` adds the
one rule of a swept parameter (a seed without an unperturbed run is held to its run at
the parameter's nominal level) and :func:`parameter_threshold` reads the tolerated
interval off the verdicts. The robustness card, the report's failure-thresholds table
and the regression gate all call these, so they cannot disagree on a run.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from vio_gym.errors import VioGymError


@dataclass(frozen=True)
class Criterion:
    """When a run counts as tolerated (see the module docstring).

    Args:
        factor: relative criterion: the bound on the penalised RMSE relative to the
            reference's unperturbed run (>= 1).
        floor: relative criterion: the smallest bound (m), so a near-zero nominal error
            does not turn float noise into failures.
        max_error: absolute criterion: the bound in metres (> 0); ``factor`` and
            ``floor`` are then unused.
        reference: what the relative bound is relative to, for the text (empty: the
            folder's own unperturbed runs).
    """

    factor: float = 2.0
    floor: float = 0.001
    max_error: float | None = None
    reference: str = ""

    @property
    def kind(self) -> str:
        """``absolute`` or ``relative``."""
        return "absolute" if self.max_error is not None else "relative"

    def check(self) -> Criterion:
        """Raise :class:`~vio_gym.errors.VioGymError` naming the option of a bad value."""
        if not (isinstance(self.factor, (int, float)) and math.isfinite(self.factor) and self.factor >= 1.0):
            raise VioGymError(f"must be a finite number >= 1, got {self.factor!r}", field="--factor")
        if not (isinstance(self.floor, (int, float)) and math.isfinite(self.floor) and self.floor >= 0.0):
            raise VioGymError(f"must be a finite number >= 0, got {self.floor!r}", field="--floor")
        if self.max_error is not None and not (isinstance(self.max_error, (int, float))
                                               and math.isfinite(self.max_error) and self.max_error > 0.0):
            raise VioGymError(f"must be a finite number > 0 (metres), got {self.max_error!r}", field="--max-error")
        return self

    def describe(self) -> str:
        """The criterion in one phrase, as every page states it."""
        head = "tracks (status ok, no silent divergence) and penalised RMSE ≤ "
        if self.max_error is not None:
            return head + f"{format(self.max_error, 'g')} m (absolute criterion, the same bound for every run)"
        ref = self.reference or "the folder's own"
        return head + (f"{self.factor:g} × {ref} unperturbed run's of the same seed (relative criterion; "
                       f"at least {self.floor * 1000:g} mm)")


@dataclass(frozen=True)
class RunVerdict:
    """One run judged by the criterion.

    Attributes:
        run_id: the run.
        level: its level (None for the baseline), ``axes`` for a grid point.
        seed: its seed.
        sequence: its sequence id.
        passed: True if it meets the criterion.
        why: why it did not (``lost``, ``never initialised``, ``penalised RMSE 0.31 m >
            bound 0.05 m``...), empty when it passed.
        value: its penalised RMSE (m; NaN if none).
        bound: the RMSE bound it was held to (m; NaN if there was no nominal).
        source: ``sweep`` or ``search`` (a ``search threshold`` run).
    """

    run_id: str
    level: Any
    seed: int
    sequence: str
    passed: bool
    why: str
    value: float
    bound: float
    source: str = "sweep"
    axes: tuple[tuple[str, Any], ...] = ()


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class NominalRmse:
    """The reference's unperturbed penalised RMSE per (sequence, seed), with fallbacks."""

    def __init__(self, rows: Sequence[Mapping[str, Any]]) -> None:
        from vio_gym.report.analysis import metric_value

        self.by_seed: dict[tuple[str, int], float] = {}
        for r in rows:
            if r.get("protocol") == "baseline" and r.get("status") != "error":
                v = metric_value(dict(r), "penalised_rmse")
                if math.isfinite(v):
                    self.by_seed[(r["sequence"], int(r["seed"]))] = v
        vals = list(self.by_seed.values())
        self.median = statistics.median(vals) if vals else math.nan

    def bound(self, sequence: str, seed: int, criterion: Criterion, fallback: float = math.nan) -> float:
        """The bound of a run of ``sequence`` and ``seed``: the criterion's absolute bound,
        or ``factor`` x the reference's unperturbed run of that seed (its median over
        seeds when that seed has none; ``fallback`` when the reference has none at all)."""
        if criterion.max_error is not None:
            return float(criterion.max_error)
        base = self.by_seed.get((sequence, int(seed)))
        if base is None:
            base = fallback if math.isfinite(fallback) else self.median
        if not math.isfinite(base):
            return math.nan
        return max(criterion.factor * base, criterion.floor)


def judge(row: Mapping[str, Any], bound: float, *, source: str = "sweep") -> RunVerdict:
    """``row`` (a results-table row) against an RMSE ``bound`` (m)."""
    from vio_gym.report.analysis import failure_mode, metric_value

    value = metric_value(dict(row), "penalised_rmse")
    why = ""
    if row.get("status") == "failed":
        mode = failure_mode(dict(row)) or "failed"
        when = row.get("failure_time")  # on the sequence's clock (EuRoC: Unix time)
        # never initialised: the time is only when the init timeout fired, not an event
        why = mode + (f" at {when:.2f} s" if _is_number(when) and mode != "never initialised" else "")
    elif row.get("silent_divergence") is True:
        why = "silent divergence"
    elif not math.isfinite(value):
        why = "no penalised RMSE"
    elif math.isfinite(bound) and value > bound:
        why = f"penalised RMSE {value:.3g} m > bound {bound:.3g} m"
    axes = tuple(sorted(row["axes"].items())) if isinstance(row.get("axes"), dict) else ()
    return RunVerdict(str(row.get("run_id")), row.get("level"), int(row.get("seed", 0)), str(row.get("sequence")),
                      not why, why, value, bound, source, axes)


def judge_runs(
    rows: Sequence[Mapping[str, Any]],
    criterion: Criterion,
    *,
    reference: Sequence[Mapping[str, Any]] | None = None,
    fallback: Mapping[tuple[str, int], float] | None = None,
) -> dict[str, RunVerdict]:
    """Every run of ``rows`` judged by ``criterion``, by run id.

    Args:
        rows: results-table rows (harness errors are judged too; callers leave them out).
        criterion: the criterion.
        reference: the rows whose unperturbed runs give the relative bound (default
            ``rows`` themselves; BASE's rows in a comparison, for both sides).
        fallback: the nominal RMSE per (sequence, seed) where the reference has no
            unperturbed run of that seed.
    """
    nominal = NominalRmse(rows if reference is None else reference)
    fb = fallback or {}
    return {str(r["run_id"]): judge(r, nominal.bound(r["sequence"], r["seed"], criterion,
                                                     fb.get((r["sequence"], r["seed"]), math.nan)))
            for r in rows}


def nominal_level_rmse(rows: Sequence[Mapping[str, Any]], nominal: float | None) -> dict[tuple[str, int], float]:
    """The penalised RMSE of each (sequence, seed)'s run at a parameter's ``nominal`` level."""
    from vio_gym.report.analysis import metric_value

    if nominal is None:
        return {}
    return {(r["sequence"], r["seed"]): metric_value(dict(r), "penalised_rmse") for r in rows
            if r.get("level") == nominal and r.get("status") != "error"}


def judge_parameter(
    rows: Sequence[Mapping[str, Any]],
    nominal: float | None,
    criterion: Criterion,
    *,
    reference: Sequence[Mapping[str, Any]],
) -> list[RunVerdict]:
    """The runs of one swept parameter (``rows``, in order) judged by ``criterion``:
    relative to the unperturbed runs of ``reference``, a seed without one relative to its
    run at the ``nominal`` level. The card and the report's thresholds table both call this."""
    verdicts = judge_runs(rows, criterion, reference=reference, fallback=nominal_level_rmse(rows, nominal))
    return [verdicts[str(r["run_id"])] for r in rows]


def parameter_threshold(verdicts: Sequence[RunVerdict], nominal: float):
    """The :class:`~vio_gym.metrics.failure.Threshold` of a parameter's verdicts: walking
    out from ``nominal``, the last level tolerated at every seed and the first that is not."""
    from vio_gym.metrics.failure import failure_threshold

    return failure_threshold([float(v.level) for v in verdicts], [not v.passed for v in verdicts], float(nominal))
