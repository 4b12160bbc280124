"""From a results folder to robustness cards: judge every run by the card's criterion,
read the tolerated interval of each parameter off its levels (sharpened by ``search
threshold`` runs stored in the same folder), the occlusion envelope off the grid, count
the failure modes, and write the deployment statements those numbers support.

Harness errors (status ``error``) are no result of the estimator: they are counted and
left out of everything else.
"""

from __future__ import annotations

import math
import re
import statistics
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from vio_gym.card.model import (
    Card,
    Criterion,
    Envelope,
    EnvelopeRow,
    LevelSummary,
    ParameterCard,
    RunVerdict,
    Side,
    Stat,
    Statement,
)
from vio_gym.errors import VioGymError
from vio_gym.metrics.tolerance import (
    NominalRmse,
    judge,
    judge_parameter,
    judge_runs,
    nominal_level_rmse,
    parameter_threshold,
)
from vio_gym.report.analysis import failure_mode, guess_nominal, level_order
from vio_gym.report.labels import LevelAxis, format_number, plan_axes
from vio_gym.sweep.store import ResultStore

#: The folders of a results folder that are not search stores.
_OWN_FOLDERS = {"runs", "report", "cards", "corrupt"}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# -- search threshold runs stored beside the sweep -------------------------------------
def search_stores(root: Path, extra: Iterable[str | Path] = ()) -> list[Path]:
    """Results folders inside ``root`` (``vio-gym search threshold --out ROOT/search``)
    and the ``extra`` ones given."""
    found = []
    try:
        entries = sorted(root.iterdir())
    except OSError:
        entries = []
    for d in entries:
        if d.name not in _OWN_FOLDERS and d.is_dir() and not d.is_symlink() and (d / "store.json").is_file():
            found.append(d)
    for e in extra:
        p = Path(e)
        if not (p / "store.json").is_file():
            raise VioGymError("is not a vio-gym results folder (no store.json)", file=p, field="--search")
        found.append(p)
    return found


def _search_docs(stores: Sequence[Path]) -> list[dict]:
    """Records of the ``search threshold`` runs of these folders (no trajectories)."""
    docs = []
    for folder in stores:
        with ResultStore(folder) as st:
            rows = st.rows(planned_only=False)
            for r in rows:
                if str(r.get("protocol") or "").startswith("search-threshold") and r.get("status") != "error":
                    rec = st.load(r["run_id"], trajectories=False)
                    docs.append({"row": r, "spec": rec.spec.to_dict(), "recorded": list(rec.perturbation_spec)})
    return docs


def _same_rule(a: Mapping | None, b: Mapping | None) -> bool:
    from vio_gym.env.failure import FailureRule

    try:
        return FailureRule.from_dict(dict(a or {})) == FailureRule.from_dict(dict(b or {}))
    except VioGymError:
        return False


def _same_gt(a: Mapping | None, b: Mapping | None) -> bool:
    from vio_gym.metrics.association import GroundTruthAssociation

    try:
        return GroundTruthAssociation.from_any(dict(a or {}) or None).to_dict() == \
            GroundTruthAssociation.from_any(dict(b or {}) or None).to_dict()
    except VioGymError:
        return False


def _without(entry: Mapping[str, Any], arg: str) -> dict[str, Any]:
    return {k: v for k, v in entry.items() if k != arg}


# -- the card --------------------------------------------------------------------------
def _distinct_sequences(rows: list[dict], specs: Mapping[str, Mapping[str, Any]]) -> list[dict]:
    """The rows with ``sequence`` naming the options too where one sequence id was run
    with several option sets (``synthetic/tunnel (duration=8.0)``), so a card never
    mixes two sequences that share an id."""
    import json

    options: dict[str, set[str]] = defaultdict(set)
    for r in rows:
        spec = specs.get(r["run_id"])
        if spec is not None:
            options[r["sequence"]].add(json.dumps(spec.get("sequence_options") or {}, sort_keys=True))
    if all(len(v) <= 1 for v in options.values()):
        return rows
    out = []
    for r in rows:
        spec = specs.get(r["run_id"])
        if spec is not None and len(options[r["sequence"]]) > 1:
            opts = ", ".join(f"{k}={v}" for k, v in sorted((spec.get("sequence_options") or {}).items()))
            r = {**r, "sequence": f"{r['sequence']} ({opts})"}
        out.append(r)
    return out


