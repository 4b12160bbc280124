"""Compare two results folders run by run: did NEW make the estimator worse?

Runs of BASE and NEW are paired on everything but the estimator: the sequence and its
options, the perturbation stack, the protocol tags (parameter and level, grid axes) and,
when both folders ran the same seeds (the gate's usual case: one scenario, two commits),
the seed. When the seeds differ (a sweep against itself with other seeds), a run of one
seed is no partner of a run of another: every point of a seed shares that seed's noise
and perturbation directions, so the seed is the unit -- per seed, the median log error
and the fraction of failed runs over the common points, BASE's seeds against NEW's by
Mann-Whitney U (3 seeds against 3 can never reach p < 0.1; the summary says so). Harness
errors are never paired; they are counted.

Every run is judged by the robustness card's criterion (:class:`vio_gym.card.Criterion`,
each folder against its own unperturbed runs). Per parameter (one ``oat`` parameter, a
grid protocol, the unperturbed runs) and over all of them:

- accuracy: the paired log ratios ln(NEW / BASE) of the metric (default the
  drift-penalised RMSE), tested by Wilcoxon's signed-rank test; the median ratio and a
  bootstrap interval say how large the change is;
- robustness: pairs tolerated in BASE and not in NEW (new failures) against the reverse
  (fixed ones), tested by an exact sign test; the tolerated intervals of both folders
  (threshold shifts) are shown beside it.

(With other seeds: Mann-Whitney U on the per-seed summaries instead of both.)

A parameter is ``worse`` when either test rejects at ``alpha`` (default 0.01) after
Holm's correction over the parameters and the pooled test and, for accuracy, the median ratio exceeds ``1 + tolerance``;
``better`` symmetrically (ratio below ``1 / (1 + tolerance)``); ``same`` otherwise.
The comparison is ``worse`` when a parameter or the pooled test is worse.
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

from vio_gym.card.build import NominalRmse, judge
from vio_gym.card.model import Criterion, RunVerdict
from vio_gym.compare.statistics import RatioTest, holm, ratio_test, sign_test
from vio_gym.errors import ComparisonError
from vio_gym.report.analysis import guess_nominal, metric_value
from vio_gym.report.labels import LevelAxis, format_number, plan_axes
from vio_gym.sweep.store import ResultStore

VERDICTS = ("better", "same", "worse")


@dataclass(frozen=True)
class CellDiff:
    """One paired point: BASE and NEW's metric (median over the seeds paired) and outcome."""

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
    """The verdict on one parameter (or the pooled one, ``group == "overall"``)."""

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

    @property
    def verdict(self) -> str:
        return self.overall.verdict


@dataclass(frozen=True)
class ComparisonReport:
    """Every estimator pair compared; ``exit_code`` 1 if any is worse, else 0."""

    comparisons: tuple[Comparison, ...]
    settings: Mapping[str, Any] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        vs = [c.verdict for c in self.comparisons]
        return "worse" if "worse" in vs else ("better" if "better" in vs else "same")

    @property
    def exit_code(self) -> int:
        return 1 if self.verdict == "worse" else 0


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

    def verdicts(self, rows: Sequence[dict]) -> dict[str, RunVerdict]:
        nominal = NominalRmse(rows)
        return {r["run_id"]: judge(r, nominal.bound(r["sequence"], r["seed"], self.criterion)) for r in rows}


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
) -> ComparisonReport:
    """Compare results folder ``new`` against ``base`` (see the module docstring).

    Args:
        base, new: results folders of ``vio-gym sweep``.
        base_label, new_label: which estimator of each to compare (default: the same
            labels in both, or the only one of each).
        metric: the error metric of the accuracy test (default: BASE's scenario metric).
        alpha: the family-wise level of the tests (Holm over the parameters and the pooled test).
        tolerance: the relative change of the median ratio that counts (0.10: 10 %).
        criterion: when a run is tolerated (the card's; default factor 2, floor 1 mm).
        floor: values below this (m) count as this in the ratios.

    Raises:
        ComparisonError: the folders cannot be compared (nothing pairs, different failure
            rules or ground-truth pairing, unknown labels), saying why.
    """
    from vio_gym.errors import VioGymError

    if not (0.0 < alpha < 1.0):
        raise VioGymError(f"must be between 0 and 1, got {alpha!r}", field="--alpha")
    if not (tolerance >= 0.0 and math.isfinite(tolerance)):
        raise VioGymError(f"must be a finite number >= 0, got {tolerance!r}", field="--tolerance")
    criterion = criterion or Criterion()
    b = _Folder(base, criterion, metric or "")
    metric = metric or b.summary.get("metric") or "penalised_rmse"
    if metric not in ("penalised_rmse", "ate_rmse", "final_ate_rmse"):
        raise VioGymError(f"unknown metric {metric!r}; choose penalised_rmse, ate_rmse or final_ate_rmse",
                          field="--metric")
    n = _Folder(new, criterion, metric)
    out = []
    for bl, nl in _pair_labels(b, n, base_label, new_label):
        out.append(_compare_labels(b, n, bl, nl, metric, alpha, tolerance, floor))
    settings = {"alpha": alpha, "tolerance": tolerance, "metric": metric, "criterion": criterion.describe(),
                "floor": floor}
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


