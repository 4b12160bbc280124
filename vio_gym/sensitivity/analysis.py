"""Morris and Sobol' indices of a finished global design, from its runs (SALib's estimators).

A global protocol's design (kept in the results folder's plan) says which run is behind
every design point. :func:`analyse` reads their outcomes from the results table and
gives, per sequence and estimator label, the indices of two responses:

- the scenario's metric (``penalised_rmse`` by default, m): a failed run counts with its
  penalised value (after the failure the error grows at 0.025 m/s over the rest of the
  mission), so failing is the worst an estimator can do, in metres;
- ``failure``: 1 if the run failed, 0 if not -- the probability of failure as a response
  of its own (its μ* is the change of the failure probability over a parameter's range).

With several seeds a point's response is the mean over its seeds (the seeds choose the
axes of the multi-dimensional perturbations).

A harness ``error`` never enters the analysis: a Morris trajectory or a Sobol' base
sample with a point that has no result (not run yet, ``error``, or no value of the
metric) is left out whole, since an index needs every point of its unit, and the
result says how many were left out and why.

Indices (see ``docs/sensitivity.md``):

- Morris: μ* (mean |elementary effect|), μ (signed mean), σ (standard deviation of the
  effects), in the response's unit per parameter range: an elementary effect is
  ``(y(x + Δ e_i) - y(x)) / Δ`` on the unit hypercube, Δ = p / (2 (p - 1)) for p grid
  levels. Confidence half-widths (z × bootstrap standard error, at ``confidence``):
  μ* from SALib's resampling of the effects, σ from resampling whole trajectories.
- Sobol': first-order S1 and total ST (and S2 with second order), fractions of the
  response's variance, with SALib's bootstrap half-widths over the base samples.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.sensitivity.design import salib_problem
from vio_gym.sweep.spec import FrozenDict

#: The response that is the failure indicator (1 failed, 0 not).
FAILURE = "failure"
#: Units of the responses (the RMSE metrics are in metres).
RESPONSE_UNITS = {"penalised_rmse": "m", "ate_rmse": "m", "final_ate_rmse": "m", FAILURE: "probability"}


@dataclass(frozen=True)
class GlobalIndices:
    """The indices of one response of one global design for one sequence and estimator.

    Args:
        method: ``morris`` or ``sobol``.
        protocol, sequence, label: where they come from.
        response: the metric analysed, or ``failure``; ``unit`` its unit.
        names: the parameters, in design order; ``units`` and ``ranges`` (low, high)
            of each, in its level table's unit and scale.
        indices: ``{index: values per parameter}``: ``mu``, ``mu_star``,
            ``mu_star_conf``, ``sigma``, ``sigma_conf`` (Morris, in ``unit`` per
            parameter range) or ``S1``, ``S1_conf``, ``ST``, ``ST_conf`` (Sobol',
            fractions of the variance); ``*_conf`` are half-widths at ``confidence``.
        used, planned: trajectories (Morris) or base samples (Sobol') analysed / in the
            design; ``excluded`` why the others were left out (``not run``, ``error``,
            ``no value``: counts of units).
        runs: distinct runs behind the units used; ``failed`` of them failed.
        mean, variance: of the response over the points used.
        note: why there are no indices (too few units, a constant response), or "".
        second_order: ``S2`` and ``S2_conf`` matrices (Sobol' with second order).
    """

    method: str
    protocol: str
    sequence: str
    label: str
    response: str
    unit: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    ranges: tuple[tuple[float, float], ...]
    indices: Mapping[str, tuple[float, ...]]
    confidence: float
    used: int
    planned: int
    excluded: Mapping[str, int] = field(default_factory=FrozenDict)
    runs: int = 0
    failed: int = 0
    mean: float = math.nan
    variance: float = math.nan
    note: str = ""
    second_order: Mapping[str, Any] | None = None

    @property
    def ok(self) -> bool:
        """True if there are indices (enough units, a response that varies)."""
        return not self.note

    def ranking(self) -> list[str]:
        """Parameters, most important first: by μ* (Morris) or ST (Sobol')."""
        key = "mu_star" if self.method == "morris" else "ST"
        vals = self.indices.get(key, ())
        order = sorted(range(len(self.names)), key=lambda i: -_num(vals[i]) if vals else 0)
        return [self.names[i] for i in order]

    def interaction(self) -> tuple[float, ...]:
        """Per parameter: σ/μ* (Morris; NaN where μ* = 0) or ST − S1 (Sobol'), the share
        of a parameter's effect that is not linear-additive."""
        if self.method == "morris":
            return tuple(s / m if m > 0 else math.nan for s, m in zip(self.indices["sigma"], self.indices["mu_star"]))
        return tuple(t - s for s, t in zip(self.indices["S1"], self.indices["ST"]))

    def to_json(self) -> dict[str, Any]:
        d = {
            "method": self.method, "protocol": self.protocol, "sequence": self.sequence, "label": self.label,
            "response": self.response, "unit": self.unit, "names": list(self.names), "units": list(self.units),
            "ranges": [list(x) for x in self.ranges],
            "indices": {k: [_jsonable(v) for v in vals] for k, vals in self.indices.items()},
            "confidence": self.confidence, "used": self.used, "planned": self.planned,
            "excluded": dict(self.excluded), "runs": self.runs, "failed": self.failed,
            "mean": _jsonable(self.mean), "variance": _jsonable(self.variance), "note": self.note,
        }
        if self.second_order is not None:
            d["second_order"] = {k: [[_jsonable(x) for x in row] for row in m] for k, m in self.second_order.items()}
        return d


def morris_class(mu_star: float, ratio: float, largest: float) -> str:
    """What a parameter's (μ*, σ/μ*) say, after Garcia Sanchez et al. (2014):
    ``negligible`` (μ* under 5 % of the largest), else by σ/μ*: ``linear`` (< 0.1),
    ``monotonic`` (< 0.5), ``almost monotonic`` (< 1), ``non-linear or interacting``."""
    if not (math.isfinite(mu_star) and largest > 0) or mu_star < 0.05 * largest:
        return "negligible"
    if ratio < 0.1:
        return "linear"
    if ratio < 0.5:
        return "monotonic"
    if ratio < 1.0:
        return "almost monotonic"
    return "non-linear or interacting"


def _num(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else -math.inf


def _jsonable(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def global_protocols(summary: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The global protocols (with their design) of a results folder's scenario summary."""
    return [p for p in summary.get("protocols", []) if p.get("kind") in ("morris", "sobol") and p.get("design")]


def analyse(
    summary: Mapping[str, Any],
    rows: Sequence[Mapping[str, Any]],
    *,
    metric: str | None = None,
    responses: Sequence[str] | None = None,
    protocols: Sequence[str] | None = None,
) -> list[GlobalIndices]:
    """Indices of every global protocol of a results folder.

    Args:
        summary: the scenario summary of the folder's plan (``ResultStore.plan()["scenario"]``).
        rows: the results table (``ResultStore.rows()``).
        metric: the metric response (default: the scenario's ``metric``).
        responses: which responses: the metric and/or ``failure`` (default both; the
            failure response only where a run of the design failed).
        protocols: only these protocols (default: every global one).
    """
    metric = metric or summary.get("metric") or "penalised_rmse"
    by_id = {r["run_id"]: r for r in rows}
    out: list[GlobalIndices] = []
    for proto in global_protocols(summary):
        if protocols is not None and proto["name"] not in protocols:
            continue
        design = proto["design"]
        groups: dict[tuple[str, str, str], list[list[str]]] = {}
        for entry in design["runs"]:
            key = (entry["sequence"], json.dumps(entry.get("sequence_options") or {}, sort_keys=True), entry["label"])
            groups.setdefault(key, []).append(list(entry["run_ids"]))
        for (sequence, _, label), per_seed in groups.items():
            wanted = [metric, FAILURE] if responses is None else list(responses)
            for response in wanted:
                res = analyse_points(proto["name"], design, per_seed, by_id, response, metric=metric,
                                     sequence=sequence, label=label)
                if response == FAILURE and responses is None and res.failed == 0:
                    continue  # nothing failed: a constant response says nothing
                out.append(res)
    return out


def _point_values(
    per_seed: Sequence[Sequence[str]], by_id: Mapping[str, Mapping[str, Any]], response: str, metric: str
) -> tuple[np.ndarray, list[str]]:
    """Per design point: the response (mean over seeds), and why a point has none."""
    n = len(per_seed[0])
    values = np.full(n, np.nan)
    why = [""] * n
    for i in range(n):
        vals = []
        for ids in per_seed:
            row = by_id.get(ids[i])
            if row is None:
                why[i] = "not run"
                break
            if row.get("status") == "error":
                why[i] = "error"
                break
            if response == FAILURE:
                vals.append(1.0 if row.get("status") == "failed" else 0.0)
                continue
            v = row.get(metric)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                why[i] = "no value"
                break
            vals.append(float(v))
        if not why[i]:
            values[i] = float(np.mean(vals))
    return values, why


def analyse_points(
    protocol: str,
    design: Mapping[str, Any],
    per_seed: Sequence[Sequence[str]],
    by_id: Mapping[str, Mapping[str, Any]],
    response: str,
    *,
    metric: str,
    sequence: str = "",
    label: str = "",
) -> GlobalIndices:
    """Indices of one response over a design's points (``per_seed[s][i]``: the run of
    point i with seed s); see the module doc for what is left out."""
    factors = design["factors"]
    names = tuple(str(f["name"]) for f in factors)
    units = tuple(str(f.get("unit", "")) for f in factors)
    ranges = tuple((float(f["low"]), float(f["high"])) for f in factors)
    settings = design["settings"]
    X = np.asarray(design["X"], dtype=np.float64).reshape(-1, len(names))
    block = int(design["block"])
    n_blocks = X.shape[0] // block
    values, why = _point_values(per_seed, by_id, response, metric)
    keep, excluded = [], {}
    for b in range(n_blocks):
        reasons = [w for w in why[b * block:(b + 1) * block] if w]
        if reasons:
            # the worst reason names the unit: an error outranks a run not yet done
            worst = min(reasons, key=("error", "no value", "not run").index)
            excluded[worst] = excluded.get(worst, 0) + 1
        else:
            keep.append(b)
    rows_kept = np.concatenate([np.arange(b * block, (b + 1) * block) for b in keep]) if keep else np.zeros(0, int)
    Xk, Yk = X[rows_kept], values[rows_kept]
    used_ids = {ids[i] for ids in per_seed for i in rows_kept}
    failed = sum(1 for rid in used_ids if by_id[rid].get("status") == "failed")
    unit = RESPONSE_UNITS.get(response, "")
    base = dict(method=design["method"], protocol=protocol, sequence=sequence, label=label, response=response,
                unit=unit, names=names, units=units, ranges=ranges, confidence=float(settings["confidence"]), used=len(keep),
                planned=n_blocks, excluded=FrozenDict(excluded), runs=len(used_ids), failed=failed,
                mean=float(np.mean(Yk)) if Yk.size else math.nan,
                variance=float(np.var(Yk)) if Yk.size else math.nan)
    need = 2
    if len(keep) < need:
        return GlobalIndices(indices=FrozenDict(), note=f"{len(keep)} of {n_blocks} "
                             f"{'trajectories' if design['method'] == 'morris' else 'base samples'} "
                             f"have every result; at least {need} are needed", **base)
    problem = salib_problem(factors)
    if design["method"] == "morris":
        return GlobalIndices(indices=FrozenDict(_morris(problem, Xk, Yk, settings)), **base)
    if not np.ptp(Yk) > 0:
        return GlobalIndices(indices=FrozenDict(), note=f"the response is constant ({Yk[0]:.6g} {unit}): "
                             "no variance to apportion", **base)
    indices, second = _sobol(problem, Yk, settings)
    return GlobalIndices(indices=FrozenDict(indices), second_order=second, **base)


def _morris(problem: dict, X: np.ndarray, Y: np.ndarray, settings: Mapping[str, Any]) -> dict[str, tuple]:
    """SALib's Morris estimators, and a bootstrap over trajectories for σ's half-width.

    A trajectory holds one elementary effect per parameter, so SALib's μ of a single
    trajectory is its effects; resampling whole trajectories resamples those rows."""
    from SALib.analyze import morris
    from scipy.stats import norm

    levels, conf = int(settings["levels"]), float(settings["confidence"])
    resamples, seed = int(settings["resamples"]), int(settings["seed"])
    block = problem["num_vars"] + 1
    r = X.shape[0] // block
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        si = morris.analyze(problem, X, Y, num_resamples=resamples, conf_level=conf, num_levels=levels, seed=seed)
        effects = np.array([
            np.asarray(morris.analyze(problem, X[t * block:(t + 1) * block], Y[t * block:(t + 1) * block],
                                      num_resamples=2, conf_level=conf, num_levels=levels, seed=seed)["mu"], dtype=float)
            for t in range(r)
        ])
    pick = np.random.default_rng(seed).integers(r, size=(resamples, r))
    boot = effects[pick].std(axis=1, ddof=1)  # (resamples, D)
    sigma_conf = float(norm.ppf(0.5 + conf / 2.0)) * boot.std(axis=0, ddof=1)
    return {
        "mu": _floats(si["mu"]),
        "mu_star": _floats(si["mu_star"]),
        "mu_star_conf": _floats(si["mu_star_conf"]),
        "sigma": _floats(si["sigma"]),
        "sigma_conf": _floats(sigma_conf),
    }


def _sobol(problem: dict, Y: np.ndarray, settings: Mapping[str, Any]) -> tuple[dict[str, tuple], dict | None]:
    """SALib's Sobol' estimators (Saltelli 2010, Jansen for ST) with bootstrap half-widths."""
    from SALib.analyze import sobol

    second = bool(settings.get("second_order"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # SALib treats seed 0 as "no seed" (global state): shift it so results repeat
        si = sobol.analyze(problem, Y, calc_second_order=second, num_resamples=int(settings["resamples"]),
                           conf_level=float(settings["confidence"]), seed=int(settings["seed"]) + 1)
    indices = {k: _floats(si[k]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
    extra = None
    if second:
        extra = {k: tuple(_floats(row) for row in np.asarray(si[k], dtype=float)) for k in ("S2", "S2_conf")}
    return indices, extra


def _floats(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=float).ravel())