class _Context:
    """What building the cards of one results folder needs, read once."""

    def __init__(self, store: ResultStore, searches: Sequence[Path]) -> None:
        self.store = store
        self.plan = store.plan()
        self.summary = self.plan.get("scenario", {}) or {}
        self.specs = {r["run_id"]: r["spec"] for r in self.plan.get("runs", [])}
        self.axes = plan_axes(self.plan)
        self.rows = _distinct_sequences(store.rows(), self.specs)
        self.search_docs = _search_docs(searches)
        self._records: dict[str, Any] = {}

    def record(self, run_id: str) -> Any:
        if run_id not in self._records:
            self._records[run_id] = self.store.load(run_id, trajectories=False)
        return self._records[run_id]


def build_cards(
    store: ResultStore,
    *,
    estimator: str | None = None,
    sequence: str | None = None,
    pooled: bool = False,
    criterion: Criterion | None = None,
    searches: Iterable[str | Path] = (),
    reference: Sequence[Mapping[str, Any]] | None = None,
) -> list[Card]:
    """The robustness cards of a results folder.

    Args:
        store: the results folder of a sweep.
        estimator: only this estimator (its label in the scenario, or its registered name).
        sequence: only this sequence id.
        pooled: one card per estimator over all its sequences (a level fails if it fails
            on any sequence) instead of one per estimator and sequence.
        criterion: when a run is tolerated (default :class:`Criterion`: tracks and
            penalised RMSE <= 2 x the unperturbed run's).
        searches: further results folders holding ``search threshold`` runs (those inside
            the folder are found on their own).
        reference: results-table rows whose unperturbed runs the relative criterion is
            relative to (another estimator's, as :func:`reference_rows` picks them; default:
            each card's own), so two cards judged against one reference are comparable.

    Raises:
        VioGymError: no finished runs, or ``estimator``/``sequence`` matches none.
    """
    criterion = (criterion or Criterion()).check()
    ctx = _Context(store, search_stores(store.root, searches))
    if not ctx.rows:
        raise VioGymError("no finished runs to make a card of; run 'vio-gym sweep' first", file=store.root)
    labels = sorted({r["label"] for r in ctx.rows})
    if estimator is not None:
        labels = [lb for lb in labels if estimator in (lb, *(r["estimator"] for r in ctx.rows if r["label"] == lb))]
        if not labels:
            known = ", ".join(sorted({r["label"] for r in ctx.rows}))
            raise VioGymError(f"no estimator {estimator!r} in this folder (estimators: {known})", field="--estimator")
    cards = []
    for label in labels:
        mine = [r for r in ctx.rows if r["label"] == label]
        seqs = sorted({r["sequence"] for r in mine})
        if sequence is not None:
            if sequence not in seqs:
                raise VioGymError(f"estimator {label!r} has no runs on {sequence!r} (sequences: {', '.join(seqs)})",
                                  field="--sequence")
            seqs = [sequence]
        groups = [seqs] if pooled else [[s] for s in seqs]
        for group in groups:
            rows = [r for r in mine if r["sequence"] in group]
            ref = None if reference is None else [r for r in reference if r.get("sequence") in group]
            if ref is not None and not any(r.get("protocol") == "baseline" for r in ref):
                raise VioGymError(f"the reference has no unperturbed run of {', '.join(group)}", field="--reference")
            cards.append(_card(ctx, label, tuple(group), pooled and len(seqs) > 1, rows, criterion, ref))
    return cards


def reference_rows(folder: str | Path, label: str | None = None) -> list[dict]:
    """The finished runs of estimator ``label`` (default: the folder's only one) of a
    results folder, to judge other cards relative to its unperturbed runs."""
    with ResultStore(folder) as st:
        rows = [r for r in st.rows() if r["status"] != "error"]
    labels = sorted({r["label"] for r in rows})
    if label is None:
        if len(labels) != 1:
            raise VioGymError(f"the reference folder has estimators {', '.join(labels) or 'none'}: say which with "
                              "--reference-label", file=folder, field="--reference-label")
        label = labels[0]
    if label not in labels:
        raise VioGymError(f"no estimator {label!r} in the reference folder (it has {', '.join(labels)})",
                          file=folder, field="--reference-label")
    return [r for r in rows if r["label"] == label]


