"""The paper's page of a results folder: every claim beside our measurement, and the
paper's figures regenerated in its layout.

Files written into the page folder (default ``OUT/paper``)::

    index.html                      what the folder holds (the full protocol or a subset),
                                    the claims table, the cost table, then the figures
    claims.csv                      id, section, systems, quantity, paper, measured, verdict, why,
                                    figure, basis (runs used of the full protocol's), runs
    cost.csv                        per system and protocol: runs done of the full protocol, wall
                                    and CPU hours measured, the full protocol's (measured or
                                    extrapolated) (:mod:`vio_gym.paper.cost`)
    sensitivity_all.png             the paper's 3x3 sensitivity grid, one line per system
    sensitivity_<label>.png         the same grid for one system
    heatmap_<protocol>_all.png      the occlusion x dynamics heatmaps of every system,
                                    stacked on one colour scale (the paper's layout)
    heatmap_<protocol>_<label>.png  the same heatmap of one system

The figures are :mod:`vio_gym.report.figures`' (the report's), the tables the report's
HTML helpers, the failure criterion :mod:`vio_gym.metrics.tolerance`'s.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError
from vio_gym.paper.claims import (
    NOT_MEASURABLE,
    REPRODUCED,
    ClaimResult,
    Claims,
    evaluate,
    load_claims,
)
from vio_gym.paper.cost import (
    COST_COLUMNS,
    Cost,
    FullProtocol,
    costs,
    format_costs,
    full_protocol,
    subset_statement,
    with_planned,
)
from vio_gym.sweep.store import ResultStore

CLAIM_COLUMNS = ("id", "section", "systems", "quantity", "paper", "measured", "verdict", "why", "figure", "basis",
                 "runs")


def claim_rows(results: Sequence[ClaimResult], figures: dict[str, list[str]] | None = None) -> list[dict]:
    """One flat row per claim (the CSV's and the page's)."""
    figures = figures or {}
    out = []
    for r in results:
        c = r.claim
        out.append({
            "id": c.id, "section": c.section, "systems": ", ".join(c.systems), "quantity": c.quantity,
            "paper": c.paper, "measured": r.measured, "verdict": r.verdict, "why": r.why,
            "figure": ", ".join(f for f in figures.get(c.figure, [])
                                if any(f.endswith(f"_{_safe(s)}.png") or f.endswith("_all.png") for s in c.systems))
                      or c.figure or "–",
            "basis": (("subset: " if r.partial else "") + r.basis) if r.basis else "–",
            "runs": " ".join(r.runs[:12]) + (f" (+{len(r.runs) - 12} more)" if len(r.runs) > 12 else ""),
        })
    return out


def format_claims(results: Sequence[ClaimResult], *, width: int = 48) -> str:
    """The claims table as plain text (``vio-gym paper`` prints it): one line per claim
    (id, verdict, the paper's value, ours, cut to ``width``), then the counts."""

    def cut(text: str) -> str:
        return text if len(text) <= width else text[: width - 1] + "…"

    cells = [("claim", "verdict", "paper", "ours")] + [
        (r.claim.id, r.verdict, cut(r.claim.paper), cut(r.measured)) for r in results]
    widths = [max(len(row[i]) for row in cells) for i in range(4)]
    lines = ["  ".join(v.ljust(w) for v, w in zip(row, widths)).rstrip() for row in cells]
    lines += [f"  {r.claim.id}: {r.verdict}: {r.why}" for r in results if r.why and r.verdict != REPRODUCED]
    lines += [f"  {r.claim.id}: on a subset: {r.basis}" for r in results
              if r.partial and r.basis and r.verdict != NOT_MEASURABLE]
    counts = {v: sum(r.verdict == v for r in results) for v in (REPRODUCED, "differs", NOT_MEASURABLE)}
    lines.append(f"{len(results)} claims: " + ", ".join(f"{n} {v}" for v, n in counts.items()))
    return "\n".join(lines)


def _safe(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in label)


def write_figures(store: ResultStore, to: Path, rows: list[dict], *, metric: str, full: FullProtocol | None = None,
                  factor: float | None = None) -> dict[str, list[str]]:
    """The paper's figures of ``store`` into ``to``: ``{"sensitivity": [files],
    "heatmap": [files]}``.

    A sensitivity grid has a panel for every parameter of the full protocol (``full``; the
    paper's 3 x 3 of the nine), in the paper's order, whether or not the folder holds its
    runs (an empty panel says so); a heatmap spans the grid's every level. Runs are judged
    with ``factor`` (the claims' criterion)."""
    from vio_gym.report import analysis, figures
    from vio_gym.report.labels import plan_axes

    plan = store.plan()
    summary = plan.get("scenario", {}) or {}
    all_axes = plan_axes(plan)
    name = summary.get("name", store.root.name)
    out: dict[str, list[str]] = {"sensitivity": [], "heatmap": []}
    for proto in summary.get("protocols", []):
        pname, kind = proto["name"], proto["kind"]
        axes = all_axes.get(pname, {})
        if kind == "oat":
            params = {p["name"]: p for p in proto.get("parameters", [])}
            cs = analysis.curves(rows, pname, metric, params, factor=factor)
            if not cs:
                continue
            swept = list(dict.fromkeys(r["parameter"] for r in (full.runs if full else ())
                                       if r["protocol"] == pname and r.get("parameter") is not None))
            layout = figures._grid_layout(list(dict.fromkeys([*swept, *params, *cs])))
            nominals = {p: analysis.guess_nominal(params.get(p, {}).get("levels") or cs[p][0].levels,
                                                  params.get(p, {}).get("nominal")) for p in cs}
            labels = sorted({c.label for v in cs.values() for c in v})
            for label in [None, *labels]:
                one = {p: [c for c in cs.get(p, []) if label is None or c.label == label] for p in layout}
                title = (f"{name}: the paper's sensitivity grid, every system" if label is None
                         else f"{label}: one parameter at a time ({pname})")
                path = to / ("sensitivity_all.png" if label is None else f"sensitivity_{_safe(label)}.png")
                out["sensitivity"].append(_sensitivity_png(one, path, layout, metric=metric, parameters=params,
                                                           axes=axes, nominals=nominals, title=title).name)
        elif kind == "grid":
            grid_axes = [(a, v) for a, v in proto.get("axes", [])]
            if full is not None:  # a subset's heatmap spans the full protocol's grid ("no run" cells)
                levels: dict[str, list] = {}
                for r in full.runs:
                    if r.get("protocol") == pname and isinstance(r.get("axes"), dict):
                        for a, v in r["axes"].items():
                            if v not in levels.setdefault(a, []):
                                levels[a].append(v)
                grid_axes = [(a, sorted(levels[a]) if a in levels and all(
                    isinstance(x, (int, float)) for x in levels[a]) else v) for a, v in grid_axes]
            occluder = _occluder(plan, pname)
            maps = analysis.heatmaps(rows, pname, metric, grid_axes, factor=factor)
            if maps:  # the paper's layout: one heatmap per system, stacked, on one colour scale
                img = figures.heatmap_figure(maps, to / f"heatmap_{_safe(pname)}_all.png", metric=metric, axes=axes,
                                             title=f"{name}: protocol {pname}{occluder}, every system",
                                             stacked=True)
                out["heatmap"].append(img.name)
            for hm in maps:
                img = figures.heatmap_figure([hm], to / f"heatmap_{_safe(pname)}_{_safe(hm.label)}.png",
                                             metric=metric, axes=axes,
                                             title=f"{hm.label}: protocol {pname}{occluder}")
                out["heatmap"].append(img.name)
    return out


def _occluder(plan: dict, protocol: str) -> str:
    """``" (Occlusion style rendered)"``: the occluder a grid protocol's runs use, as the
    plan's first run of it says ("" for none)."""
    for run in plan.get("runs", []):
        spec = run.get("spec") or {}
        if (spec.get("tags") or {}).get("protocol") != protocol:
            continue
        for p in spec.get("perturbations") or []:
            if isinstance(p, dict) and p.get("name") == "Occlusion":
                return f" (Occlusion style {p.get('style', 'default')})"
        return ""
    return ""


def _sensitivity_png(curves: dict, path: Path, layout: list[str], **kw) -> Path:
    """:func:`vio_gym.report.figures.sensitivity_figure` with a panel for every parameter
    of ``layout``; a panel without runs says so."""
    from vio_gym.report import figures

    fig = figures.sensitivity_figure(curves, layout=layout, **kw)
    for ax, par in zip(fig.axes, layout):
        if not curves.get(par):
            ax.text(0.5, 0.5, f"no run of {par}\nin this folder", transform=ax.transAxes, ha="center",
                    va="center", fontsize=9, color="0.4", gid="no-runs")
    return figures._save(fig, path)


def paper_section(results: Sequence[ClaimResult], figures: dict[str, list[str]] | None = None) -> list[str]:
    """HTML parts of the claims table (the page's, and the section of ``vio-gym report``)."""
    from vio_gym.report.page import _html_table

    rows = claim_rows(results, figures)
    n = {v: sum(r.verdict == v for r in results) for v in (REPRODUCED, "differs", NOT_MEASURABLE)}
    partial = sum(r.partial for r in results)
    heads = {"paper": "the paper", "measured": "our measurement", "why": "why",
             "basis": "runs used / of the full protocol", "runs": "deciding runs"}
    on_subset = (f" <b>{partial} of the verdicts rest on a subset of the full protocol's runs</b> "
                 "(column 'runs used')." if partial else "")
    return [
        "<h2>The paper's claims beside our measurement</h2>",
        f"<p>{len(results)} claims: {n[REPRODUCED]} reproduced, <span class='fail'>{n['differs']} differ</span>, "
        f"{n[NOT_MEASURABLE]} not measurable here. A run is tolerated by the shared criterion "
        f"(vio_gym.metrics.tolerance, as on the cards and the report's thresholds table).{on_subset}</p>",
        _html_table(list(CLAIM_COLUMNS), rows, "Verdicts: reproduced / differs / not measurable here, and why; "
                    "the figure and runs that decide each. Machine-readable: claims.csv", headers=heads),
    ]


def cost_section(cost_rows: Sequence[Cost]) -> list[str]:
    """HTML parts of the cost table (the page's and the bench's)."""
    from vio_gym.report.page import _html_table

    lower = any(c.runs_done and c.cpu_recorded < c.runs_done for c in cost_rows)
    return [
        "<h2>What the protocol costs</h2>",
        "<p>Per system and protocol: runs finished of the full protocol's, wall and CPU hours summed over "
        "them (a sweep on N workers takes about 1/N of the wall time; CPU: the run's process, every thread, "
        "and the estimator's child processes), and the full protocol's: <b>measured</b> when every run is "
        "done, else <b>extrapolated</b> (mean per run x the runs of the full protocol)."
        + (" Some runs were recorded before run_cpu_time existed: their CPU is the estimator's steps alone "
           "(cost_total), a lower bound (cpu_recorded counts the others)." if lower else "") + "</p>",
        _html_table(list(COST_COLUMNS), [c.row() for c in cost_rows], "Machine-readable: cost.csv"),
    ]


def _subset_parts(subset: Sequence[str]) -> list[str]:
    """HTML paragraphs of :func:`vio_gym.paper.cost.subset_statement`'s lines (the first
    in bold, marked failing when the folder is a subset)."""
    cls = " class='fail'" if subset[0].startswith("SUBSET") else ""
    return [f"<p{cls}><b>{html.escape(subset[0])}</b></p>", *(f"<p>{html.escape(line)}</p>" for line in subset[1:])]


def report_section(store: ResultStore, rows: list[dict], plan: dict) -> list[str]:
    """HTML parts of the paper's section of ``vio-gym report``: what the folder holds (the
    full protocol or a subset), the claims beside our measurement with the runs each
    verdict used, and the cost table; the figures are the page's (``vio-gym paper OUT``)."""
    claims = load_claims()
    full = full_protocol(plan, store.root)
    results = evaluate(claims, rows, plan, full=full)
    subset = subset_statement(rows, full)
    parts = ["<h2>The paper, reproduced: what this folder holds</h2>", *_subset_parts(subset)]
    parts += paper_section(results)
    parts += cost_section(with_planned(costs(rows, full), plan))
    parts.append("<p>The paper's figures (sensitivity grids, occlusion heatmaps) and its sentences: "
                 "<code>vio-gym paper OUT</code> writes them into <code>OUT/paper/</code>.</p>")
    return parts


@dataclass
class PaperPage:
    """What :func:`write_paper` wrote and judged."""

    index: Path
    results: list[ClaimResult]
    costs: list[Cost]
    subset: list[str]  # what the folder holds, as lines (:func:`vio_gym.paper.cost.subset_statement`)
    full: FullProtocol
    figures: dict[str, list[str]] = field(default_factory=dict)


def write_paper(store: ResultStore, to: Path | None = None, *, claims: Claims | None = None,
                metric: str = "penalised_rmse") -> PaperPage:
    """Write the paper's page of ``store`` into ``to`` (default ``OUT/paper``)."""
    from vio_gym.report.page import _CSS, _csv_text, _html_table
    from vio_gym.report.table import results_table

    _, rows = results_table(store)
    if not rows:
        raise StoreError("no finished runs to judge the paper's claims on; run 'vio-gym sweep' first", file=store.root)
    claims = claims or load_claims()
    plan = store.plan()
    full = full_protocol(plan, store.root)
    results = evaluate(claims, rows, plan, full=full)
    cost_rows = with_planned(costs(rows, full), plan)
    subset = subset_statement(rows, full)
    to = Path(to) if to is not None else store.root / "paper"
    to.mkdir(parents=True, exist_ok=True)
    figs = write_figures(store, to, rows, metric=metric, full=full, factor=claims.factor)
    atomic_write(to / "claims.csv", _csv_text(list(CLAIM_COLUMNS), claim_rows(results, figs)))
    atomic_write(to / "cost.csv", _csv_text(list(COST_COLUMNS), [c.row() for c in cost_rows]))
    name = (plan.get("scenario") or {}).get("name", store.root.name)
    parts = [f"<h1>vio-gym paper: {html.escape(name)}</h1>"]
    parts += _subset_parts(subset)
    parts.append(f"<p>Claims from <code>{html.escape(str(claims.path or 'paper_claims.yaml'))}</code>, "
                 f"judged on {len(rows)} finished runs of <code>{html.escape(str(store.root))}</code>.</p>")
    parts += paper_section(results, figs)
    parts += cost_section(cost_rows)
    quotes = [{"id": r.claim.id, "section": r.claim.section, "quote": r.claim.quote} for r in results]
    parts.append("<h2>The paper's sentences</h2>")
    parts.append(_html_table(["id", "section", "quote"], quotes))
    if figs["sensitivity"]:
        parts.append("<h2>Sensitivity grid (the paper's Fig. sensitivity_grid)</h2>")
        parts += [f"<img src='{html.escape(f)}' alt='{html.escape(f)}'>" for f in figs["sensitivity"]]
    if figs["heatmap"]:
        parts.append("<h2>Occlusion x dynamics heatmaps (the paper's Fig. occlusion_dynamics_heatmaps)</h2>")
        parts += [f"<img src='{html.escape(f)}' alt='{html.escape(f)}'>" for f in figs["heatmap"]]
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>vio-gym paper: {html.escape(name)}</title><style>{_CSS}</style></head><body>"
            + "\n".join(parts) + "</body></html>")
    index = atomic_write(to / "index.html", page)
    return PaperPage(index, results, cost_rows, subset, full, figs)


def format_page(page: PaperPage) -> str:
    """What ``vio-gym paper`` prints: what the folder holds, the claims, the cost."""
    return "\n\n".join(["\n".join(page.subset), format_claims(page.results), format_costs(page.costs)])
