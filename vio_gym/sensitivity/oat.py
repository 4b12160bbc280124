"""The global ranking next to the one-at-a-time one: same estimator, same parameters.

An ``oat`` protocol moves one parameter with the others unperturbed; its importance
measure here is the *swing* of the curve: max − min over the parameter's levels of the
metric (mean over seeds), in metres. A global design ranks by μ* (Morris) or ST
(Sobol'), which average over the other parameters' values instead of fixing them at
nominal. Where the two rankings disagree, the parameters interact or act non-linearly
away from nominal -- what one-at-a-time designs cannot see.

Parameters are matched by name, or by the level table a global parameter was built
from (a global ``occlusion_rate`` from table ``occlusion`` matches no ``oat`` parameter
unless one is named so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vio_gym.sensitivity.analysis import GlobalIndices


@dataclass(frozen=True)
class OatEffect:
    """One parameter's one-at-a-time effect on one estimator label.

    Args:
        parameter, label, protocol: where it comes from.
        swing: max − min of the per-level mean metric (m).
        worst_level: the level with the largest mean metric.
        levels: levels with a result; failed: runs of them that failed.
    """

    parameter: str
    label: str
    protocol: str
    swing: float
    worst_level: Any
    levels: int
    failed: int


def oat_effects(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], metric: str) -> dict[str, dict[str, OatEffect]]:
    """``{label: {parameter: OatEffect}}`` over every ``oat`` protocol of a results folder
    (the first protocol naming a parameter wins)."""
    from vio_gym.report.analysis import curves

    out: dict[str, dict[str, OatEffect]] = {}
    for proto in summary.get("protocols", []):
        if proto.get("kind") != "oat":
            continue
        params = {p["name"]: p for p in proto.get("parameters", [])}
        for par, cs in curves(list(rows), proto["name"], metric, params).items():
            for c in cs:
                means = np.asarray(c.mean, dtype=float)
                if not np.isfinite(means).any():
                    continue
                worst = int(np.nanargmax(means))
                effect = OatEffect(parameter=par, label=c.label, protocol=proto["name"],
                                   swing=float(np.nanmax(means) - np.nanmin(means)), worst_level=c.levels[worst],
                                   levels=int(np.isfinite(means).sum()), failed=int(sum(c.n_failed)))
                out.setdefault(c.label, {}).setdefault(par, effect)
    return out


@dataclass(frozen=True)
class RankRow:
    """One parameter of a global result beside its one-at-a-time effect.

    ``importance`` is μ* (Morris) or ST (Sobol'); ``interaction`` σ/μ* or ST − S1;
    ranks are 1 = most important, among the parameters both designs have (None where
    the parameter has no OAT counterpart)."""

    parameter: str
    importance: float
    importance_conf: float
    interaction: float
    rank: int
    oat_parameter: str | None
    oat_swing: float | None
    oat_rank: int | None


@dataclass(frozen=True)
class RankComparison:
    """A global ranking beside the OAT one: rows in global order, Spearman's ρ of the two
    rankings over the shared parameters (NaN with fewer than three), and where the OAT
    effects come from."""

    rows: tuple[RankRow, ...]
    spearman: float
    shared: int
    source: str


def _ranks(values: Sequence[float]) -> list[int]:
    order = sorted(range(len(values)), key=lambda i: -values[i] if math.isfinite(values[i]) else math.inf)
    ranks = [0] * len(values)
    for r, i in enumerate(order, 1):
        ranks[i] = r
    return ranks


def compare(result: GlobalIndices, oat: Mapping[str, OatEffect] | None, *, factor_tables: Mapping[str, str] | None = None,
            source: str = "") -> RankComparison:
    """``result``'s ranking beside the OAT effects of the same estimator label.

    Args:
        result: Morris or Sobol' indices (with indices).
        oat: ``{parameter: OatEffect}`` of the same label (from :func:`oat_effects`), or None.
        factor_tables: ``{global parameter: level table}``, to match a parameter by table.
        source: where the OAT effects come from (a folder, a protocol), for the reader.
    """
    key = "mu_star" if result.method == "morris" else "ST"
    imp = [float(v) for v in result.indices[key]]
    conf = [float(v) for v in result.indices[f"{key}_conf"]]
    inter = list(result.interaction())
    ranks = _ranks(imp)
    oat = dict(oat or {})
    tables = dict(factor_tables or {})
    matched: dict[str, str] = {}
    for name in result.names:
        for cand in (name, tables.get(name)):
            if cand and cand in oat:
                matched[name] = cand
                break
    shared = [n for n in result.names if n in matched]
    oat_ranks = dict(zip(shared, _ranks([oat[matched[n]].swing for n in shared])))
    g_ranks = dict(zip(shared, _ranks([imp[result.names.index(n)] for n in shared])))
    rows = []
    for i, name in enumerate(result.names):
        o = oat.get(matched.get(name, ""))
        rows.append(RankRow(parameter=name, importance=imp[i], importance_conf=conf[i], interaction=inter[i],
                            rank=ranks[i], oat_parameter=matched.get(name), oat_swing=None if o is None else o.swing,
                            oat_rank=oat_ranks.get(name)))
    rows.sort(key=lambda r: r.rank)
    rho = math.nan
    if len(shared) >= 3:
        from scipy.stats import spearmanr

        rho = float(spearmanr([g_ranks[n] for n in shared], [oat_ranks[n] for n in shared]).statistic)
    return RankComparison(rows=tuple(rows), spearman=rho, shared=len(shared), source=source)