def _card(ctx: _Context, label: str, sequences: tuple[str, ...], pooled: bool, rows: list[dict],
          criterion: Criterion, reference: Sequence[Mapping[str, Any]] | None = None) -> Card:
    errors = sum(r["status"] == "error" for r in rows)
    rows = [r for r in rows if r["status"] != "error"]
    reference = rows if reference is None else list(reference)
    spec0 = ctx.specs.get(rows[0]["run_id"]) if rows else None
    est_name = rows[0]["estimator"] if rows else label
    config = dict((spec0 or {}).get("estimator_config") or {})
    nominal = NominalRmse(reference)
    base_rows = [r for r in rows if r.get("protocol") == "baseline"]
    stats = _nominal_stats(base_rows)
    params: list[ParameterCard] = []
    envelopes: list[Envelope] = []
    for proto in ctx.summary.get("protocols", []):
        pname, kind = proto["name"], proto["kind"]
        if kind == "oat":
            for par in proto.get("parameters", []):
                sel = [r for r in rows if r.get("protocol") == pname and r.get("parameter") == par["name"]]
                if sel:
                    params.append(_parameter(ctx, pname, par, sel, nominal, criterion, est_name, config,
                                             sequences, reference))
        elif kind == "grid" and len(proto.get("axes", [])) == 2:
            sel = [r for r in rows if r.get("protocol") == pname and isinstance(r.get("axes"), dict)]
            if sel:
                envelopes.append(_envelope(ctx, pname, proto, sel, reference, criterion))
    modes: dict[str, list[str]] = defaultdict(list)
    for r in rows:
        m = failure_mode(r)
        if m is not None:
            modes[m].append(_where(r))
    failure_modes = tuple((m, len(w), tuple(sorted(set(w))[:6])) for m, w in sorted(modes.items(),
                                                                                   key=lambda kv: -len(kv[1])))
    statements = _statements(stats, base_rows, params, envelopes, nominal, criterion)
    from vio_gym.card.events import event_statements  # scheduled events (issue 29)

    statements += event_statements(rows)
    return Card(
        label=label, estimator=est_name, config=config, sequences=sequences, pooled=pooled, criterion=criterion,
        nominal=stats, nominal_outcomes=tuple(f"seed {r['seed']}: {r['status']}" for r in base_rows),
        parameters=tuple(params), envelopes=tuple(envelopes), failure_modes=failure_modes, harness_errors=errors,
        statements=tuple(statements), reproduce=_reproduce(ctx, label, sequences, rows, criterion, params),
    )


def _where(r: dict) -> str:
    if r.get("protocol") == "baseline":
        return "unperturbed"
    if isinstance(r.get("axes"), dict):
        return f"{r['protocol']} " + ",".join(f"{k}={format_number(v)}" for k, v in r["axes"].items())
    return f"{r.get('parameter')}={format_number(r.get('level'))}"


def _nominal_stats(base_rows: Sequence[dict]) -> tuple[Stat, ...]:
    out = []
    for m in ("ate_rmse", "ate_pct_path", "penalised_rmse", "coverage"):
        vals = [float(r[m]) for r in base_rows if _is_number(r.get(m)) and math.isfinite(r[m])]
        if vals:
            out.append(Stat(m, statistics.median(vals), min(vals), max(vals), len(vals)))
    return tuple(out)


def _kind(axis: LevelAxis, entry: Mapping[str, Any] | None) -> str:
    from vio_gym.wrappers.base import BELIEF
    from vio_gym.wrappers.spec import PERTURBATIONS

    name = axis.perturbation.split(".", 1)[0]
    if name not in PERTURBATIONS:
        return "other"
    target = (entry or {}).get("target") or PERTURBATIONS[name].target
    return "calibration" if target == BELIEF else "measurement"


