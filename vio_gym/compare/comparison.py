"""Compare two results folders run by run: did NEW make the estimator worse?

Runs of BASE and NEW are paired on everything but the estimator: the sequence and its
options, the perturbation stack, the protocol tags (parameter and level, grid axes) and,
when both folders ran the same seeds (the gate's usual case: one scenario, two commits),
the seed. When the seeds differ (a sweep against itself with other seeds), a run of one
seed is no partner of a run of another: every point of a seed shares that seed's noise
and perturbation directions, so the seed is the unit -- per seed, the median log error
and the fraction of failed runs over the common points, BASE's seeds against NEW's by
Mann-Whitney U. Harness errors are never paired; they are counted.

Identical runs count once in every test: a point where the seed changed nothing on either
side is one pair, not one per seed, and the unperturbed run -- the baseline, and every
one-at-a-time parameter at its identity level (f x1, c_p 0 px, R_IC 0 deg) -- enters the
pooled test once per seed, however many parameters carry a copy of it.

Every run of *both* folders is judged by one criterion
(:mod:`vio_gym.metrics.tolerance`): relative to BASE's unperturbed runs, or absolute.
Per parameter (one ``oat`` parameter, a grid protocol, the unperturbed runs) and pooled:

- accuracy: the paired log ratios ln(NEW / BASE) of the metric, Wilcoxon's signed-rank
  test (two-sided), the median ratio and a bootstrap interval; and two one-sided tests
  (TOST) that the ratios lie within ``1 ± tolerance``;
- robustness: pairs tolerated in BASE and not in NEW (new failures) against the reverse
  (fixed): an exact sign test; and an exact binomial test that the rate of new failures
  is below ``failure_margin``. The tolerated intervals of both (threshold shifts) beside.

Verdicts, per parameter:

- ``worse``: the failure-count test or the accuracy test rejects at ``alpha`` after
  Holm's correction over the parameters and the pooled test (accuracy: and the median
  ratio exceeds ``1 + tolerance``);
- ``better``: symmetrically;
- ``same``: *shown*: both equivalence tests reject at ``equivalence_alpha`` (or every
  pair is identical, value and outcome);
- ``inconclusive``: neither; the result says which seeds or levels would decide it.

The comparison is ``worse`` if a parameter or the pooled test is; else ``inconclusive``
if a parameter is (a claim of "same" over all parameters needs each one shown: the
intersection-union principle, no correction needed); else ``better`` if one is; else ``same``.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_gym.compare.statistics import (
    RatioTest,
    equivalence_test,
    failure_equivalence_test,
    holm,
    ratio_test,
    sign_test,
)
from vio_gym.errors import ComparisonError
from vio_gym.metrics.tolerance import Criterion, RunVerdict, judge_runs
from vio_gym.report.analysis import guess_nominal, metric_value
from vio_gym.report.labels import LevelAxis, format_number, plan_axes
from vio_gym.sweep.store import ResultStore

VERDICTS = ("better", "same", "worse", "inconclusive")
#: The exit code of ``vio-gym compare`` per overall verdict (2: the folders cannot be compared).
EXIT_CODES = {"same": 0, "better": 0, "worse": 1, "inconclusive": 3}


@dataclass(frozen=True)
class CellDiff:
    """One paired point: BASE and NEW's metric (median over the seeds paired) and outcome.

    ``unperturbed``: the point is the unperturbed run (the baseline, or a one-at-a-time
    parameter at its identity level), which the pooled test counts once per seed.
    """

    group: str
    point: str
    seeds_base: tuple[int, ...]
    seeds_new: tuple[int, ...]
    base: float
    new: float
    base_ok: bool
    new_ok: bool
    base_why: str
    new_why: str
    run_ids_base: tuple[str, ...] = ()
    run_ids_new: tuple[str, ...] = ()
    unperturbed: bool = False

    @property
    def ratio(self) -> float:
        if not (math.isfinite(self.base) and math.isfinite(self.new)) or self.base <= 0:
            return math.nan
        return self.new / self.base


@dataclass(frozen=True)
class Shift:
    """The tolerated interval of one side of a parameter in BASE and in NEW (levels)."""

    side: str
    base_tolerated: float | None
    base_failing: float | None
    new_tolerated: float | None
    new_failing: float | None

    @property
    def moved(self) -> str:
        """``inward`` (NEW fails nearer nominal), ``outward`` or ``none``."""
        b, n = self.base_failing, self.new_failing
        if b == n:
            return "none"
        if b is None:
            return "inward"
        if n is None:
            return "outward"
        return "inward" if ((n < b) if self.side == "above" else (n > b)) else "outward"


@dataclass(frozen=True)
class GroupResult:
    """The verdict on one parameter (or the pooled one, ``group == "overall"``).

    Attributes:
        p_accuracy, p_worse, p_better: Holm-adjusted p-values of the accuracy test and
            of the one-sided failure-count tests.
        p_equivalent: TOST p that the error ratio lies within the tolerance (not adjusted).
        p_failures_within: exact p that the rate of new failures is below the margin
            (not adjusted).
        decide: for an ``inconclusive`` verdict, the seeds or levels that would decide it.
        units: how many seeds (or levels, when the seeds are copies) the group has.
    """

    group: str
    title: str
    pairs: int
    accuracy: RatioTest
    p_accuracy: float
    new_failures: tuple[str, ...]
    fixed: tuple[str, ...]
    p_worse: float
    p_better: float
    shifts: tuple[Shift, ...]
    verdict: str
    why: str
    axis: LevelAxis | None = None
    p_equivalent: float = 1.0
    p_failures_within: float = 1.0
    decide: str = ""
    units: str = ""


@dataclass(frozen=True)
class Comparison:
    """BASE's estimator ``base_label`` against NEW's ``new_label``."""

    base: str
    new: str
    base_label: str
    new_label: str
    metric: str
    alpha: float
    tolerance: float
    pairing: str
    groups: tuple[GroupResult, ...]
    overall: GroupResult
    cells: tuple[CellDiff, ...]
    unpaired_base: int
    unpaired_new: int
    errors_base: int
    errors_new: int
    equivalence_alpha: float = 0.05
    failure_margin: float = 0.2
    copies: int = 0  # pairs left out of the pooled test as copies of the unperturbed run

    @property
    def verdict(self) -> str:
        return self.overall.verdict


@dataclass(frozen=True)
class ComparisonReport:
    """Every estimator pair compared; ``exit_code`` 1 if any is worse, 3 if none is worse
    and any is inconclusive, else 0."""

    comparisons: tuple[Comparison, ...]
    settings: Mapping[str, Any] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        vs = [c.verdict for c in self.comparisons]
        for v in ("worse", "inconclusive", "better"):
            if v in vs:
                return v
        return "same"

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.verdict]


def _canon(v: Any) -> str:
    return json.dumps(v, sort_keys=True, separators=(",", ":"), default=str)


def _point_key(spec: Mapping[str, Any]) -> str:
    """Everything of a run but the estimator and the seed."""
    tags = {k: v for k, v in (spec.get("tags") or {}).items() if k != "label"}
    return _canon({"sequence": spec["sequence"], "options": spec.get("sequence_options") or {},
                   "perturbations": spec.get("perturbations") or [], "tags": tags})


def _group_of(row: Mapping[str, Any]) -> str:
    if row.get("protocol") == "baseline":
        return "baseline"
    if isinstance(row.get("axes"), dict):
        return str(row.get("protocol"))
    return f"{row.get('protocol')}/{row.get('parameter')}"


def _point_text(row: Mapping[str, Any], axes: Mapping[str, Mapping[str, LevelAxis]]) -> str:
    proto = str(row.get("protocol"))
    if proto == "baseline":
        return f"unperturbed ({row.get('sequence')})"
    if isinstance(row.get("axes"), dict):
        ax = axes.get(proto, {})
        order = [k for k in ax if k in row["axes"]] + [k for k in row["axes"] if k not in ax]
        return ", ".join(f"{(ax[k].symbol.split(' =')[0] or k) if k in ax else k} = "
                         f"{ax[k].value_text(row['axes'][k]) if k in ax else row['axes'][k]}" for k in order)
    ax = axes.get(proto, {}).get(str(row.get("parameter")))
    level = row.get("level")
    return (ax.value_text(level) if ax else f"{row.get('parameter')}={level}")


class _Folder:
    """One side of the comparison, read once."""

    def __init__(self, path: str | Path, criterion: Criterion, metric: str) -> None:
        self.path = Path(path)
        with ResultStore(self.path) as store:
            self.plan = store.plan()
            self.rows = store.rows()
        if not self.rows:
            raise ComparisonError("no finished runs to compare", file=self.path)
        self.specs = {r["run_id"]: r["spec"] for r in self.plan.get("runs", [])}
        self.axes = plan_axes(self.plan)
        self.summary = self.plan.get("scenario", {}) or {}
        self.criterion = criterion
        self.metric = metric

    def labels(self) -> list[str]:
        return sorted({r["label"] for r in self.rows})

    def runs_of(self, label: str) -> tuple[list[dict], int]:
        mine = [r for r in self.rows if r["label"] == label]
        return [r for r in mine if r["status"] != "error"], sum(r["status"] == "error" for r in mine)


def _pair_labels(base: _Folder, new: _Folder, base_label: str | None, new_label: str | None) -> list[tuple[str, str]]:
    bl, nl = base.labels(), new.labels()
    if base_label or new_label:
        b = base_label or (bl[0] if len(bl) == 1 else None)
        n = new_label or (nl[0] if len(nl) == 1 else None)
        if b not in bl:
            raise ComparisonError(f"no estimator {b!r} in BASE (it has {', '.join(bl)})", file=base.path,
                                  field="--base-label")
        if n not in nl:
            raise ComparisonError(f"no estimator {n!r} in NEW (it has {', '.join(nl)})", file=new.path,
                                  field="--new-label")
        return [(b, n)]
    if bl == nl:
        return [(lb, lb) for lb in bl]
    if len(bl) == 1 and len(nl) == 1:
        return [(bl[0], nl[0])]
    raise ComparisonError(f"BASE has estimators {', '.join(bl)} and NEW has {', '.join(nl)}: say which to pair "
                          "with --base-label and --new-label (or --label for one in both)", field="--label")


def compare(
    base: str | Path,
    new: str | Path,
    *,
    base_label: str | None = None,
    new_label: str | None = None,
    metric: str | None = None,
    alpha: float = 0.01,
    tolerance: float = 0.10,
    criterion: Criterion | None = None,
    floor: float = 0.001,
    equivalence_alpha: float = 0.05,
    failure_margin: float = 0.2,
) -> ComparisonReport:
    """Compare results folder ``new`` against ``base`` (see the module docstring).

    Args:
        base, new: results folders of ``vio-gym sweep``.
        base_label, new_label: which estimator of each to compare (default: the same
            labels in both, or the only one of each).
        metric: the error metric of the accuracy test (default: BASE's scenario metric).
        alpha: the family-wise level of the tests (Holm over the parameters and the pooled test).
        tolerance: the relative change of the median ratio that counts (0.10: 10 %); also
            the margin of the accuracy equivalence test.
        criterion: when a run is tolerated (:mod:`vio_gym.metrics.tolerance`; default
            factor 2 x BASE's unperturbed run, floor 1 mm); NEW's runs are held to BASE's
            nominal, never to their own.
        floor: values below this (m) count as this in the ratios.
        equivalence_alpha: the level of the equivalence tests behind ``same``.
        failure_margin: the rate of new failures (fraction of the pairs) that ``same``
            must show is not reached.

    Raises:
        ComparisonError: the folders cannot be compared (nothing pairs, different failure
            rules or ground-truth pairing, unknown labels), saying why.
    """
    from vio_gym.errors import VioGymError

    if not (0.0 < alpha < 1.0):
        raise VioGymError(f"must be between 0 and 1, got {alpha!r}", field="--alpha")
    if not (tolerance >= 0.0 and math.isfinite(tolerance)):
        raise VioGymError(f"must be a finite number >= 0, got {tolerance!r}", field="--tolerance")
    if not (0.0 < equivalence_alpha < 1.0):
        raise VioGymError(f"must be between 0 and 1, got {equivalence_alpha!r}", field="--equivalence-alpha")
    if not (0.0 < failure_margin < 1.0):
        raise VioGymError(f"must be between 0 and 1, got {failure_margin!r}", field="--failure-margin")
    if not (floor > 0.0 and math.isfinite(floor)):
        raise VioGymError(f"must be a finite number > 0 (metres), got {floor!r}", field="--floor")
    criterion = criterion or Criterion()
    if criterion.max_error is None and not criterion.reference:
        from dataclasses import replace

        criterion = replace(criterion, reference="BASE's")
    criterion.check()
    b = _Folder(base, criterion, metric or "")
    metric = metric or b.summary.get("metric") or "penalised_rmse"
    if metric not in ("penalised_rmse", "ate_rmse", "final_ate_rmse"):
        raise VioGymError(f"unknown metric {metric!r}; choose penalised_rmse, ate_rmse or final_ate_rmse",
                          field="--metric")
    n = _Folder(new, criterion, metric)
    out = []
    for bl, nl in _pair_labels(b, n, base_label, new_label):
        out.append(_compare_labels(b, n, bl, nl, metric, _Settings(alpha, tolerance, floor, equivalence_alpha,
                                                                   failure_margin)))
    settings = {"alpha": alpha, "tolerance": tolerance, "metric": metric, "criterion": criterion.describe(),
                "criterion_kind": criterion.kind, "floor": floor, "equivalence_alpha": equivalence_alpha,
                "failure_margin": failure_margin}
    return ComparisonReport(tuple(out), settings)


def _check_same_rules(pairs: Sequence[tuple[dict, dict]], b: _Folder, n: _Folder) -> None:
    from vio_gym.env.failure import FailureRule
    from vio_gym.metrics.association import GroundTruthAssociation

    seen = set()
    for rb, rn in pairs:
        sb, sn = b.specs.get(rb["run_id"], {}), n.specs.get(rn["run_id"], {})
        key = (_canon(sb.get("failure_rule")), _canon(sn.get("failure_rule")), _canon(sb.get("ground_truth")),
               _canon(sn.get("ground_truth")))
        if key in seen:
            continue
        seen.add(key)
        fb, fn = FailureRule.from_dict(sb.get("failure_rule")), FailureRule.from_dict(sn.get("failure_rule"))
        if fb != fn:
            diff = {k: (v, fn.to_dict()[k]) for k, v in fb.to_dict().items() if fn.to_dict()[k] != v}
            what = "; ".join(f"{k}: {x} in BASE, {y} in NEW" for k, (x, y) in diff.items())
            raise ComparisonError(f"not comparable: the failure rules differ ({what}); a run failing in one "
                                  "would not fail in the other", field="failure_rule")
        gb = GroundTruthAssociation.from_any(sb.get("ground_truth") or None).to_dict()
        gn = GroundTruthAssociation.from_any(sn.get("ground_truth") or None).to_dict()
        if gb != gn:
            raise ComparisonError(f"not comparable: the ground truth is paired differently ({gb} in BASE, "
                                  f"{gn} in NEW)", field="ground_truth")


@dataclass(frozen=True)
class _Settings:
    alpha: float
    tolerance: float
    floor: float
    equivalence_alpha: float
    failure_margin: float


@dataclass(frozen=True)
class _Raw:
    """A group's tests before Holm's correction."""

    accuracy: RatioTest
    p_worse: float
    p_better: float
    p_equivalent: float
    p_failures_within: float


def _unperturbed(row: Mapping[str, Any], spec: Mapping[str, Any], axes: Mapping[str, Mapping[str, LevelAxis]]) -> bool:
    """True for the unperturbed run: the baseline, or a one-at-a-time parameter at its
    identity level (a linear level 0 -- R_IC 0°, c_p 0 px -- or a scale 1 -- f ×1; never
    a log10 level, whose x = 0 is a perturbation of its base size)."""
    if row.get("protocol") == "baseline":
        return True
    if isinstance(row.get("axes"), dict) or row.get("parameter") is None:
        return False
    ax = axes.get(str(row.get("protocol")), {}).get(str(row.get("parameter")))
    level = row.get("level")
    if ax is None or not ax.perturbation or not isinstance(level, (int, float)) or isinstance(level, bool):
        return False
    if len(spec.get("perturbations") or ()) > 1:
        return False
    return (ax.kind == "linear" and float(level) == 0.0) or (ax.kind == "scale" and float(level) == 1.0)


def _pooled(cells: Sequence[CellDiff]) -> tuple[list[CellDiff], int]:
    """The cells of the pooled test, identical runs once: the same runs (run ids), or the
    unperturbed run of the same seeds carried by several parameters."""
    seen: set[Any] = set()
    out = []
    for c in sorted(cells, key=lambda c: c.group != "baseline"):  # the baseline's own copy first
        key = ("unperturbed", c.seeds_base, c.seeds_new) if c.unperturbed else (c.run_ids_base, c.run_ids_new)
        if key in seen:
            continue
        seen.add(key)
        out.append(c)
    return out, len(cells) - len(out)


def _compare_labels(b: _Folder, n: _Folder, bl: str, nl: str, metric: str, st: _Settings) -> Comparison:
    rows_b, err_b = b.runs_of(bl)
    rows_n, err_n = n.runs_of(nl)
    # one criterion for both sides: NEW's runs are held to BASE's nominal (or the absolute bound)
    vb = judge_runs(rows_b, b.criterion, reference=rows_b)
    vn = judge_runs(rows_n, b.criterion, reference=rows_b)
    at_b: dict[str, list[dict]] = defaultdict(list)
    at_n: dict[str, list[dict]] = defaultdict(list)
    for r in rows_b:
        if r["run_id"] in b.specs:
            at_b[_point_key(b.specs[r["run_id"]])].append(r)
    for r in rows_n:
        if r["run_id"] in n.specs:
            at_n[_point_key(n.specs[r["run_id"]])].append(r)
    common = [k for k in at_b if k in at_n]
    if not common:
        raise ComparisonError(
            f"not comparable: no run of NEW ({nl}) is at a point BASE ({bl}) ran -- different sequences, sequence "
            "options or perturbation stacks", file=n.path)
    # the seeds each folder ran (harness errors included: a run lost to the harness leaves
    # its partner unpaired, it does not turn the comparison into one of other seeds)
    seeds_b = {r["seed"] for r in b.rows if r["label"] == bl}
    seeds_n = {r["seed"] for r in n.rows if r["label"] == nl}
    same_seeds = seeds_b == seeds_n
    pairs_for_rules = [(at_b[k][0], at_n[k][0]) for k in common]
    _check_same_rules(pairs_for_rules, b, n)
    cells: list[CellDiff] = []
    paired_b: set[str] = set()
    paired_n: set[str] = set()
    for k in common:
        rb_all, rn_all = at_b[k], at_n[k]
        group = _group_of(rb_all[0])
        unpert = _unperturbed(rb_all[0], b.specs[rb_all[0]["run_id"]], b.axes)
        if same_seeds:
            by_seed = {r["seed"]: r for r in rn_all}
            pairs = [(rb, by_seed[rb["seed"]]) for rb in sorted(rb_all, key=lambda r: r["seed"])
                     if rb["seed"] in by_seed]
            paired_b.update(rb["run_id"] for rb, _ in pairs)
            paired_n.update(rn["run_id"] for _, rn in pairs)
            # seeds whose runs came out identical on both sides (value and outcome) are copies,
            # not replicates: one pair. The seed changed nothing there -- an unperturbed run of a
            # deterministic estimator, a perturbation without direction, or a direction repeated
            # (axis "seed" is the seed modulo 3: seeds 0 and 3 perturb along the same axis)
            copies: dict[tuple, list[tuple[dict, dict]]] = defaultdict(list)
            for rb, rn in pairs:
                copies[(_content(rb, vb, metric), _content(rn, vn, metric))].append((rb, rn))
            for same in copies.values():
                cells.append(_cell(group, _point_text(same[0][0], b.axes), [p[0] for p in same],
                                   [p[1] for p in same], vb, vn, metric, unpert))
        else:
            cells.append(_cell(group, _point_text(rb_all[0], b.axes), rb_all, rn_all, vb, vn, metric, unpert))
            paired_b.update(r["run_id"] for r in rb_all)
            paired_n.update(r["run_id"] for r in rn_all)
    by_group: dict[str, list[CellDiff]] = defaultdict(list)
    for c in cells:
        by_group[c.group].append(c)
    pooled, copies = _pooled(cells)
    if same_seeds:
        raw = {g: _tests(cs, st) for g, cs in by_group.items()}
        raw_all = _tests(pooled, st)
    else:
        raw = {g: _seed_tests(g, common, at_b, at_n, vb, vn, metric, st, b) for g in by_group}
        raw_all = _seed_tests(None, common, at_b, at_n, vb, vn, metric, st, b)
    groups_sorted = sorted(by_group, key=lambda g: (g != "baseline", g))
    # one family: every parameter and the pooled test, Holm-adjusted together
    p_acc = holm([raw[g].accuracy.p for g in groups_sorted] + [raw_all.accuracy.p])
    p_w = holm([raw[g].p_worse for g in groups_sorted] + [raw_all.p_worse])
    p_bt = holm([raw[g].p_better for g in groups_sorted] + [raw_all.p_better])
    family = len(groups_sorted) + 1
    results = []
    for i, g in enumerate(groups_sorted):
        grid = b.axes.get(g, {}) if "/" not in g else {}
        results.append(_result(g, by_group[g], raw[g], p_acc[i], p_w[i], p_bt[i], st, family, same_seeds,
                               _shifts(g, rows_b, rows_n, vb, vn, b), _axis_of(g, b),
                               " × ".join(a.title for a in grid.values())))
    overall = _result("overall", pooled, raw_all, p_acc[-1], p_w[-1], p_bt[-1], st, family, same_seeds, ())
    overall = _overall(overall, results)
    return Comparison(
        base=str(b.path), new=str(n.path), base_label=bl, new_label=nl, metric=metric, alpha=st.alpha,
        tolerance=st.tolerance, pairing="seed" if same_seeds else "other seeds (the seed is the unit)",
        groups=tuple(results), overall=overall, cells=tuple(cells),
        unpaired_base=len(rows_b) - len(paired_b), unpaired_new=len(rows_n) - len(paired_n),
        errors_base=err_b, errors_new=err_n, equivalence_alpha=st.equivalence_alpha,
        failure_margin=st.failure_margin, copies=copies,
    )


def _overall(pooled: GroupResult, results: Sequence[GroupResult]) -> GroupResult:
    """The comparison's verdict: worse if a parameter or the pooled test is; else
    inconclusive if a parameter is; else better if one (or the pooled test) is; else same."""
    by = defaultdict(list)
    for r in results:
        by[r.verdict].append(r.title)
    if pooled.verdict == "worse" and not by["worse"]:
        return pooled
    if by["worse"]:
        why = f"worse on {', '.join(by['worse'])}" + (f" (pooled: {pooled.why})" if pooled.verdict == "worse" else "")
        return _replace(pooled, verdict="worse", why=why)
    if by["inconclusive"]:
        return _replace(pooled, verdict="inconclusive",
                        why=f"inconclusive on {', '.join(by['inconclusive'])}: neither a change nor the absence of "
                            "one is shown there", decide="; ".join(
                                f"{r.title}: {r.decide}" for r in results if r.verdict == "inconclusive"))
    if by["better"] or pooled.verdict == "better":
        why = f"better on {', '.join(by['better'])}" if by["better"] else pooled.why
        return _replace(pooled, verdict="better", why=why, decide="")
    return _replace(pooled, verdict="same", decide="",
                    why=("every parameter shown within the tolerance" if len(results) > 1 else pooled.why))


def _content(row: Mapping[str, Any], v: Mapping[str, RunVerdict], metric: str) -> tuple[str, bool, str]:
    """What a run came out as: its metric (exactly), whether it was tolerated, and why not."""
    verdict = v[row["run_id"]]
    return repr(metric_value(dict(row), metric)), verdict.passed, verdict.why


def _replace(r: GroupResult, **kw: Any) -> GroupResult:
    from dataclasses import replace

    return replace(r, **kw)


def _cell(group: str, point: str, rb: Sequence[dict], rn: Sequence[dict], vb: Mapping[str, RunVerdict],
          vn: Mapping[str, RunVerdict], metric: str, unperturbed: bool = False) -> CellDiff:
    def med(rows: Sequence[dict]) -> float:
        vals = [metric_value(r, metric) for r in rows]
        vals = [v for v in vals if math.isfinite(v)]
        return statistics.median(vals) if vals else math.nan

    def ok(rows: Sequence[dict], v: Mapping[str, RunVerdict]) -> tuple[bool, str]:
        bad = [v[r["run_id"]].why for r in rows if not v[r["run_id"]].passed]
        return not bad, "; ".join(sorted(set(bad)))

    bo, bw = ok(rb, vb)
    no, nw = ok(rn, vn)
    return CellDiff(group, point, tuple(sorted(r["seed"] for r in rb)), tuple(sorted(r["seed"] for r in rn)),
                    med(rb), med(rn), bo, no, bw, nw, tuple(sorted(str(r["run_id"]) for r in rb)),
                    tuple(sorted(str(r["run_id"]) for r in rn)), unperturbed)


def _tests(cells: Sequence[CellDiff], st: _Settings) -> _Raw:
    base, new = [c.base for c in cells], [c.new for c in cells]
    acc = ratio_test(base, new, floor=st.floor, alpha=st.alpha)
    worse = sum(c.base_ok and not c.new_ok for c in cells)
    better = sum(c.new_ok and not c.base_ok for c in cells)
    pw, pb = sign_test(worse, better)
    return _Raw(acc, pw, pb, equivalence_test(base, new, floor=st.floor, tolerance=st.tolerance),
                failure_equivalence_test(worse, len(cells), st.failure_margin))


def _seed_tests(group: str | None, common: Sequence[str], at_b: Mapping[str, list[dict]],
                at_n: Mapping[str, list[dict]], vb: Mapping[str, RunVerdict], vn: Mapping[str, RunVerdict],
                metric: str, st: _Settings, b: _Folder) -> _Raw:
    """The tests when the folders ran other seeds: per seed, the median log error and the
    fraction of failed runs over the group's common points; BASE's seeds against NEW's.
    The pooled test (``group`` None) takes the unperturbed run once per seed."""
    from vio_gym.compare.statistics import (
        rank_test_one_sided,
        seed_equivalence_test,
        seed_failure_equivalence_test,
        seed_test,
    )

    def per_seed(at: Mapping[str, list[dict]], v: Mapping[str, RunVerdict]) -> tuple[list[float], list[float]]:
        logs: dict[int, list[float]] = defaultdict(list)
        fails: dict[int, list[bool]] = defaultdict(list)
        for k in common:
            first = at_b[k][0]
            if group is not None and _group_of(first) != group:
                continue
            if group is None and _unperturbed(first, b.specs[first["run_id"]], b.axes) and \
                    first.get("protocol") != "baseline" and any(_group_of(at_b[j][0]) == "baseline" for j in common):
                continue  # a copy of the unperturbed run: the baseline's counts
            for r in at[k]:
                val = metric_value(r, metric)
                if math.isfinite(val):
                    logs[r["seed"]].append(math.log(max(val, st.floor)))
                fails[r["seed"]].append(not v[r["run_id"]].passed)
        seeds = sorted(fails)
        return ([statistics.median(logs[s]) if logs[s] else math.nan for s in seeds],
                [sum(fails[s]) / len(fails[s]) for s in seeds])

    lb, fb = per_seed(at_b, vb)
    ln, fn = per_seed(at_n, vn)
    acc = seed_test(lb, ln, alpha=st.alpha)
    pw, pbt = rank_test_one_sided(fb, fn)
    return _Raw(acc, pw, pbt, seed_equivalence_test(lb, ln, margin=math.log1p(st.tolerance)),
                seed_failure_equivalence_test(fb, fn, st.failure_margin))


def _decide(cells: Sequence[CellDiff], raw: _Raw, st: _Settings, family: int, same_seeds: bool,
            new_fail: int, fixed: int) -> tuple[str, str]:
    """What would decide an inconclusive group, in seeds (or levels, where the seeds are
    copies), and the unit counted. No p-values: counts only."""
    import numpy as np
    from scipy import stats

    from vio_gym.compare.statistics import equivalence_test as tost

    if not same_seeds:
        a = len({s for c in cells for s in c.seeds_base})
        k = 2
        while k < 200 and 2.0 / math.comb(2 * k, k) * family >= st.alpha:
            k += 1
        e = 2
        while e < 200 and 1.0 / math.comb(2 * e, e) >= st.equivalence_alpha:
            e += 1
        return (f"with other seeds the seed is the unit: a change can be shown with at least {k} seeds on each "
                f"side, the absence of one with at least {e} (now {a} and "
                f"{len({s for c in cells for s in c.seeds_new})})"), "seeds"
    seeds = max(1, len({s for c in cells for s in c.seeds_base}))
    points = max(1, len({c.point for c in cells}))
    # seeds that came out identical were merged: most points have fewer distinct runs than seeds
    per_point: dict[str, int] = defaultdict(int)
    for c in cells:
        per_point[c.point] += 1
    copies = 2 * sum(k < seeds for k in per_point.values()) > points
    if copies and len(cells) == 1:
        return (f"one experiment: its {seeds} seed{'s' if seeds > 1 else ''} came out identical (copies), so more "
                "seeds do not decide here; the parameters' tests and the pooled test carry this run"), ""
    unit = "levels" if copies else "seeds"
    units = points if copies else seeds
    n = len(cells)
    parts = []
    # worse / better by the failure count, if further units fail like these
    for kind, k_for, k_against in (("worse", new_fail, fixed), ("better", fixed, new_fail)):
        if k_for <= k_against:
            continue
        for u in range(units + 1, 50 * units + 1):
            kf, ka = round(k_for * u / units), round(k_against * u / units)
            p = float(stats.binomtest(kf, kf + ka, 0.5, alternative="greater").pvalue) if kf + ka else 1.0
            if p * family < st.alpha:
                parts.append(f"`{kind}` by the failure count with about {u} {unit} failing like these (now {units}: "
                             f"{k_for} {'new failures' if kind == 'worse' else 'fixed'} against {k_against})")
                break
        else:
            parts.append(f"no number of {unit} at this rate makes the failure count significant")
    # same: both equivalence tests, if further units behave like these
    ratios = [(c.base, c.new) for c in cells]
    rate = new_fail / n if n else 0.0
    lo, hi = 1.0 / (1.0 + st.tolerance), 1.0 + st.tolerance
    if rate >= st.failure_margin:
        parts.append(f"`same` is out of reach: {new_fail} of {n} pairs fail only in NEW, above the "
                     f"{st.failure_margin * 100:g} % margin")
    elif not (lo < raw.accuracy.median_ratio < hi):
        parts.append(f"`same` is out of reach: the median error ratio {format_number(raw.accuracy.median_ratio)} "
                     f"is outside the ±{st.tolerance * 100:g} % tolerance")
    else:
        for u in range(units + 1, 50 * units + 1):
            reps = u / units
            m = max(n, round(n * reps))
            idx = np.resize(np.arange(n), m)
            pe = tost([ratios[i][0] for i in idx], [ratios[i][1] for i in idx], floor=st.floor,
                      tolerance=st.tolerance)
            pf = failure_equivalence_test(round(new_fail * reps), m, st.failure_margin)
            if pe < st.equivalence_alpha and pf < st.equivalence_alpha:
                parts.append(f"`same` with about {u} {unit} behaving like these (now {units})")
                break
        else:
            parts.append(f"`same` needs more than {50 * units} {unit} at this spread")
    if copies:
        parts.append(f"its {seeds} seeds give {len(cells) / points:.3g} distinct runs per point, the others are copies "
                     "(the seed changes nothing there, or a direction repeats: axis 'seed' is the seed modulo 3): "
                     "more levels decide, or directions that differ per seed (axis 'random'); more seeds add copies")
    return "; ".join(parts), unit


def _result(group: str, cells: Sequence[CellDiff], raw: _Raw, p_acc: float, p_worse: float,
            p_better: float, st: _Settings, family: int, same_seeds: bool, shifts: Sequence[Shift],
            axis: LevelAxis | None = None, grid_title: str = "") -> GroupResult:
    acc = raw.accuracy
    new_fail = tuple(f"{c.point} (seeds {','.join(map(str, c.seeds_new))}): {c.new_why}" for c in cells
                     if c.base_ok and not c.new_ok)
    fixed = tuple(f"{c.point} (seeds {','.join(map(str, c.seeds_base))}): was {c.base_why}" for c in cells
                  if c.new_ok and not c.base_ok)
    alpha, tolerance = st.alpha, st.tolerance
    reasons_w, reasons_b = [], []
    rob = "sign test" if acc.test.startswith("Wilcoxon") else "Mann-Whitney U on per-seed failure fractions"
    if p_worse < alpha:
        reasons_w.append(f"{len(new_fail)} new failures against {len(fixed)} fixed ({rob}, Holm p = {p_worse:.3g})")
    if p_acc < alpha and acc.median_ratio > 1.0 + tolerance:
        reasons_w.append(f"error × {acc.median_ratio:.3g} ({acc.test}, Holm p = {p_acc:.3g})")
    if p_better < alpha:
        reasons_b.append(f"{len(fixed)} fixed failures against {len(new_fail)} new ({rob}, Holm p = {p_better:.3g})")
    if p_acc < alpha and acc.median_ratio < 1.0 / (1.0 + tolerance):
        reasons_b.append(f"error × {acc.median_ratio:.3g} ({acc.test}, Holm p = {p_acc:.3g})")
    decide, unit = "", ""
    identical = bool(cells) and all(c.base == c.new and c.base_ok == c.new_ok for c in cells)
    equivalent = raw.p_equivalent < st.equivalence_alpha and raw.p_failures_within < st.equivalence_alpha
    if reasons_w:
        verdict, why = "worse", "; ".join(reasons_w)
    elif reasons_b:
        verdict, why = "better", "; ".join(reasons_b)
    elif identical:
        verdict, why = "same", f"identical errors and outcomes on all {len(cells)} pairs"
    elif equivalent:
        verdict = "same"
        why = (f"shown within the tolerance: error × {format_number(acc.median_ratio)} within ±{tolerance * 100:g} % "
               f"(TOST p = {raw.p_equivalent:.3g}); {len(new_fail)} new failures in {len(cells)} pairs, below "
               f"the {st.failure_margin * 100:g} % margin (exact p = {raw.p_failures_within:.3g})")
    else:
        verdict = "inconclusive"
        bits = [f"error × {format_number(acc.median_ratio)}"]
        if new_fail or fixed:
            bits.append(f"{len(new_fail)} new failures, {len(fixed)} fixed")
        why = (f"neither a change nor its absence is shown ({', '.join(bits)}; {len(cells)} pairs): no test "
               f"rejects at α = {alpha:g} after Holm, and the equivalence tests do not reject at "
               f"{st.equivalence_alpha:g}")
        decide, unit = _decide(cells, raw, st, family, same_seeds, len(new_fail), len(fixed))
    title = axis.title if axis is not None else ("unperturbed runs" if group == "baseline" else group)
    if grid_title:
        title = grid_title
    return GroupResult(group, title, len(cells), acc, p_acc, new_fail, fixed, p_worse, p_better, tuple(shifts),
                       verdict, why, axis, raw.p_equivalent, raw.p_failures_within, decide, unit)


def _axis_of(group: str, b: _Folder) -> LevelAxis | None:
    if "/" not in group:
        return None
    proto, par = group.split("/", 1)
    return b.axes.get(proto, {}).get(par)


def _shifts(group: str, rows_b: Sequence[dict], rows_n: Sequence[dict], vb: Mapping[str, RunVerdict],
            vn: Mapping[str, RunVerdict], b: _Folder) -> tuple[Shift, ...]:
    """The tolerated interval of each side of an ``oat`` parameter in both folders."""
    from vio_gym.metrics import failure_threshold

    if "/" not in group:
        return ()
    proto, par = group.split("/", 1)
    info = next((p for pr in b.summary.get("protocols", []) if pr.get("name") == proto
                 for p in pr.get("parameters", []) if p.get("name") == par), {})

    def interval(rows: Sequence[dict], v: Mapping[str, RunVerdict]):
        sel = [r for r in rows if r.get("protocol") == proto and r.get("parameter") == par]
        if not sel or not all(isinstance(r.get("level"), (int, float)) for r in sel):
            return None
        nom = guess_nominal(info.get("levels") or [r["level"] for r in sel], info.get("nominal"))
        if nom is None:
            return None
        return failure_threshold([float(r["level"]) for r in sel], [not v[r["run_id"]].passed for r in sel], nom)

    tb, tn = interval(rows_b, vb), interval(rows_n, vn)
    if tb is None or tn is None:
        return ()
    return (Shift("below", *tb.lower_bracket, *tn.lower_bracket), Shift("above", *tb.upper_bracket, *tn.upper_bracket))