def _compare_labels(b: _Folder, n: _Folder, bl: str, nl: str, metric: str, alpha: float, tolerance: float,
                    floor: float) -> Comparison:
    rows_b, err_b = b.runs_of(bl)
    rows_n, err_n = n.runs_of(nl)
    vb, vn = b.verdicts(rows_b), n.verdicts(rows_n)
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
        if same_seeds:
            by_seed = {r["seed"]: r for r in rn_all}
            pairs = [(rb, by_seed[rb["seed"]]) for rb in sorted(rb_all, key=lambda r: r["seed"])
                     if rb["seed"] in by_seed]
            paired_b.update(rb["run_id"] for rb, _ in pairs)
            paired_n.update(rn["run_id"] for _, rn in pairs)
            if len(pairs) > 1 and _seed_free(pairs, vb, vn, metric):
                # the seed changed nothing at this point on either side (an unperturbed run of
                # a deterministic estimator, a perturbation without direction): one pair, not n
                cells.append(_cell(group, _point_text(pairs[0][0], b.axes), [p[0] for p in pairs],
                                   [p[1] for p in pairs], vb, vn, metric))
                continue
            for rb, rn in pairs:
                cells.append(_cell(group, _point_text(rb, b.axes), [rb], [rn], vb, vn, metric))
        else:
            cells.append(_cell(group, _point_text(rb_all[0], b.axes), rb_all, rn_all, vb, vn, metric))
            paired_b.update(r["run_id"] for r in rb_all)
            paired_n.update(r["run_id"] for r in rn_all)
    by_group: dict[str, list[CellDiff]] = defaultdict(list)
    for c in cells:
        by_group[c.group].append(c)
    if same_seeds:
        raw = {g: _tests(cs, floor, alpha) for g, cs in by_group.items()}
    else:
        raw = {g: _seed_tests(g, common, at_b, at_n, vb, vn, metric, floor, alpha) for g in by_group}
    groups_sorted = sorted(by_group, key=lambda g: (g != "baseline", g))
    acc_all, pw_all, pb_all = _tests(cells, floor, alpha) if same_seeds else \
        _seed_tests(None, common, at_b, at_n, vb, vn, metric, floor, alpha)
    # one family: every parameter and the pooled test, Holm-adjusted together
    p_acc = holm([raw[g][0].p for g in groups_sorted] + [acc_all.p])
    p_w = holm([raw[g][1] for g in groups_sorted] + [pw_all])
    p_bt = holm([raw[g][2] for g in groups_sorted] + [pb_all])
    results = []
    for i, g in enumerate(groups_sorted):
        grid = b.axes.get(g, {}) if "/" not in g else {}
        results.append(_result(g, by_group[g], raw[g][0], p_acc[i], p_w[i], p_bt[i], alpha, tolerance,
                               _shifts(g, rows_b, rows_n, vb, vn, b), _axis_of(g, b),
                               " × ".join(a.title for a in grid.values())))
    overall = _result("overall", cells, acc_all, p_acc[-1], p_w[-1], p_bt[-1], alpha, tolerance, ())
    if overall.verdict != "worse" and any(r.verdict == "worse" for r in results):
        worst = [r.title for r in results if r.verdict == "worse"]
        overall = _replace_verdict(overall, "worse", f"worse on {', '.join(worst)}")
    elif overall.verdict == "same" and any(r.verdict == "better" for r in results) and \
            not any(r.verdict == "worse" for r in results):
        better = [r.title for r in results if r.verdict == "better"]
        overall = _replace_verdict(overall, "better", f"better on {', '.join(better)}")
    return Comparison(
        base=str(b.path), new=str(n.path), base_label=bl, new_label=nl, metric=metric, alpha=alpha,
        tolerance=tolerance, pairing="seed" if same_seeds else "other seeds (the seed is the unit)",
        groups=tuple(results), overall=overall, cells=tuple(cells),
        unpaired_base=len(rows_b) - len(paired_b), unpaired_new=len(rows_n) - len(paired_n),
        errors_base=err_b, errors_new=err_n,
    )


def _seed_free(pairs: Sequence[tuple[dict, dict]], vb: Mapping[str, RunVerdict], vn: Mapping[str, RunVerdict],
               metric: str) -> bool:
    """True if every seed gave the same value and outcome, in BASE and in NEW."""
    for side, v in ((0, vb), (1, vn)):
        runs = [p[side] for p in pairs]
        vals = {metric_value(r, metric) for r in runs}
        if len(vals) != 1 or len({v[r["run_id"]].passed for r in runs}) != 1:
            return False
        if any(math.isnan(x) for x in vals):
            return False
    return True


def _replace_verdict(r: GroupResult, verdict: str, why: str) -> GroupResult:
    from dataclasses import replace

    return replace(r, verdict=verdict, why=why)