def _parameter(ctx: _Context, protocol: str, par: Mapping[str, Any], rows: list[dict], nominal: NominalRmse,
               criterion: Criterion, est_name: str, config: Mapping[str, Any],
               sequences: tuple[str, ...], reference: Sequence[Mapping[str, Any]]) -> ParameterCard:
    name = par["name"]
    axis = ctx.axes.get(protocol, {}).get(name) or LevelAxis(name, name)
    declared = par.get("levels") or [r.get("level") for r in rows]
    nom = guess_nominal(declared, par.get("nominal"))
    nominal_rows = nominal_level_rmse(rows, nom)
    # the one criterion, by the same function as the report's thresholds table
    verdicts = judge_parameter(rows, nom, criterion, reference=reference)
    by_level: dict[Any, list[RunVerdict]] = defaultdict(list)
    for v in verdicts:
        by_level[v.level].append(v)
    levels = level_order(by_level, declared)
    summaries = tuple(_level_summary(lv, by_level[lv]) for lv in levels)
    entry = _driven_entry(ctx, rows, axis)
    numeric = nom is not None and all(_is_number(v.level) for v in verdicts)
    if not numeric:
        empty = Side("below", None, None, None, note="levels are not numbers")
        return ParameterCard(protocol, name, axis, None, False, empty, Side("above", None, None, None),
                             summaries, _kind(axis, entry))
    th = parameter_threshold(verdicts, float(nom))
    below = _side("below", th.lower_bracket, verdicts, float(nom))
    above = _side("above", th.upper_bracket, verdicts, float(nom))
    found = _search_side_verdicts(ctx, rows, axis, entry, nominal, criterion, est_name, config, sequences,
                                  nominal_rows)
    if found:
        below = _sharpen(below, found, float(nom))
        above = _sharpen(above, found, float(nom))
    return ParameterCard(protocol, name, axis, float(nom), th.nominal_failed, below, above, summaries,
                         _kind(axis, entry))


def _level_summary(level: Any, vs: Sequence[RunVerdict]) -> LevelSummary:
    reasons = Counter(re.sub(r" at [0-9.]+ s$", "", v.why) for v in vs if not v.passed)
    vals = [v.value for v in vs if math.isfinite(v.value)]
    return LevelSummary(
        level=level, runs=len(vs), passed=sum(v.passed for v in vs),
        reasons=tuple(f"{why} ({n})" if n > 1 else why for why, n in reasons.items()),
        median_rmse=statistics.median(vals) if vals else math.nan,
        seeds=tuple(sorted({v.seed for v in vs})), run_ids=tuple(v.run_id for v in vs),
    )


def _side(side: str, bracket: Sequence[Any], verdicts: Sequence[RunVerdict], nom: float) -> Side:
    tolerated, failing = bracket[0], bracket[1]
    outward = [float(v.level) for v in verdicts if (float(v.level) < nom if side == "below" else float(v.level) > nom)]
    swept = (min(outward) if side == "below" else max(outward)) if outward else None
    if swept is None:
        tolerated = None if failing is not None else tolerated
    reach = failing if failing is not None else swept
    inside = [v for v in verdicts if reach is not None and _between(float(v.level), nom, reach)]
    ends = [v.run_id for v in verdicts if float(v.level) in {x for x in (tolerated, failing) if x is not None}]
    return Side(side, tolerated, failing, swept, "oat levels", tuple(sorted({v.seed for v in inside})),
                tuple(dict.fromkeys(ends)))


def _between(x: float, a: float, b: float) -> bool:
    return min(a, b) - 1e-12 <= x <= max(a, b) + 1e-12


def _driven_entry(ctx: _Context, rows: Sequence[dict], axis: LevelAxis) -> dict[str, Any] | None:
    """The recorded entry (every argument, defaults added) of the perturbation the
    parameter's level drives, from one of its runs."""
    if not axis.perturbation:
        return None
    name = axis.perturbation.split(".", 1)[0]
    for r in rows:
        rec = ctx.record(r["run_id"])
        for e in rec.perturbation_spec:
            if isinstance(e, Mapping) and e.get("name") == name:
                return dict(e)
    return None


