"""The report section of a global design: the μ*–σ plot (Morris), the S1/ST bars
(Sobol'), their tables with units and confidence intervals, and the OAT ranking beside.

:func:`global_section` is what the report page calls for each ``morris`` or ``sobol``
protocol, and what ``vio-gym sensitivity --to`` writes. Files::

    morris_<protocol>.png     μ* (x) against σ (y), error bars = the CIs, rays σ/μ* = 0.1, 0.5, 1
    sobol_<protocol>.png      S1 and ST per parameter, error bars = the CIs
    global_<protocol>.csv     every index of every response, label and sequence
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vio_gym.atomic import atomic_write  # noqa: E402
from vio_gym.sensitivity.analysis import FAILURE, GlobalIndices, morris_class  # noqa: E402
from vio_gym.sensitivity.oat import RankComparison, compare  # noqa: E402


def _save(fig, path: Path) -> Path:
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110, bbox_inches="tight"))
    plt.close(fig)
    return path


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "–"
        return f"{v:.{digits}g}"
    return str(v)


def response_text(r: GlobalIndices) -> str:
    """What the response is, in words and unit."""
    if r.response == FAILURE:
        return "probability of failure (1 failed, 0 not)"
    penalty = ", failed runs with their drift-penalised value" if r.response == "penalised_rmse" else ""
    return f"{r.response} ({r.unit}{penalty})"


def _index_unit(r: GlobalIndices) -> str:
    if r.method == "sobol":
        return f"fraction of Var({r.response})"
    return f"{r.unit} of {r.response} per parameter range" if r.response != FAILURE else "failure probability per parameter range"


def morris_figure(results: Sequence[GlobalIndices], path: Path, *, title: str = "") -> Path:
    """μ*–σ plot: one panel per (label, response), μ* with its CI horizontally, σ with its
    CI vertically, each point named; rays σ/μ* = 0.1, 0.5 and 1 (the classes of Garcia
    Sanchez et al. 2014: linear, monotonic, almost monotonic, beyond: non-linear or
    interacting). When the μ* span more than a factor 30, both axes are logarithmic (the
    rays are then parallel lines) and values under the floor are drawn on it."""
    n = len(results)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.4 * cols, 5.2 * rows), squeeze=False)
    for ax, r in zip(axes.ravel(), results):
        mu, mc = np.asarray(r.indices["mu_star"]), np.asarray(r.indices["mu_star_conf"])
        sg, sc = np.asarray(r.indices["sigma"]), np.asarray(r.indices["sigma_conf"])
        top = float(np.nanmax(np.r_[mu + mc, sg + sc, 1e-12])) * 1.15
        pos = mu[mu > 0]
        log = pos.size >= 2 and pos.max() / pos.min() > 30
        floor = float(np.r_[pos, sg[sg > 0]].min()) / 3.0 if log else 0.0
        x, y = np.maximum(mu, floor), np.maximum(sg, floor)
        xerr = np.vstack([np.minimum(mc, x - floor * 0.999), mc]) if log else mc
        yerr = np.vstack([np.minimum(sc, y - floor * 0.999), sc]) if log else sc
        ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt="o", color="C0", ecolor="0.55", elinewidth=1, capsize=3)
        lo = floor if log else 0.0
        rays = np.geomspace(max(lo, 1e-300), top, 50) if log else np.array([0.0, top])
        for k, style in ((1.0, "-."), (0.5, "--"), (0.1, ":")):
            ax.plot(rays, k * rays, style, color="0.6", lw=1, label=f"σ/μ* = {k:g}")
        ax.legend(fontsize=7, loc="best", framealpha=0.8)
        nil = [i for i in range(len(mu)) if mu[i] == 0 and sg[i] == 0]  # no effect at all: listed once
        order = [i for i in np.argsort(-mu) if i not in nil]
        for rank, i in enumerate(order):
            ax.annotate(r.names[i], (x[i], y[i]), textcoords="offset points", fontsize=8,
                        xytext=(5, 4 if rank % 2 == 0 else -10))
        if nil:
            ax.text(0.02, 0.98, "μ* = σ = 0: " + ", ".join(r.names[i] for i in nil), transform=ax.transAxes,
                    ha="left", va="top", fontsize=7, color="0.35", wrap=True)
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlim(lo if log else 0.0, top)
        ax.set_ylim(lo if log else 0.0, top)
        unit = r.unit if r.response != FAILURE else "probability"
        scale = f", log scale (values < {floor:.2g} drawn at it)" if log else ""
        ax.set_xlabel(f"μ* ({unit} per parameter range{scale})")
        ax.set_ylabel(f"σ ({unit} per parameter range)")
        what = "probability of failure" if r.response == FAILURE else r.response
        ax.set_title(f"{r.label} — {what}\n{r.used}/{r.planned} trajectories, {r.runs} runs "
                     f"({r.failed} failed); bars: {r.confidence:.0%} CI", fontsize=9)
        ax.grid(alpha=0.3, which="both" if log else "major")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def sobol_figure(results: Sequence[GlobalIndices], path: Path, *, title: str = "") -> Path:
    """S1 and ST bars per parameter, one panel per (label, response), error bars = CIs."""
    n = len(results)
    fig, axes = plt.subplots(n, 1, figsize=(max(6.0, 0.9 * max(len(r.names) for r in results) + 2), 3.8 * n),
                             squeeze=False)
    for ax, r in zip(axes.ravel(), results):
        x = np.arange(len(r.names))
        w = 0.38
        s1, c1 = np.asarray(r.indices["S1"]), np.asarray(r.indices["S1_conf"])
        st, ct = np.asarray(r.indices["ST"]), np.asarray(r.indices["ST_conf"])
        ax.bar(x - w / 2, s1, w, yerr=c1, capsize=3, label="S1 (first order)", color="C0")
        ax.bar(x + w / 2, st, w, yerr=ct, capsize=3, label="ST (total)", color="C1")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(x, [f"{nm}\n[{_fmt(lo)}, {_fmt(hi)}] {u}" if u else nm
                          for nm, (lo, hi), u in zip(r.names, r.ranges, _short_units(r))], fontsize=8)
        ax.set_ylabel(f"fraction of Var({r.response})")
        ax.set_ylim(min(0.0, float(np.nanmin(np.r_[s1 - c1, 0.0]))) - 0.05,
                    max(1.05, float(np.nanmax(np.r_[st + ct, 0.0])) + 0.05))
        var_unit = f" {r.unit}²" if r.unit == "m" else ""
        ax.set_title(f"{r.label} — {response_text(r)}: Var = {_fmt(r.variance)}{var_unit}"
                     f"; {r.used}/{r.planned} base samples, {r.runs} runs "
                     f"({r.failed} failed); bars: {r.confidence:.0%} CI", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _short_units(r: GlobalIndices) -> list[str]:
    return [("x" if u.startswith("x:") else u) for u in r.units]


def csv_text(results: Sequence[GlobalIndices]) -> str:
    """Every index of ``results`` as CSV: one row per (label, sequence, response, parameter)."""
    keys = sorted({k for r in results for k in r.indices})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["protocol", "method", "sequence", "label", "response", "unit", "parameter", "parameter_unit",
                *keys, "trajectories_or_samples_used", "planned", "runs", "failed"])
    for r in results:
        for i, name in enumerate(r.names):
            w.writerow([r.protocol, r.method, r.sequence, r.label, r.response, r.unit, name, r.units[i],
                        *[("" if k not in r.indices else repr(float(r.indices[k][i]))) for k in keys],
                        r.used, r.planned, r.runs, r.failed])
    return buf.getvalue()


def _table(columns: Sequence[str], rows: Sequence[Sequence[str]], caption: str) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table><caption>{html.escape(caption)}</caption><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def index_rows(r: GlobalIndices, factors: Sequence[Mapping[str, Any]],
               comparison: RankComparison | None = None) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of one result, most important first: the indices with their CI
    half-widths, the range and unit of each parameter, its rank, and (given a
    comparison) its one-at-a-time swing and rank. The report and the command line
    print the same table."""
    ranges = {f["name"]: f for f in factors}
    pm = "±"
    cmp_rows = {row.parameter: row for row in comparison.rows} if comparison else {}
    header = ["rank", "parameter", "range (unit)"]
    if r.method == "morris":
        header += ["μ*", pm, "μ", "σ", pm, "σ/μ*", "reading"]
    else:
        header += ["S1", pm, "ST", pm, "ST − S1"]
    if comparison is not None:
        header += ["OAT swing (m)", "OAT rank"]
    top = max([v for v in r.indices.get("mu_star", ()) if math.isfinite(v)] or [0.0])
    rows = []
    for k, name in enumerate(r.ranking(), 1):
        i = r.names.index(name)
        f = ranges.get(name, {})
        row = [str(k), name, f"[{_fmt(f.get('low'))}, {_fmt(f.get('high'))}] {f.get('unit', '')}".strip()]
        ix = r.indices
        if r.method == "morris":
            ratio = r.interaction()[i]
            row += [_fmt(ix["mu_star"][i]), _fmt(ix["mu_star_conf"][i], 2), _fmt(ix["mu"][i]), _fmt(ix["sigma"][i]),
                    _fmt(ix["sigma_conf"][i], 2), _fmt(ratio, 2), morris_class(ix["mu_star"][i], ratio, top)]
        else:
            row += [_fmt(ix["S1"][i]), _fmt(ix["S1_conf"][i], 2), _fmt(ix["ST"][i]), _fmt(ix["ST_conf"][i], 2),
                    _fmt(ix["ST"][i] - ix["S1"][i], 2)]
        if comparison is not None:
            c = cmp_rows.get(name)
            row += [_fmt(None if c is None else c.oat_swing), _fmt(None if c is None else c.oat_rank)]
        rows.append(row)
    return header, rows


