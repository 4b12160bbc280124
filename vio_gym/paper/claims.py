"""The paper's claims as data (``scenarios/paper_claims.yaml``), validated and judged
against a results folder.

A claims file holds ``criterion`` (the shared failure criterion's ``factor``, see
:mod:`vio_gym.metrics.tolerance`), ``unavailable`` (labels of systems that cannot run
here, with why) and ``claims``: each with ``id``, ``section``, ``quote``, ``systems``,
``quantity``, ``paper`` (the paper's value or ordering, as text), ``figure``
(``sensitivity`` or ``heatmap``) and ``rule``, a declarative test whose ``kind`` is one
of :data:`RULE_KEYS` (the file's header documents each). Nothing in the file names code:
the kinds are a closed vocabulary evaluated here.

:func:`evaluate` gives one :class:`ClaimResult` per claim: our measurement beside the
paper's value, a verdict (``reproduced``, ``differs``, ``not measurable here``) with why,
and the runs that decide it.
"""

from __future__ import annotations

import math
import statistics
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.errors import ScenarioError

REPRODUCED, DIFFERS, NOT_MEASURABLE = "reproduced", "differs", "not measurable here"
VERDICTS = (REPRODUCED, DIFFERS, NOT_MEASURABLE)
#: Rule kinds and their keys (True: required).
RULE_KEYS: dict[str, dict[str, bool]] = {
    "threshold": {"kind": True, "protocol": True, "parameter": True, "side": True, "tolerated": False,
                  "failing": False, "fails_within": False},
    "stable": {"kind": True, "protocol": True, "parameters": True},
    "linear": {"kind": True, "protocol": True, "parameters": True, "min_r2": True},
    "onset": {"kind": True, "protocol": True, "axis": True, "value": False, "after": False},
    "cell": {"kind": True, "protocol": True, "at": False, "statistic": True, "low": False, "high": False,
             "value": False, "factor": False},
    "order": {"kind": True, "protocol": True, "parameters": False, "statistic": True, "groups": True,
              "margin": False},
    "none": {"kind": True, "reason": True},
}
_CLAIM_KEYS = {"id": True, "section": True, "quote": True, "systems": True, "quantity": True, "paper": True,
               "rule": True, "figure": False}
_TOP_KEYS = {"criterion": False, "unavailable": False, "claims": True}
_FIGURES = ("sensitivity", "heatmap")
_CELL_STATS = ("max", "mean", "min")
_ORDER_STATS = ("failed_fraction", "mean_relative_rmse")


@dataclass(frozen=True)
class Claim:
    """One claim of the paper (see the module docstring)."""

    id: str
    section: str
    quote: str
    systems: tuple[str, ...]
    quantity: str
    paper: str
    rule: Mapping[str, Any]
    figure: str = ""


@dataclass(frozen=True)
class Claims:
    """A validated claims file."""

    claims: tuple[Claim, ...]
    factor: float = 2.0
    unavailable: Mapping[str, str] = field(default_factory=dict)
    path: Path | None = None


@dataclass
class ClaimResult:
    """A claim judged against a results folder."""

    claim: Claim
    verdict: str
    measured: str
    why: str
    runs: list[str] = field(default_factory=list)
    #: the runs the verdict rests on, finished of the full protocol's, per system and
    #: parameter or grid ("openvins b_a: 11/33 runs"; :func:`vio_gym.paper.cost.claim_basis`)
    basis: str = ""
    #: the verdict rests on a subset of the full protocol's runs
    partial: bool = False


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def default_claims_path() -> Path:
    """The bundled ``paper_claims.yaml``."""
    from vio_gym.sweep.scenario import bundled_dir

    return bundled_dir() / "paper_claims.yaml"