def _search_side_verdicts(ctx: _Context, rows: Sequence[dict], axis: LevelAxis, entry: Mapping[str, Any] | None,
                          nominal: NominalRmse, criterion: Criterion, est_name: str, config: Mapping[str, Any],
                          sequences: tuple[str, ...], nominal_rows: Mapping) -> list[RunVerdict]:
    """Verdicts of the ``search threshold`` runs that searched this very parameter: same
    estimator and config, sequence and options, failure rule and ground-truth pairing,
    one perturbation of the same kind with every other argument equal."""
    if entry is None or not ctx.search_docs:
        return []
    arg = axis.perturbation.split(".", 1)[1]
    fixed = _without(entry, arg)
    out = []
    for d in ctx.search_docs:
        spec, recorded = d["spec"], d["recorded"]
        if spec["estimator"] != est_name or dict(spec.get("estimator_config") or {}) != dict(config):
            continue
        mine = next((ctx.specs[r["run_id"]] for r in rows if r["run_id"] in ctx.specs
                     and ctx.specs[r["run_id"]]["sequence"] == spec["sequence"]), None)
        if mine is None:
            continue
        if dict(spec.get("sequence_options") or {}) != dict(mine.get("sequence_options") or {}):
            continue
        if not _same_rule(spec.get("failure_rule"), mine.get("failure_rule")):
            continue
        if not _same_gt(spec.get("ground_truth"), mine.get("ground_truth")):
            continue
        if len(recorded) != 1 or not isinstance(recorded[0], Mapping) or _without(recorded[0], arg) != fixed:
            continue
        value = recorded[0].get(arg)
        if not _is_number(value):
            continue
        row = dict(d["row"])
        row["level"] = axis.level_of(value)
        bound = nominal.bound(row["sequence"], row["seed"], criterion,
                              nominal_rows.get((row["sequence"], row["seed"]), math.nan))
        out.append(judge(row, bound, source="search"))
    return out


def _sharpen(side: Side, search: Sequence[RunVerdict], nom: float) -> Side:
    """``side`` with its bracket narrowed by the search runs on that side: the farther
    passing end and the nearer failing end of the two. A search that failed where the
    OAT levels passed, or passed where they failed (other seeds, other directions), is
    not used and the card says so."""
    from vio_gym.metrics import failure_threshold

    mine = [v for v in search if (float(v.level) <= nom if side.side == "below" else float(v.level) >= nom)]
    if not any(float(v.level) != nom for v in mine):
        return side
    th = failure_threshold([float(v.level) for v in mine], [not v.passed for v in mine], nom)
    tol, fail = th.lower_bracket if side.side == "below" else th.upper_bracket
    if fail is None or tol is None:
        return side

    def d(x: float) -> float:
        return abs(x - nom)

    if side.tolerated is not None and d(fail) <= d(side.tolerated) + 1e-12:
        return replace(side, note=f"a threshold search failed at {format_number(fail)} where the OAT levels "
                                  f"passed (up to {format_number(side.tolerated)}): not used")
    if side.failing is not None and d(tol) >= d(side.failing) - 1e-12:
        return replace(side, note=f"a threshold search passed at {format_number(tol)} where the OAT levels "
                                  f"failed (from {format_number(side.failing)}): not used")
    new_tol = tol if side.tolerated is None or d(tol) > d(side.tolerated) else side.tolerated
    new_fail = fail if side.failing is None or d(fail) < d(side.failing) else side.failing
    if side.width is not None and abs(new_fail - new_tol) >= side.width - 1e-12:
        return side
    from_search = (new_tol == tol, new_fail == fail)
    source = "search threshold" if all(from_search) else "OAT levels and search threshold"
    used = [v for v in mine if _between(float(v.level), nom, new_fail)]
    ends = tuple(v.run_id for v in mine if float(v.level) in (tol, fail))
    seeds = {v.seed for v in used} | (set() if all(from_search) else set(side.seeds))
    return Side(side.side, float(new_tol), float(new_fail), side.swept_to, source, tuple(sorted(seeds)),
                tuple(dict.fromkeys(ends if all(from_search) else ends + side.run_ids)),
                f"bisection over {len({float(v.level) for v in mine})} levels; the OAT bracket was "
                f"[{format_number(side.tolerated)}, {format_number(side.failing)}]")