def index_caption(r: GlobalIndices) -> str:
    return (f"{r.label} on {r.sequence}: {response_text(r)}; indices in {_index_unit(r)}, "
            f"± = {r.confidence:.0%} CI half-width (z × bootstrap standard error)")


def index_table(r: GlobalIndices, factors: Sequence[Mapping[str, Any]], comparison: RankComparison | None) -> str:
    """HTML table of one result (see :func:`index_rows`)."""
    header, rows = index_rows(r, factors, comparison)
    return _table(header, rows, index_caption(r))


def global_section(
    proto: Mapping[str, Any],
    results: Sequence[GlobalIndices],
    to: Path,
    *,
    oat: Mapping[str, Mapping[str, Any]] | None = None,
    oat_source: str = "",
    title: str = "",
) -> list[str]:
    """HTML parts (and the PNG and CSV files in ``to``) of one global protocol.

    Args:
        proto: the protocol's entry of the scenario summary (with its ``design``).
        results: its indices (from :func:`vio_gym.sensitivity.analysis.analyse`).
        to: the report folder.
        oat: ``{label: {parameter: OatEffect}}`` to rank against (same folder or another).
        oat_source: where ``oat`` comes from, for the caption.
    """
    name, kind = proto["name"], proto["kind"]
    settings = proto["design"]["settings"]
    factors = proto["design"]["factors"]
    mine = [r for r in results if r.protocol == name]
    if kind == "morris":
        how = f"Morris, r = {settings['trajectories']} trajectories, p = {settings['levels']} grid levels"
    else:
        how = (f"Sobol', N = {settings['N']} base samples"
               f"{', second order' if settings.get('second_order') else ''}")
    parts = [f"<h2>Global sensitivity: protocol <code>{html.escape(name)}</code> ({html.escape(how)})</h2>",
             f"<p>{len(factors)} parameters, each over a range in its level table's own unit and scale; "
             f"{len(proto['design']['X'])} design points, each an ordinary run. Harness errors never enter "
             "the indices: a trajectory or base sample with a point that has no result is left out whole.</p>"]
    ok = [r for r in mine if r.ok]
    for r in mine:
        if not r.ok:
            parts.append(f"<p class='fail'>{html.escape(r.label)}, {html.escape(r.response)}: no indices "
                         f"({html.escape(r.note)}).</p>")
        if r.excluded:
            why = ", ".join(f"{n} {k}" for k, n in sorted(r.excluded.items()))
            parts.append(f"<p class='fail'>{html.escape(r.label)}, {html.escape(r.response)}: left out: {why}.</p>")
    if not ok:
        return parts
    fig = morris_figure if kind == "morris" else sobol_figure
    img = fig(ok, to / f"{kind}_{name}.png", title=title or f"{name}: {how}")
    parts.append(f"<img src='{img.name}' alt='{kind} indices of {html.escape(name)}'>")
    tables = {f["name"]: f.get("table", "") for f in factors}
    for r in ok:
        cmp = None
        if oat is not None and r.response != FAILURE and r.label in oat:
            cmp = compare(r, oat[r.label], factor_tables=tables, source=oat_source)
        parts.append(index_table(r, factors, cmp))
        if cmp is not None:
            rho = "–" if not math.isfinite(cmp.spearman) else f"{cmp.spearman:.2f}"
            parts.append(f"<p>One-at-a-time ranking from {html.escape(cmp.source or 'the oat protocol')}: "
                         f"{cmp.shared} shared parameters, Spearman ρ of the two rankings = {rho}. "
                         "OAT swing: max − min of the metric over the parameter's levels, others unperturbed.</p>")
    atomic_write(to / f"global_{name}.csv", csv_text(mine))
    parts.append(f"<p>Every index: <a href='global_{html.escape(name)}.csv'>global_{html.escape(name)}.csv</a>.</p>")
    return parts


def page_section(
    summary: Mapping[str, Any], proto: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], to: Path, *,
    metric: str,
) -> list[str]:
    """The report page's section of global protocol ``proto``: its indices of ``metric``
    and of failure, ranked beside the folder's own ``oat`` protocols when it has any."""
    from vio_gym.sensitivity.analysis import analyse
    from vio_gym.sensitivity.oat import oat_effects

    results = analyse(summary, rows, metric=metric, protocols=[proto["name"]])
    oat = oat_effects(summary, rows, metric) or None
    return global_section(proto, results, to, oat=oat, oat_source="this folder's oat protocol")
