"""From the results table to the paper's numbers: level curves, thresholds, coverage,
relative RMSE and occlusion grids. Pure functions of rows (``ResultStore.rows``)."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The paper's 3x3 sensitivity grid, row by row (Fig. "sensitivity grid").
PAPER_GRID = ("b_a", "b_g", "R_IC", "sigma_a", "sigma_g", "t_IC", "f", "c_p", "k1")
#: Titles of the paper's parameters (plain text: figures never parse mathtext).
PAPER_LABELS = {
    "b_a": "accelerometer bias b_a",
    "b_g": "gyroscope bias b_g",
    "R_IC": "extrinsic rotation R_IC",
    "sigma_a": "accelerometer noise σ_a",
    "sigma_g": "gyroscope noise σ_g",
    "t_IC": "extrinsic translation t_IC",
    "f": "focal length f",
    "c_p": "principal point c_p",
    "k1": "radial distortion k1",
}

#: Failure modes of a run, as the card counts them (see :func:`failure_mode`).
FAILURE_MODES = ("lost", "silent divergence", "never initialised", "divergence", "crash", "other")
_REASON_MODES = {
    "lost": "lost", "init_timeout": "never initialised", "not_initialized": "never initialised",
    "divergence": "divergence", "silent_divergence": "silent divergence",
    "estimator_error": "crash", "crashed": "crash",
}


def failure_mode(row: dict[str, Any]) -> str | None:
    """What went wrong in a run: one of :data:`FAILURE_MODES`, or None.

    A failed run's mode is read off its reason (``lost: ...``, ``init_timeout: ...``,
    ``crashed: killed by SIGSEGV``, ...); an ``ok`` run that silently diverged (reported
    OK while its error passed the failure rule's bound) is ``silent divergence``; other
    ``ok`` runs and harness ``error`` runs have none.
    """
    status = row.get("status")
    if status == "ok":
        return "silent divergence" if row.get("silent_divergence") is True else None
    if status != "failed":
        return None
    head = str(row.get("reason") or "").split(":", 1)[0].strip()
    return _REASON_MODES.get(head, "other")


def tracked_nothing(row: dict[str, Any]) -> bool:
    """True for a failed run that never gave a valid pose (never initialised, or a
    crash before the first pose): it has nothing measured to show."""
    if row.get("status") != "failed":
        return False
    ok = row.get("frames_ok")
    return not (_is_number(ok) and ok > 0)


def outcome(row: dict[str, Any]) -> str:
    """``ok``, ``failed`` (tracked, then failed or crashed) or ``never initialised``
    (failed without a single valid pose, by the init timeout or otherwise)."""
    if row.get("status") != "failed":
        return "ok"
    if failure_mode(row) == "never initialised" or (tracked_nothing(row) and failure_mode(row) != "crash"):
        return "never initialised"
    return "failed"


def metric_value(row: dict[str, Any], metric: str) -> float:
    """The row's ``metric`` (falling back to ``ate_rmse``), NaN if absent."""
    for key in (metric, "ate_rmse"):
        v = row.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    return float("nan")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass
class Curve:
    """One estimator's metric over one parameter's levels (mean and std over seeds).

    ``values[i]`` are the metric of every run at ``levels[i]`` and ``outcomes[i]`` their
    :func:`outcome`; ``mean``/``std`` are over the runs that have a value and, unless the
    metric is ``penalised_rmse`` (which is defined for failed runs: the drift penalty
    covers what they did not track), that did not fail. ``n_failed`` counts the failed
    runs (``n_never`` those of them that never initialised); ``n_over`` the runs that
    tracked (status ``ok``, no silent divergence) but that the card's ``criterion``
    (:mod:`vio_gym.metrics.tolerance`) does not tolerate, their penalised RMSE above its
    bound: with ``n_failed`` they are every run the card calls failed.
    """

    label: str
    parameter: str
    levels: list[Any]
    mean: list[float]
    std: list[float]
    n: list[int]
    n_failed: list[int]
    values: list[list[float]] = field(default_factory=list)
    failed_values: list[list[float]] = field(default_factory=list)
    outcomes: list[list[str]] = field(default_factory=list)
    n_never: list[int] = field(default_factory=list)
    run_ids: list[list[str]] = field(default_factory=list)
    n_silent: list[int] = field(default_factory=list)
    n_over: list[int] = field(default_factory=list)
    criterion: Any = None


#: Metrics defined for failed runs too (the value of a failed run is a measurement).
FAILURE_AWARE_METRICS = ("penalised_rmse",)


def _nanstats(vals: Sequence[float]) -> tuple[float, float]:
    a = np.asarray([v for v in vals if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std())


def level_order(levels: Iterable[Any], declared: Sequence[Any] | None = None) -> list[Any]:
    """Levels in the declared order (the scenario's), else sorted (numbers) or as met."""
    seen: list[Any] = []
    for v in levels:
        if v not in seen:
            seen.append(v)
    if declared:
        return [v for v in declared if v in seen] + [v for v in seen if v not in declared]
    if all(_is_number(v) for v in seen):
        return sorted(seen)
    return seen


def curves(rows: Sequence[dict], protocol: str, metric: str, parameters: dict[str, dict] | None = None,
           factor: float | None = None, criterion: Any = None) -> dict[str, list[Curve]]:
    """``{parameter: [Curve per estimator label]}`` of an ``oat`` protocol; each run
    judged by ``criterion`` (default: factor ``factor`` or 2 x the label's unperturbed
    run), by the card's own :func:`~vio_gym.metrics.tolerance.judge_parameter`."""
    from vio_gym.metrics.tolerance import Criterion, judge_parameter

    criterion = criterion or Criterion(factor=factor or 2.0)
    parameters = parameters or {}
    groups: dict[tuple[str, str], dict[Any, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r.get("protocol") != protocol or r.get("status") == "error" or r.get("parameter") is None:
            continue
        groups[(r["parameter"], r["label"])][_key(r.get("level"))].append(r)
    out: dict[str, list[Curve]] = defaultdict(list)
    for (par, label), by_level in groups.items():
        declared = parameters.get(par, {}).get("levels")
        levels = level_order(by_level, [_key(v) for v in declared] if declared else None)
        c = Curve(label, par, levels, [], [], [], [], criterion=criterion)
        mine = [r for lv in levels for r in by_level[lv]]
        nominal = guess_nominal(declared or levels, parameters.get(par, {}).get("nominal"))
        own = [r for r in rows if r.get("label") == label and r.get("status") != "error"]
        passed = {id(r): v.passed for r, v in zip(mine, judge_parameter(mine, nominal, criterion, reference=own))}
        for lv in levels:
            rs = by_level[lv]
            vals = [metric_value(r, metric) for r in rs]
            kinds = [outcome(r) for r in rs]
            counted = [v for v, k in zip(vals, kinds) if k == "ok" or metric in FAILURE_AWARE_METRICS]
            m, s = _nanstats(counted)
            c.mean.append(m)
            c.std.append(s)
            c.n.append(len(rs))
            c.n_failed.append(sum(r["status"] == "failed" for r in rs))
            c.n_never.append(sum(k == "never initialised" for k in kinds))
            c.n_silent.append(sum(r.get("status") == "ok" and r.get("silent_divergence") is True for r in rs))
            c.n_over.append(sum(r.get("status") == "ok" and r.get("silent_divergence") is not True
                                and not passed[id(r)] for r in rs))
            c.values.append(vals)
            c.failed_values.append([v for v, r in zip(vals, rs) if r["status"] == "failed"])
            c.outcomes.append(kinds)
            c.run_ids.append([str(r.get("run_id")) for r in rs])
        out[par].append(c)
    for par in out:
        out[par].sort(key=lambda c: c.label)
    return dict(out)


def _key(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def baselines(rows: Sequence[dict], metric: str) -> dict[tuple[str, str, int], float]:
    """Metric of the unperturbed run per (sequence, label, seed)."""
    out = {}
    for r in rows:
        if r.get("protocol") == "baseline" and r.get("status") != "error":
            out[(r["sequence"], r["label"], r["seed"])] = metric_value(r, metric)
    return out


def relative(rows: Sequence[dict], metric: str) -> list[float]:
    """Relative RMSE of every row (NaN where the baseline run is missing)."""
    from vio_gym.metrics import relative_rmse

    base = baselines(rows, metric)
    out = []
    for r in rows:
        b = base.get((r["sequence"], r["label"], r["seed"]))
        out.append(float("nan") if b is None else relative_rmse(metric_value(r, metric), b))
    return out


def guess_nominal(levels: Sequence[Any], declared: Any = None) -> float | None:
    """The unperturbed level: declared, else 0 or 1 if present, else the middle level."""
    if _is_number(declared):
        return float(declared)
    nums = sorted(float(v) for v in levels if _is_number(v))
    if not nums:
        return None
    for cand in (0.0, 1.0):
        if cand in nums:
            return cand
    return nums[len(nums) // 2]


@dataclass
class ThresholdRow:
    label: str
    parameter: str
    nominal: float | None
    lower: float | None
    upper: float | None
    lower_bracket: tuple
    upper_bracket: tuple
    nominal_failed: bool
    n_runs: int
    n_failed: int
    coverage_mean: float
    coverage_min: float
    rel_rmse_max: float
    rel_rmse_max_level: Any


def summary_rows(
    rows: Sequence[dict],
    protocol: str,
    metric: str,
    parameters: dict[str, dict] | None = None,
    factor: float | None = None,
    criterion: Any = None,
) -> list[ThresholdRow]:
    """Failure threshold (with brackets), coverage and worst relative RMSE per
    estimator label and parameter of an ``oat`` protocol. A run fails unless it is
    tolerated by the one criterion of card, report and gate
    (:mod:`vio_gym.metrics.tolerance`: ``criterion``, default factor ``factor`` or 2 x the
    unperturbed run of its label), by the same function the card reads its intervals with."""
    from vio_gym.metrics.tolerance import Criterion, judge_parameter, parameter_threshold

    criterion = criterion or Criterion(factor=factor or 2.0)
    parameters = parameters or {}
    rel_all = relative(rows, metric)
    groups: dict[tuple[str, str], list[tuple[dict, float]]] = defaultdict(list)
    for r, rel in zip(rows, rel_all):
        if r.get("protocol") == protocol and r.get("status") != "error" and r.get("parameter") is not None:
            groups[(r["label"], r["parameter"])].append((r, rel))
    out = []
    for (label, par), items in sorted(groups.items()):
        info = parameters.get(par, {})
        levels = [r.get("level") for r, _ in items]
        nominal = guess_nominal(info.get("levels") or levels, info.get("nominal"))
        numeric = nominal is not None and all(_is_number(v) for v in levels)
        mine = [r for r, _ in items]
        own = [r for r in rows if r.get("label") == label and r.get("status") != "error"]
        verdicts = judge_parameter(mine, nominal, criterion, reference=own)
        failed = [not v.passed for v in verdicts]
        th = parameter_threshold(verdicts, nominal) if numeric else None
        cov = [float(r["coverage"]) for r, _ in items if _is_number(r.get("coverage"))]
        # worst relative RMSE: of the per-level mean over seeds
        by_level: dict[Any, list[float]] = defaultdict(list)
        for (r, rel) in items:
            if math.isfinite(rel):
                by_level[_key(r.get("level"))].append(rel)
        worst_level, worst = None, float("nan")
        for lv, vals in by_level.items():
            m = float(np.mean(vals))
            if not math.isfinite(worst) or m > worst:
                worst_level, worst = lv, m
        out.append(
            ThresholdRow(
                label=label,
                parameter=par,
                nominal=nominal,
                lower=None if th is None else th.lower,
                upper=None if th is None else th.upper,
                lower_bracket=(None, None) if th is None else tuple(th.lower_bracket),
                upper_bracket=(None, None) if th is None else tuple(th.upper_bracket),
                nominal_failed=False if th is None else th.nominal_failed,
                n_runs=len(items),
                n_failed=sum(failed),
                coverage_mean=float(np.mean(cov)) if cov else float("nan"),
                coverage_min=float(np.min(cov)) if cov else float("nan"),
                rel_rmse_max=worst,
                rel_rmse_max_level=worst_level,
            )
        )
    return out


@dataclass
class Heatmap:
    """Mean metric over seeds on a two-axis grid, for one estimator label."""

    label: str
    row_axis: str
    col_axis: str
    row_levels: list[Any]
    col_levels: list[Any]
    mean: np.ndarray  # (rows, cols), NaN where no run
    failed: np.ndarray  # (rows, cols) number of failed runs
    n: np.ndarray  # (rows, cols) number of runs
    never: np.ndarray | None = None  # (rows, cols) failed runs that never initialised
    silent: np.ndarray | None = None  # (rows, cols) ok runs that silently diverged
    #: (rows, cols) runs the card's criterion does not tolerate (failed, silently
    #: diverged or above its bound): the cells the card calls failed
    not_tolerated: np.ndarray | None = None
    criterion: Any = None


def heatmaps(rows: Sequence[dict], protocol: str, metric: str, axes: Sequence[tuple[str, Sequence[Any]]],
             factor: float | None = None, criterion: Any = None) -> list[Heatmap]:
    """One :class:`Heatmap` per estimator label of a two-axis ``grid`` protocol; every run
    judged by ``criterion`` (default: factor ``factor`` or 2 x the label's unperturbed
    run) by :func:`~vio_gym.metrics.tolerance.judge_runs`, as the card's envelope is."""
    from vio_gym.metrics.tolerance import Criterion, NominalRmse, judge

    criterion = criterion or Criterion(factor=factor or 2.0)
    if len(axes) != 2:
        return []
    (ra, rl), (ca, cl) = axes
    rl, cl = list(rl), list(cl)
    by_label: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        if r.get("protocol") == protocol and r.get("status") != "error" and isinstance(r.get("axes"), dict):
            by_label[r["label"]].append(r)
    out = []
    for label, rs in sorted(by_label.items()):
        vals: dict[tuple[int, int], list[float]] = defaultdict(list)
        fails: dict[tuple[int, int], int] = defaultdict(int)
        nevers: dict[tuple[int, int], int] = defaultdict(int)
        silents: dict[tuple[int, int], int] = defaultdict(int)
        bad: dict[tuple[int, int], int] = defaultdict(int)
        own = [r for r in rows if r.get("label") == label and r.get("status") != "error"]
        nominal = NominalRmse(own)  # judge_runs' bound, run by run (a grid's run ids are unique in a store)
        for r in rs:
            a = r["axes"]
            if a.get(ra) not in rl or a.get(ca) not in cl:
                continue
            ij = (rl.index(a[ra]), cl.index(a[ca]))
            kind = outcome(r)
            if kind == "ok" or metric in FAILURE_AWARE_METRICS:
                vals[ij].append(metric_value(r, metric))
            else:
                vals[ij].append(math.nan)
            fails[ij] += r["status"] == "failed"
            nevers[ij] += kind == "never initialised"
            # a diverged run (declared or silent; since issue 27 a failure by default) or an OK
            # run flagged by the old rule: the cell is marked diverged
            silents[ij] += r.get("diverged") is True or (r["status"] == "ok" and r.get("silent_divergence") is True)
            bad[ij] += not judge(r, nominal.bound(r["sequence"], r["seed"], criterion)).passed
        mean = np.full((len(rl), len(cl)), np.nan)
        failed = np.zeros((len(rl), len(cl)), dtype=int)
        never = np.zeros((len(rl), len(cl)), dtype=int)
        silent = np.zeros((len(rl), len(cl)), dtype=int)
        n = np.zeros((len(rl), len(cl)), dtype=int)
        untol = np.zeros((len(rl), len(cl)), dtype=int)
        for ij, v in vals.items():
            mean[ij] = _nanstats(v)[0]
            failed[ij] = fails[ij]
            never[ij] = nevers[ij]
            silent[ij] = silents[ij]
            untol[ij] = bad[ij]
            n[ij] = len(v)
        out.append(Heatmap(label, ra, ca, rl, cl, mean, failed, n, never, silent, untol, criterion))
    return out


def worst_runs(rows: Sequence[dict], protocol: str, metric: str, factor: float | None = None,
               criterion: Any = None) -> dict[tuple[str, str], dict]:
    """The worst run per (label, parameter) of a protocol: a failed run before any run
    that did not fail, then a run the card's ``criterion`` does not tolerate (default:
    factor ``factor`` or 2 x the label's unperturbed run), and among those of the same
    kind the largest metric (a run with no value, such as a crash, counts as the
    largest). Harness errors are not runs of the estimator and never appear. Each row
    returned is a copy with the card's verdict on it: ``tolerated`` (bool), ``not_tolerated_why``
    and ``tolerance_bound`` (the RMSE bound, m; NaN without one)."""
    from vio_gym.metrics.tolerance import Criterion, judge_parameter

    criterion = criterion or Criterion(factor=factor or 2.0)
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        if r.get("protocol") != protocol or r.get("status") == "error" or r.get("parameter") is None:
            continue
        groups[(r["label"], r["parameter"])].append(r)
    out: dict[tuple[str, str], dict] = {}
    for key, rs in groups.items():
        own = [r for r in rows if r.get("label") == key[0] and r.get("status") != "error"]
        nominal = guess_nominal([r.get("level") for r in rs])
        judged = []
        for r, v in zip(rs, judge_parameter(rs, nominal, criterion, reference=own)):
            judged.append(dict(r, tolerated=v.passed, not_tolerated_why=v.why, tolerance_bound=v.bound))

        def rank(r: dict) -> tuple[bool, bool, float]:
            v = metric_value(r, metric)
            return r.get("status") == "failed", not r["tolerated"], v if math.isfinite(v) else math.inf

        out[key] = max(judged, key=rank)  # the first of equals, in the rows' order
    return out