def _envelope(ctx: _Context, protocol: str, proto: Mapping[str, Any], rows: list[dict],
              reference: Sequence[Mapping[str, Any]], criterion: Criterion) -> Envelope:
    (a1, l1), (a2, l2) = proto["axes"]
    axes = ctx.axes.get(protocol, {})
    ax1 = axes.get(a1) or LevelAxis(a1, a1)
    ax2 = axes.get(a2) or LevelAxis(a2, a2)
    # walk along the occlusion rate when the grid has one, else along the first axis
    if ax2.perturbation == "Occlusion.rate" and ax1.perturbation != "Occlusion.rate":
        (a1, l1, ax1), (a2, l2, ax2) = (a2, l2, ax2), (a1, l1, ax1)
    judged = judge_runs(rows, criterion, reference=reference)
    verdicts = [judged[str(r["run_id"])] for r in rows]
    cells: dict[tuple[Any, Any], list[RunVerdict]] = defaultdict(list)
    for r, v in zip(rows, verdicts):
        cells[(r["axes"].get(a1), r["axes"].get(a2))].append(v)
    out = []
    for across in l2:
        along = [p for p in sorted(l1, key=float) if cells.get((p, across))]
        if not along:
            continue
        ok = [all(v.passed for v in cells[(p, across)]) for p in along]
        first_bad = next((i for i, good in enumerate(ok) if not good), None)
        tracks = along[first_bad - 1] if first_bad else (None if first_bad == 0 else along[-1])
        failing = None if first_bad is None else along[first_bad]
        non_mono = first_bad is not None and any(ok[first_bad + 1:])
        runs = [v for p in along for v in cells[(p, across)]]
        ends = tuple(v.run_id for p in (tracks, failing) if p is not None for v in cells[(p, across)])
        why = () if failing is None else tuple(dict.fromkeys(v.why for v in cells[(failing, across)] if not v.passed))
        out.append(EnvelopeRow(across, tracks, failing, along[-1], tuple(sorted({v.seed for v in runs})),
                               tuple(dict.fromkeys(ends)), non_mono, why, tuple(along)))
    return Envelope(protocol, ax1, ax2, tuple(out))


# -- statements --------------------------------------------------------------------------
def _text(axis: LevelAxis, level: float | None) -> str:
    """A level for a statement, in the quantity's own terms (m/s², %, °)."""
    if level is None:
        return "–"
    phys = axis.physical(level)
    if phys is not None:
        v, unit = phys
        if unit == "%":
            return f"{v:+.1f} %"
        return f"{format_number(v)} {unit}"
    if axis.kind == "log10":
        return f"×{format_number(10.0 ** float(level))} the calibrated value"
    return axis.value_text(level)


def _subject(axis: LevelAxis) -> str:
    """``camera-IMU rotation (Δθ_RIC)`` of ``camera-IMU rotation error Δθ_RIC``."""
    name = axis.name
    for suffix in (" error", " offset"):
        name = name[: -len(suffix)] if name.endswith(suffix) else name
    return f"{name} ({axis.symbol})" if axis.symbol else name


def _statements(stats: Sequence[Stat], base_rows: Sequence[dict], params: Sequence[ParameterCard],
                envelopes: Sequence[Envelope], nominal: NominalRmse, criterion: Criterion) -> list[Statement]:
    out: list[Statement] = []
    by = {s.metric: s for s in stats}
    if base_rows:
        failed = [r for r in base_rows if r["status"] != "ok"]
        if failed:
            out.append(Statement(f"Fails without any perturbation on {len(failed)} of {len(base_rows)} seeds: "
                                 "no tolerance below can be trusted.", "nominal",
                                 tuple(r["run_id"] for r in failed)))
        elif "ate_pct_path" in by:
            s = by["ate_pct_path"]
            out.append(Statement(
                f"Unperturbed: ATE {format_number(s.median)} % of the path (median of {s.n} seed"
                f"{'s' if s.n > 1 else ''}{'' if s.n == 1 else f', {format_number(s.low)}–{format_number(s.high)} %'}"
                f"), coverage {format_number(by['coverage'].median) if 'coverage' in by else '–'}.",
                "nominal", tuple(r["run_id"] for r in base_rows)))
    for p in params:
        out.append(_parameter_statement(p))
    for env in envelopes:
        out.append(_envelope_statement(env))
    return out