def _cell(group: str, point: str, rb: Sequence[dict], rn: Sequence[dict], vb: Mapping[str, RunVerdict],
          vn: Mapping[str, RunVerdict], metric: str) -> CellDiff:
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
                    med(rb), med(rn), bo, no, bw, nw)


def _tests(cells: Sequence[CellDiff], floor: float, alpha: float) -> tuple[RatioTest, float, float]:
    acc = ratio_test([c.base for c in cells], [c.new for c in cells], floor=floor, alpha=alpha)
    worse = sum(c.base_ok and not c.new_ok for c in cells)
    better = sum(c.new_ok and not c.base_ok for c in cells)
    pw, pb = sign_test(worse, better)
    return acc, pw, pb


def _seed_tests(group: str | None, common: Sequence[str], at_b: Mapping[str, list[dict]],
                at_n: Mapping[str, list[dict]], vb: Mapping[str, RunVerdict], vn: Mapping[str, RunVerdict],
                metric: str, floor: float, alpha: float) -> tuple[RatioTest, float, float]:
    """The tests when the folders ran other seeds: per seed, the median log error and the
    fraction of failed runs over the group's common points; BASE's seeds against NEW's."""
    from vio_gym.compare.statistics import rank_test_one_sided, seed_test

    def per_seed(at: Mapping[str, list[dict]], v: Mapping[str, RunVerdict]) -> tuple[list[float], list[float]]:
        logs: dict[int, list[float]] = defaultdict(list)
        fails: dict[int, list[bool]] = defaultdict(list)
        for k in common:
            for r in at[k]:
                if group is not None and _group_of(r) != group:
                    continue
                val = metric_value(r, metric)
                if math.isfinite(val):
                    logs[r["seed"]].append(math.log(max(val, floor)))
                fails[r["seed"]].append(not v[r["run_id"]].passed)
        seeds = sorted(fails)
        return ([statistics.median(logs[s]) if logs[s] else math.nan for s in seeds],
                [sum(fails[s]) / len(fails[s]) for s in seeds])

    lb, fb = per_seed(at_b, vb)
    ln, fn = per_seed(at_n, vn)
    acc = seed_test(lb, ln, alpha=alpha)
    pw, pbt = rank_test_one_sided(fb, fn)
    return acc, pw, pbt


def _result(group: str, cells: Sequence[CellDiff], acc: RatioTest, p_acc: float, p_worse: float,
            p_better: float, alpha: float, tolerance: float, shifts: Sequence[Shift],
            axis: LevelAxis | None = None, grid_title: str = "") -> GroupResult:
    new_fail = tuple(f"{c.point} (seeds {','.join(map(str, c.seeds_new))}): {c.new_why}" for c in cells
                     if c.base_ok and not c.new_ok)
    fixed = tuple(f"{c.point} (seeds {','.join(map(str, c.seeds_base))}): was {c.base_why}" for c in cells
                  if c.new_ok and not c.base_ok)
    reasons_w, reasons_b = [], []
    rob = "sign test" if acc.test.startswith("Wilcoxon") else "Mann-Whitney U on per-seed failure fractions"
    if p_worse < alpha:
        reasons_w.append(f"{len(new_fail)} new failures against {len(fixed)} fixed ({rob} p = {p_worse:.3g})")
    if p_acc < alpha and acc.median_ratio > 1.0 + tolerance:
        reasons_w.append(f"error × {acc.median_ratio:.3g} ({acc.test} p = {p_acc:.3g})")
    if p_better < alpha:
        reasons_b.append(f"{len(fixed)} fixed failures against {len(new_fail)} new ({rob} p = {p_better:.3g})")
    if p_acc < alpha and acc.median_ratio < 1.0 / (1.0 + tolerance):
        reasons_b.append(f"error × {acc.median_ratio:.3g} ({acc.test} p = {p_acc:.3g})")
    if reasons_w:
        verdict, why = "worse", "; ".join(reasons_w)
    elif reasons_b:
        verdict, why = "better", "; ".join(reasons_b)
    elif all(c.base == c.new and c.base_ok == c.new_ok for c in cells):
        verdict, why = "same", "identical errors and outcomes"
    else:
        verdict = "same"
        bits = [f"error × {format_number(acc.median_ratio)} (p = {p_acc:.3g}"
                + (f", the smallest p {acc.n} {'pairs' if acc.test.startswith('Wilcoxon') else 'seeds'} can give "
                   f"is {acc.min_p:.3g}" if acc.min_p >= alpha else "") + ")"]
        if new_fail or fixed:
            bits.append(f"{len(new_fail)} new failures, {len(fixed)} fixed (p = {p_worse:.3g})")
        head = "no significant change" if p_acc >= alpha else f"within the {tolerance * 100:g} % tolerance"
        why = f"{head}: " + "; ".join(bits)
    title = axis.title if axis is not None else ("unperturbed runs" if group == "baseline" else group)
    if grid_title:
        title = grid_title
    return GroupResult(group, title, len(cells), acc, p_acc, new_fail, fixed, p_worse, p_better, tuple(shifts),
                       verdict, why, axis)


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