def load_claims(path: str | Path | None = None) -> Claims:
    """Read and validate a claims file (default: the bundled one); one-line
    :class:`~vio_gym.errors.ScenarioError` naming the file and the field."""
    from vio_gym.yaml_input import load_yaml

    p = Path(path) if path is not None else default_claims_path()
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError("file not found", file=p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read ({exc.__class__.__name__})", file=p) from None
    return parse_claims(load_yaml(text, error=ScenarioError, file=p, strict=True), file=p)


def _fail(file: Path | None, key: str, message: str) -> ScenarioError:
    return ScenarioError(message, file=file, field=key or None)


def _mapping(file: Path | None, value: Any, key: str, allowed: Mapping[str, bool]) -> dict:
    if not isinstance(value, Mapping):
        raise _fail(file, key, f"must be a mapping, got {type(value).__name__}")
    for k in value:
        if k not in allowed:
            raise _fail(file, f"{key}.{k}" if key else str(k), f"unknown key; allowed: {', '.join(allowed)}")
    for k, required in allowed.items():
        if required and k not in value:
            raise _fail(file, f"{key}.{k}" if key else k, "is required")
    return dict(value)


def _text(file: Path | None, value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(file, key, f"must be a non-empty text, got {value!r}")
    return value.strip()


def _labels(file: Path | None, value: Any, key: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise _fail(file, key, "must be a non-empty list of labels")
    out = tuple(_text(file, v, f"{key}[{i}]") for i, v in enumerate(value))
    if len(set(out)) != len(out):
        raise _fail(file, key, "names a label twice")
    return out


def _number(file: Path | None, value: Any, key: str, *, positive: bool = False) -> float:
    if not _is_number(value) or (positive and value <= 0):
        raise _fail(file, key, f"must be a finite number{' > 0' if positive else ''}, got {value!r}")
    return float(value)


def _rule(file: Path | None, value: Any, key: str) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise _fail(file, key, "must be a mapping with a kind")
    kind = value.get("kind")
    if kind not in RULE_KEYS:
        raise _fail(file, f"{key}.kind", f"must be one of {', '.join(RULE_KEYS)}, got {kind!r}")
    r = _mapping(file, value, key, RULE_KEYS[kind])
    if kind == "none":
        _text(file, r["reason"], f"{key}.reason")
        return r
    _text(file, r["protocol"], f"{key}.protocol")
    if kind == "threshold":
        _text(file, r["parameter"], f"{key}.parameter")
        if r["side"] not in ("above", "below"):
            raise _fail(file, f"{key}.side", f"must be above or below, got {r['side']!r}")
        given = [k for k in ("tolerated", "failing", "fails_within") if k in r]
        if not given:
            raise _fail(file, key, "needs tolerated and/or failing, or fails_within")
        if "fails_within" in r and len(given) > 1:
            raise _fail(file, f"{key}.fails_within", "goes alone (not with tolerated/failing)")
        for k in given:
            _number(file, r[k], f"{key}.{k}", positive=k == "fails_within")
    elif kind in ("stable", "linear"):
        _labels(file, r["parameters"], f"{key}.parameters")
        if kind == "linear":
            v = _number(file, r["min_r2"], f"{key}.min_r2")
            if not 0.0 <= v <= 1.0:
                raise _fail(file, f"{key}.min_r2", f"must be in [0, 1], got {v!r}")
    elif kind == "onset":
        _text(file, r["axis"], f"{key}.axis")
        if ("value" in r) == ("after" in r):
            raise _fail(file, key, "needs exactly one of value (the onset) or after (onset above it, or none)")
        _number(file, r.get("value", r.get("after")), f"{key}.{'value' if 'value' in r else 'after'}")
    elif kind == "cell":
        at = r.get("at") or {}
        if not isinstance(at, Mapping):
            raise _fail(file, f"{key}.at", "must be a mapping of axis names to a level or a list of levels")
        for a, lv in at.items():
            for i, x in enumerate(lv if isinstance(lv, list) else [lv]):
                _number(file, x, f"{key}.at.{a}" + (f"[{i}]" if isinstance(lv, list) else ""))
        if r["statistic"] not in _CELL_STATS:
            raise _fail(file, f"{key}.statistic", f"must be one of {', '.join(_CELL_STATS)}, got {r['statistic']!r}")
        rng, val = "low" in r or "high" in r, "value" in r or "factor" in r
        if rng == val:
            raise _fail(file, key, "needs low and high (the paper's range) or value and factor")
        for a, b in (("low", "high"),) if rng else (("value", "factor"),):
            for k in (a, b):
                if k not in r:
                    raise _fail(file, f"{key}.{k}", "is required")
                _number(file, r[k], f"{key}.{k}", positive=k in ("value", "factor"))
        if rng and r["low"] > r["high"]:
            raise _fail(file, f"{key}.low", f"is above high ({r['low']} > {r['high']})")
        if val and r["factor"] < 1:
            raise _fail(file, f"{key}.factor", f"must be >= 1, got {r['factor']!r}")
    elif kind == "order":
        if "parameters" in r:
            _labels(file, r["parameters"], f"{key}.parameters")
        if r["statistic"] not in _ORDER_STATS:
            raise _fail(file, f"{key}.statistic", f"must be one of {', '.join(_ORDER_STATS)}, got {r['statistic']!r}")
        margin = _number(file, r.get("margin", 0.0), f"{key}.margin")
        if not 0.0 <= margin < 1.0:
            raise _fail(file, f"{key}.margin", f"must be in [0, 1), got {margin!r}")
        groups = r["groups"]
        if not isinstance(groups, list) or len(groups) < 2:
            raise _fail(file, f"{key}.groups", "must be a list of at least two lists of labels, best first")
        seen: set[str] = set()
        for i, g in enumerate(groups):
            labels = _labels(file, g, f"{key}.groups[{i}]")
            if seen & set(labels):
                raise _fail(file, f"{key}.groups[{i}]", f"names {sorted(seen & set(labels))[0]!r} in two groups")
            seen |= set(labels)
    return r


def parse_claims(data: Any, *, file: Path | None = None) -> Claims:
    """Validate a parsed claims file (see :func:`load_claims`)."""
    top = _mapping(file, data, "", _TOP_KEYS)
    crit = _mapping(file, top.get("criterion") or {}, "criterion", {"factor": False})
    factor = _number(file, crit.get("factor", 2.0), "criterion.factor")
    if factor < 1:
        raise _fail(file, "criterion.factor", f"must be >= 1, got {factor!r}")
    unav = top.get("unavailable") or {}
    if not isinstance(unav, Mapping):
        raise _fail(file, "unavailable", "must be a mapping of labels to the reason they cannot run here")
    unavailable = {str(k): _text(file, v, f"unavailable.{k}") for k, v in unav.items()}
    items = top["claims"]
    if not isinstance(items, list) or not items:
        raise _fail(file, "claims", "must be a non-empty list")
    out, ids = [], set()
    for i, item in enumerate(items):
        key = f"claims[{i}]"
        c = _mapping(file, item, key, _CLAIM_KEYS)
        cid = _text(file, c["id"], f"{key}.id")
        if cid in ids:
            raise _fail(file, f"{key}.id", f"id {cid!r} is used twice")
        ids.add(cid)
        figure = c.get("figure", "")
        if figure and figure not in _FIGURES:
            raise _fail(file, f"{key}.figure", f"must be one of {', '.join(_FIGURES)}, got {figure!r}")
        out.append(Claim(
            id=cid, section=_text(file, c["section"], f"{key}.section"), quote=_text(file, c["quote"], f"{key}.quote"),
            systems=_labels(file, c["systems"], f"{key}.systems"),
            quantity=_text(file, c["quantity"], f"{key}.quantity"), paper=_text(file, str(c["paper"]), f"{key}.paper"),
            rule=_rule(file, c["rule"], f"{key}.rule"), figure=figure,
        ))
    return Claims(tuple(out), factor, unavailable, file)


# -- evaluation --------------------------------------------------------------------------

def _g(v: Any) -> str:
    if v is None:
        return "none"
    return format(float(v), ".4g") if _is_number(v) else str(v)


class _Folder:
    """The rows of a results folder, judged once per label by the shared criterion."""

    def __init__(self, rows: Sequence[Mapping[str, Any]], plan: Mapping[str, Any], factor: float) -> None:
        from vio_gym.metrics.tolerance import Criterion, judge_runs

        self.criterion = Criterion(factor=factor)
        self.rows = [dict(r) for r in rows if r.get("status") != "error"]
        self.errors = [dict(r) for r in rows if r.get("status") == "error"]
        self.by_label: dict[str, list[dict]] = defaultdict(list)
        for r in self.rows:
            self.by_label[str(r["label"])].append(r)
        self.verdicts = {}
        for rs in self.by_label.values():
            self.verdicts.update(judge_runs(rs, self.criterion))
        self.protocols = {p["name"]: p for p in (plan.get("scenario") or {}).get("protocols", [])}
        self.subset = (plan.get("scenario") or {}).get("subset") or {}
        self.planned: dict[tuple[str, str], int] = defaultdict(int)  # (label, protocol) -> planned runs
        for run in plan.get("runs", []):
            spec = run.get("spec") or {}
            tags = spec.get("tags") or {}
            self.planned[(str(tags.get("label", spec.get("estimator"))), str(tags.get("protocol")))] += 1
        self.base = {}
        for r in self.rows:
            if r.get("protocol") == "baseline" and _is_number(r.get("penalised_rmse")):
                self.base[(r["label"], r["sequence"], r["seed"])] = float(r["penalised_rmse"])

    def of(self, label: str, protocol: str, parameters: Sequence[str] | None = None) -> list[dict]:
        return [r for r in self.by_label.get(label, []) if r.get("protocol") == protocol
                and (parameters is None or r.get("parameter") in parameters)]

    def passed(self, r: Mapping[str, Any]) -> bool:
        return self.verdicts[str(r["run_id"])].passed

    def nominal(self, protocol: str, parameter: str, rows: Sequence[Mapping[str, Any]]) -> float | None:
        from vio_gym.report.analysis import guess_nominal

        for p in self.protocols.get(protocol, {}).get("parameters", []):
            if p.get("name") == parameter:
                return guess_nominal(p.get("levels") or [r["level"] for r in rows], p.get("nominal"))
        return guess_nominal([r["level"] for r in rows])

    def relative(self, r: Mapping[str, Any]) -> float:
        b = self.base.get((r["label"], r["sequence"], r["seed"]))
        v = r.get("penalised_rmse")
        if b is None or not _is_number(v) or b <= 0:
            return math.nan
        return float(v) / max(b, self.criterion.floor)


def _missing(folder: _Folder, claims: Claims, labels: Sequence[str], protocol: str) -> tuple[list[str], list[str]]:
    """(labels with runs of ``protocol``, reasons for those without)."""
    have, why = [], []
    for lb in labels:
        if folder.of(lb, protocol):
            have.append(lb)
        elif lb in claims.unavailable:
            why.append(f"{lb}: {claims.unavailable[lb]}")
        else:
            planned = folder.planned.get((lb, protocol), 0)
            errs = sum(1 for r in folder.errors if r.get("label") == lb and r.get("protocol") == protocol)
            if planned:
                why.append(f"{lb}: none of its {planned} planned runs of protocol {protocol!r} has a result"
                           + (f" ({errs} harness errors)" if errs else ""))
            elif folder.subset:
                from vio_gym.sweep.subset import describe_subset

                what = f"protocol {protocol!r} of {lb}" if any(k[0] == lb for k in folder.planned) else lb
                parts = folder.subset.get("union") if isinstance(folder.subset, dict) else None
                where = (f"the {len(parts)} subsets it was swept with (plan.json; the page's first line lists them)"
                         if isinstance(parts, list) and len(parts) > 1 else
                         f"its subset ({describe_subset(folder.subset)})")
                why.append(f"{lb}: not in this folder: {what} is outside {where}")
            elif any(k[0] == lb for k in folder.planned):
                why.append(f"{lb}: the folder's scenario has no protocol {protocol!r} for it")
            else:
                why.append(f"{lb}: no runs in this folder (not in its scenario: not built or not run)")
    return have, why


def _not_measurable(claim: Claim, why: Sequence[str]) -> ClaimResult:
    return ClaimResult(claim, NOT_MEASURABLE, "–", "; ".join(why))


def evaluate(claims: Claims, rows: Sequence[Mapping[str, Any]], plan: Mapping[str, Any] | None = None, *,
             full: Any = None) -> list[ClaimResult]:
    """Every claim of ``claims`` judged against a results table (``ResultStore.rows()``)
    and its ``plan`` (``ResultStore.plan()``: nominals and planned runs).

    Each result's ``basis`` says which runs it used of the full protocol's (``full``, a
    :class:`vio_gym.paper.cost.FullProtocol`; default: the plan's, see
    :func:`vio_gym.paper.cost.full_protocol`), ``partial`` whether that is a subset."""
    from vio_gym.paper.cost import claim_basis, full_protocol

    folder = _Folder(rows, plan or {}, claims.factor)
    if full is None:
        full = full_protocol(plan or {})
    out = []
    for c in claims.claims:
        r = _evaluate_one(c, folder, claims)
        r.basis, r.partial = claim_basis(c, rows, full)
        out.append(r)
    return out


def _evaluate_one(claim: Claim, folder: _Folder, claims: Claims) -> ClaimResult:
    rule = claim.rule
    kind = rule["kind"]
    if kind == "none":
        return _not_measurable(claim, [rule["reason"]])
    protocol = rule["protocol"]
    if kind == "order":
        return _order(claim, folder, claims)
    have, why = _missing(folder, claims, claim.systems, protocol)
    if not have:
        return _not_measurable(claim, why)
    parts, verdicts, runs = [], [], []
    for lb in have:
        v, measured, reason, ids = _RULES[kind](rule, folder, lb)
        parts.append(f"{lb}: {measured}")
        verdicts.append((lb, v, reason))
        runs += ids
    if any(v == NOT_MEASURABLE for _, v, _ in verdicts):
        verdict = NOT_MEASURABLE
    elif all(v == REPRODUCED for _, v, _ in verdicts):
        verdict = REPRODUCED
    else:
        verdict = DIFFERS
    reasons = [f"{lb}: {r}" for lb, _, r in verdicts if r] + (
        [f"not judged: {w}" for w in why] if why else [])
    return ClaimResult(claim, verdict, "; ".join(parts), "; ".join(reasons), runs)


def _threshold(rule: Mapping[str, Any], folder: _Folder, label: str):
    from vio_gym.metrics.tolerance import judge_parameter, parameter_threshold

    rows = [r for r in folder.of(label, rule["protocol"], [rule["parameter"]]) if _is_number(r.get("level"))]
    if not rows:
        return NOT_MEASURABLE, "no runs", f"no runs of {rule['parameter']}", []
    rows.sort(key=lambda r: (float(r["level"]), r["seed"]))
    nominal = folder.nominal(rule["protocol"], rule["parameter"], rows)
    if nominal is None:
        return NOT_MEASURABLE, "no nominal", f"{rule['parameter']}: no nominal level", []
    ref = folder.by_label[label]
    verdicts = judge_parameter(rows, nominal, folder.criterion, reference=ref)
    th = parameter_threshold(verdicts, nominal)
    tol, fail = th.upper_bracket if rule["side"] == "above" else th.lower_bracket
    swept = max if rule["side"] == "above" else min
    measured = (f"{rule['parameter']} tolerated to {_g(tol)}, first failing {_g(fail)}" if fail is not None
                else f"{rule['parameter']}: no failure up to {_g(swept(float(r['level']) for r in rows))}")
    ids = [v.run_id for v in verdicts if not v.passed] or [v.run_id for v in verdicts]
    if th.nominal_failed:
        return DIFFERS, measured, "fails at its nominal level", ids
    if "fails_within" in rule:
        ok = fail is not None and abs(fail - nominal) <= rule["fails_within"] + 1e-9
        return (REPRODUCED if ok else DIFFERS), measured, ("" if ok else
                                                           f"first failure not within {_g(rule['fails_within'])} of nominal"), ids
    bad = []
    for k, ours in (("tolerated", tol), ("failing", fail)):
        if k in rule and (ours is None or abs(float(ours) - float(rule[k])) > 1e-9):
            bad.append(f"paper's {k} level {_g(rule[k])}, ours {_g(ours)}")
    return (DIFFERS if bad else REPRODUCED), measured, "; ".join(bad), ids


def _stable(rule: Mapping[str, Any], folder: _Folder, label: str):
    rows = folder.of(label, rule["protocol"], rule["parameters"])
    if not rows:
        return NOT_MEASURABLE, "no runs", f"no runs of {', '.join(rule['parameters'])}", []
    failing = [r for r in rows if not folder.passed(r)]
    measured = f"{len(rows) - len(failing)} of {len(rows)} runs tolerated"
    if not failing:
        return REPRODUCED, measured, "", [r["run_id"] for r in rows]
    where = defaultdict(list)
    for r in failing:
        where[r["parameter"]].append(_g(r["level"]))
    text = ", ".join(f"{p} at {', '.join(sorted(set(v), key=float))}" for p, v in where.items())
    return DIFFERS, measured, f"not tolerated: {text}", [r["run_id"] for r in failing]


def _linear(rule: Mapping[str, Any], folder: _Folder, label: str):
    parts, bad, ids = [], [], []
    for par in rule["parameters"]:
        rows = [r for r in folder.of(label, rule["protocol"], [par]) if _is_number(r.get("level"))]
        nominal = folder.nominal(rule["protocol"], par, rows) if rows else None
        if not rows or nominal is None:
            bad.append(f"{par}: no runs")
            continue
        by: dict[float, list[float]] = defaultdict(list)
        for r in rows:
            if _is_number(r.get("penalised_rmse")):
                by[abs(float(r["level"]) - nominal)].append(float(r["penalised_rmse"]))
        x = np.array(sorted(by))
        if x.size < 3:
            bad.append(f"{par}: fewer than 3 distances from nominal")
            continue
        y = np.array([statistics.fmean(by[v]) for v in x])
        slope, icpt = np.polyfit(x, y, 1)
        ss = float(np.sum((y - y.mean()) ** 2))
        r2 = 1.0 - float(np.sum((y - (slope * x + icpt)) ** 2)) / ss if ss > 0 else 0.0
        parts.append(f"{par} R²={r2:.2f}, slope {slope:.3g} m/unit")
        ids += [r["run_id"] for r in rows]
        if not (r2 >= rule["min_r2"] and slope > 0):
            bad.append(f"{par}: R² {r2:.2f} < {rule['min_r2']}" if r2 < rule["min_r2"] else f"{par}: slope ≤ 0")
    if len(bad) == len(rule["parameters"]) and not parts:
        return NOT_MEASURABLE, "; ".join(bad), "; ".join(bad), []
    return (DIFFERS if bad else REPRODUCED), ", ".join(parts) or "–", "; ".join(bad), ids


def _cells(folder: _Folder, label: str, protocol: str) -> dict[tuple, dict]:
    """Grid cells of a label: axes -> {'rmse': mean penalised RMSE, 'passed': all runs
    tolerated, 'runs': ids}."""
    acc: dict[tuple, dict] = {}
    for r in folder.of(label, protocol):
        if not isinstance(r.get("axes"), dict):
            continue
        key = tuple(sorted(r["axes"].items()))
        c = acc.setdefault(key, {"vals": [], "passed": True, "runs": []})
        if _is_number(r.get("penalised_rmse")):
            c["vals"].append(float(r["penalised_rmse"]))
        c["passed"] &= folder.passed(r)
        c["runs"].append(r["run_id"])
    for c in acc.values():
        c["rmse"] = statistics.fmean(c["vals"]) if c["vals"] else math.nan
    return acc


def _onset(rule: Mapping[str, Any], folder: _Folder, label: str):
    cells = _cells(folder, label, rule["protocol"])
    axis = rule["axis"]
    levels = sorted({dict(k).get(axis) for k in cells if _is_number(dict(k).get(axis))})
    if not levels:
        return NOT_MEASURABLE, "no cells", f"no grid cells with axis {axis!r}", []
    failing = sorted({dict(k)[axis] for k, c in cells.items() if not c["passed"] and axis in dict(k)})
    onset = failing[0] if failing else None
    ids = [i for k, c in cells.items() if not c["passed"] and dict(k).get(axis) == onset for i in c["runs"]]
    measured = (f"first failing {axis} = {_g(onset)} (cells failing: "
                f"{sum(not c['passed'] for c in cells.values())} of {len(cells)})" if onset is not None
                else f"no cell fails up to {axis} = {_g(levels[-1])} ({len(cells)} cells)")
    if "value" in rule:
        value = rule["value"]
        if onset is not None and onset < value - 1e-9:
            return DIFFERS, measured, f"fails below the paper's onset {_g(value)}", ids
        if not any(v < value - 1e-9 for v in levels):
            return NOT_MEASURABLE, measured, f"no {axis} below the paper's onset {_g(value)} was swept", ids
        if onset is None and levels[-1] < value - 1e-9:
            return NOT_MEASURABLE, measured, f"{axis} swept only to {_g(levels[-1])}", ids
        ok = onset is not None and abs(onset - value) < 1e-9
        return (REPRODUCED if ok else DIFFERS), measured, ("" if ok else f"paper's onset {_g(value)}"), ids
    ok = onset is None or onset > rule["after"]
    return (REPRODUCED if ok else DIFFERS), measured, ("" if ok else f"fails at or below {_g(rule['after'])}"), ids


def _cell(rule: Mapping[str, Any], folder: _Folder, label: str):
    at = {a: (v if isinstance(v, list) else [v]) for a, v in (rule.get("at") or {}).items()}
    cells = {k: c for k, c in _cells(folder, label, rule["protocol"]).items()
             if all(any(_is_number(dict(k).get(a)) and abs(dict(k)[a] - x) < 1e-9 for x in xs)
                    for a, xs in at.items())}
    vals = [c["rmse"] for c in cells.values() if math.isfinite(c["rmse"])]
    where = ", ".join(f"{a} = {'/'.join(_g(x) for x in xs)}" for a, xs in at.items()) or "every cell"
    if not vals:
        return NOT_MEASURABLE, f"no cell at {where}", f"no finished run at {where}", []
    stat = {"max": max, "min": min, "mean": statistics.fmean}[rule["statistic"]](vals)
    ids = [i for c in cells.values() for i in c["runs"]]
    measured = f"{rule['statistic']} {stat:.3g} m over {len(vals)} cell(s) at {where}"
    if "low" in rule:
        ok = rule["low"] <= stat <= rule["high"]
        why = "" if ok else f"outside the paper's {_g(rule['low'])}–{_g(rule['high'])} m"
    else:
        lo, hi = rule["value"] / rule["factor"], rule["value"] * rule["factor"]
        ok = lo <= stat <= hi
        why = "" if ok else (f"not within ×{_g(rule['factor'])} of the paper's {_g(rule['value'])} m "
                             f"({lo:.3g}–{hi:.3g} m)")
    return (REPRODUCED if ok else DIFFERS), measured, why, ids


def _point_key(row: Mapping[str, Any]) -> tuple:
    """Where a run sits in its protocol: (parameter, level, grid cell, seed)."""
    axes = row.get("axes")
    cell = tuple(sorted((str(a), float(v) if _is_number(v) else str(v)) for a, v in axes.items())) \
        if isinstance(axes, Mapping) else ()
    level = row.get("level")
    return (row.get("parameter"), float(level) if _is_number(level) else str(level), cell, row.get("seed"))


def _order(claim: Claim, folder: _Folder, claims: Claims) -> ClaimResult:
    rule = claim.rule
    groups, why, values, runs = [], [], {}, []
    member_rows: dict[str, list] = {}
    for g in rule["groups"]:
        have, w = _missing(folder, claims, g, rule["protocol"])
        why += w
        groups.append(have)
        for lb in have:
            member_rows[lb] = folder.of(lb, rule["protocol"], rule.get("parameters"))
    # the members are compared on the points (parameter and level, or grid cell, and seed)
    # every member with runs ran: a subset that ran other levels for each says nothing
    ran = [{_point_key(r) for r in rows} for rows in member_rows.values() if rows]
    common = set.intersection(*ran) if ran else set()
    if ran and not common:
        return ClaimResult(claim, NOT_MEASURABLE, "–", "the systems ran no point of the protocol in common "
                           "(a subset: each ran other parameters, levels or cells)" +
                           ("; " + "; ".join(why) if why else ""), [])
    notes = ([f"compared on the {len(common)} points every system ran"]
             if ran and any(len(k) > len(common) for k in ran) else [])
    for g in groups:
        for lb in g:
            rows = [r for r in member_rows[lb] if _point_key(r) in common]
            if rule["statistic"] == "failed_fraction":
                values[lb] = sum(not folder.passed(r) for r in rows) / len(rows) if rows else math.nan
            else:
                rel = [folder.relative(r) for r in rows]
                rel = [v for v in rel if math.isfinite(v)]
                values[lb] = statistics.fmean(rel) if rel else math.nan
            runs += [r["run_id"] for r in rows]
    stat = rule["statistic"].replace("_", " ")
    # a member without a value (no runs of the rule's parameters in this folder, or no
    # unperturbed run to be relative to) is left out of its group, and said so
    for g in groups:
        for lb in [lb for lb in g if not math.isfinite(values[lb])]:
            g.remove(lb)
            what = (f"no runs of {', '.join(rule['parameters'])}" if rule.get("parameters")
                    else f"no runs of protocol {rule['protocol']!r}")
            if folder.of(lb, rule["protocol"], rule.get("parameters")):
                what = f"no {stat} (no unperturbed run of its seeds?)"
            why.append(f"{lb}: {what}")
            del values[lb]
    measured = ", ".join(f"{lb} {values[lb]:.3g}" for g in groups for lb in g) or "–"
    if any(not g for g in groups):
        return ClaimResult(claim, NOT_MEASURABLE, measured, "a group has no system with runs: " + "; ".join(why), runs)
    bad = []
    margin = float(rule.get("margin", 0.0))
    for a, b in zip(groups, groups[1:]):
        worst_a, best_b = max(a, key=values.get), min(b, key=values.get)
        if not values[worst_a] < values[best_b] * (1.0 - margin):
            by = f" by {margin:.0%}" if margin else ""
            bad.append(f"{worst_a} ({values[worst_a]:.3g}) is not below {best_b} ({values[best_b]:.3g}){by}")
    reason = "; ".join(bad + notes + ([f"not judged: {w}" for w in why] if why else []))
    return ClaimResult(claim, DIFFERS if bad else REPRODUCED, f"{stat}: {measured}", reason, runs)


_RULES = {"threshold": _threshold, "stable": _stable, "linear": _linear, "onset": _onset, "cell": _cell}