def _parameter_statement(p: ParameterCard) -> Statement:
    ax = p.axis
    runs = tuple(dict.fromkeys(p.below.run_ids + p.above.run_ids))  # the nominal runs end both sides: once
    what = _subject(ax)
    if p.nominal_failed:
        return Statement(f"{what}: fails already at the nominal level {ax.value_text(p.nominal)}.", p.anchor, runs)
    lo, hi = p.below, p.above
    if not lo.reached and not hi.reached:
        span = " to ".join(_text(ax, s.swept_to) for s in (lo, hi) if s.swept_to is not None)
        return Statement(f"{what}: no failure within the swept range ({span}); the tolerance is at least that wide.",
                         p.anchor, runs)
    sharpened = "; bracket sharpened by a threshold search" if any(
        "search" in s.source for s in (lo, hi) if s.reached) else ""
    if ax.kind == "log10" and p.kind == "measurement":
        # a bias or noise added to the data: below nominal is less of it, the harmless side
        parts = []
        if hi.reached:
            parts.append(f"Keep {what} at or below {_text(ax, hi.tolerated)} (fails from {_text(ax, hi.failing)})")
        if lo.reached:
            parts.append(("at or above " if hi.reached else f"Keep {what} at or above ")
                         + f"{_text(ax, lo.tolerated)} (fails from {_text(ax, lo.failing)})")
        text = "; ".join(parts)
        if not lo.reached and lo.swept_to is not None:
            text += f"; no failure down to {_text(ax, lo.swept_to)}"
        return Statement(text + sharpened + ".", p.anchor, runs)

    def adjacent(s: Side) -> bool:
        """The side's nearest swept level already fails (no tolerated level on it)."""
        return s.reached and (s.tolerated is None or s.tolerated == p.nominal)

    fails = " / ".join(_text(ax, s.failing) if s.reached else "–" for s in (lo, hi))
    verb = "Calibrate" if p.kind == "calibration" else "Keep"
    if adjacent(lo) and adjacent(hi):
        text = (f"{verb} {what} more precisely than {_text(ax, lo.failing)} / {_text(ax, hi.failing)}: the nearest "
                "swept level on each side already fails (none was swept in between)")
    elif lo.reached and hi.reached and not (adjacent(lo) or adjacent(hi)):
        text = f"{verb} {what} to within {_text(ax, lo.tolerated)} / {_text(ax, hi.tolerated)} (fails at {fails})"
    elif lo.reached and hi.reached:
        good, bad = (hi, lo) if adjacent(lo) else (lo, hi)
        gw, bw = ("above", "below") if good is hi else ("below", "above")
        text = (f"{verb} {what} to within {_text(ax, good.tolerated)} {gw} nominal (fails at "
                f"{_text(ax, good.failing)}); {bw}: the nearest swept level, {_text(ax, bad.failing)}, already fails")
    else:
        done, free = (lo, hi) if lo.reached else (hi, lo)
        where = "below" if done is lo else "above"
        rest = ("not swept" if free.swept_to is None else f"no failure up to {_text(ax, free.swept_to)}")
        head = (f"more precisely than {_text(ax, done.failing)} {where} nominal: the nearest swept level already "
                "fails" if adjacent(done) else
                f"to within {_text(ax, done.tolerated)} {where} nominal (fails at {_text(ax, done.failing)})")
        text = f"{verb} {what} {head}; {'above' if where == 'below' else 'below'}: {rest}"
    return Statement(text + sharpened + ".", p.anchor, runs)


def _envelope_statement(env: Envelope) -> Statement:
    """What the grid supports, and no more: the values of the second axis actually swept
    ("at d = 1, the only d swept", never "at every d"), the levels swept at each, and no
    "keep below" where not even the smallest level swept was tolerated."""
    along, across = env.along, env.across
    runs = tuple(dict.fromkeys(r for row in env.rows for r in row.run_ids))
    if not env.rows:
        return Statement(f"{along.title}: no runs.", env.anchor, ())
    sym = across.symbol.split(" =")[0] if across.symbol else across.name
    ds = [f"{sym} = {across.value_text(row.value)}" for row in env.rows]
    where = f"at {ds[0]} (the only {sym} swept)" if len(ds) == 1 else f"at every swept {sym} ({', '.join(ds)})"

    def levels(row: EnvelopeRow) -> str:
        return ", ".join(along.value_text(v) for v in row.levels) if row.levels else along.value_text(row.swept_to)

    failing = [row for row in env.rows if row.first_failing is not None]
    if not failing:
        top = max((row.swept_to for row in env.rows), key=float)
        return Statement(f"{along.title}: tolerated at every level swept up to {along.value_text(top)} {where} "
                         f"(levels swept: {levels(env.rows[0])}; nothing above was swept).", env.anchor, runs)
    parts = []
    for row, d in zip(env.rows, ds):
        if row.first_failing is None:
            parts.append(f"{d}: tolerated up to {along.value_text(row.tracks_up_to)} (no failure)")
        elif row.tracks_up_to is None:
            parts.append(f"{d}: not tolerated already at {along.value_text(row.first_failing)}, the smallest "
                         "level swept")
        else:
            parts.append(f"{d}: tolerated up to {along.value_text(row.tracks_up_to)}, not at "
                         f"{along.value_text(row.first_failing)} (nothing swept in between)")
        if row.non_monotone:
            parts[-1] += ", tolerated again at a larger level (non-monotone)"
    worst = min(failing, key=lambda r: float(r.first_failing))
    if worst.tracks_up_to is None:
        head = (f"{along.title}: no tolerated level is known {where}: not tolerated already at "
                f"{along.value_text(worst.first_failing)}, the smallest level swept"
                + (f" at {sym} = {across.value_text(worst.value)}" if len(ds) > 1 else "")
                + "; nothing smaller was swept")
    else:
        head = (f"Keep {along.title} at or below {along.value_text(worst.tracks_up_to)} {where} (levels swept: "
                f"{levels(worst)})")
    detail = f"; per {sym}: " + "; ".join(parts) if len(parts) > 1 else ""
    return Statement(head + detail + ".", env.anchor, runs)


def _reproduce(ctx: _Context, label: str, sequences: tuple[str, ...], rows: Sequence[dict], criterion: Criterion,
               params: Sequence[ParameterCard]) -> dict[str, Any]:
    versions: dict[str, set[str]] = defaultdict(set)
    for r in rows:
        for k, v in (ctx.record(r["run_id"]).versions or {}).items():
            if k != "host":
                versions[k].add(str(v))
    spec = ctx.specs.get(rows[0]["run_id"], {}) if rows else {}
    seeds = sorted({int(r["seed"]) for r in rows})
    scenario_file = ctx.store.root / "scenario.yaml"
    searched = sorted({p.parameter for p in params for s in (p.below, p.above) if s.source == "search threshold"})
    cmd_card = f"vio-gym card {ctx.store.root} --estimator {label}" + (
        f" --sequence {sequences[0]}" if len(sequences) == 1 else " --pooled") + (
        f" --factor {criterion.factor:g}" if criterion.factor != 2.0 else "") + (
        f" --floor {criterion.floor:g}" if criterion.floor != 0.001 else "") + (
        f" --max-error {criterion.max_error:g}" if criterion.max_error is not None else "")
    return {
        "scenario": ctx.summary.get("name"),
        "scenario_file": str(scenario_file) if scenario_file.is_file() else None,
        "results": str(ctx.store.root),
        "estimator": {"name": spec.get("estimator"), "config": spec.get("estimator_config") or {}, "label": label},
        "sequences": [{"id": sp.get("sequence", s), "options": sp.get("sequence_options") or {}}
                      for s in sequences
                      for sp in [next((ctx.specs[r["run_id"]] for r in rows
                                       if r["sequence"] == s and r["run_id"] in ctx.specs), {})]],
        "failure_rule": spec.get("failure_rule") or {},
        "ground_truth": spec.get("ground_truth") or {},
        "seeds": seeds,
        "runs": len(rows),
        "versions": {k: sorted(v) for k, v in sorted(versions.items())},
        "searched": searched,
        "commands": [f"vio-gym sweep {scenario_file if scenario_file.is_file() else 'SCENARIO.yaml'} "
                     f"--out {ctx.store.root}", cmd_card],
    }
