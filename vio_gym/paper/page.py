"""The paper's page of a results folder: every claim beside our measurement, and the
paper's figures regenerated in its layout.

Files written into the page folder (default ``OUT/paper``)::

    index.html                      the claims table, then the figures
    claims.csv                      id, section, systems, quantity, paper, measured, verdict, why, runs
    sensitivity_all.png             the paper's 3x3 sensitivity grid, one line per system
    sensitivity_<label>.png         the same grid for one system
    heatmap_<protocol>_<label>.png  the occlusion x dynamics heatmap of one system (the
                                    paper stacks them, one per system)

The figures are :mod:`vio_gym.report.figures`' (the report's), the tables the report's
HTML helpers, the failure criterion :mod:`vio_gym.metrics.tolerance`'s.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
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
from vio_gym.sweep.store import ResultStore

CLAIM_COLUMNS = ("id", "section", "systems", "quantity", "paper", "measured", "verdict", "why", "figure", "runs")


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
    counts = {v: sum(r.verdict == v for r in results) for v in (REPRODUCED, "differs", NOT_MEASURABLE)}
    lines.append(f"{len(results)} claims: " + ", ".join(f"{n} {v}" for v, n in counts.items()))
    return "\n".join(lines)


def _safe(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in label)


def write_figures(store: ResultStore, to: Path, rows: list[dict], *, metric: str) -> dict[str, list[str]]:
    """The paper's figures of ``store`` into ``to``: ``{"sensitivity": [files],
    "heatmap": [files]}``."""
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
            cs = analysis.curves(rows, pname, metric, params)
            if not cs:
                continue
            nominals = {p: analysis.guess_nominal(params.get(p, {}).get("levels") or cs[p][0].levels,
                                                  params.get(p, {}).get("nominal")) for p in cs}
            img = figures.sensitivity_grid(cs, to / "sensitivity_all.png", metric=metric, parameters=params,
                                           axes=axes, nominals=nominals,
                                           title=f"{name}: the paper's sensitivity grid, every system")
            out["sensitivity"].append(img.name)
            labels = sorted({c.label for v in cs.values() for c in v})
            for label in labels:
                one = {p: [c for c in v if c.label == label] for p, v in cs.items()}
                one = {p: v for p, v in one.items() if v}
                img = figures.sensitivity_grid(one, to / f"sensitivity_{_safe(label)}.png", metric=metric,
                                               parameters=params, axes=axes, nominals=nominals,
                                               title=f"{label}: one parameter at a time ({pname})")
                out["sensitivity"].append(img.name)
        elif kind == "grid":
            grid_axes = [(a, v) for a, v in proto.get("axes", [])]
            for hm in analysis.heatmaps(rows, pname, metric, grid_axes):
                img = figures.heatmap_figure([hm], to / f"heatmap_{_safe(pname)}_{_safe(hm.label)}.png",
                                             metric=metric, axes=axes, title=f"{hm.label}: protocol {pname}")
                out["heatmap"].append(img.name)
    return out


def paper_section(results: Sequence[ClaimResult], figures: dict[str, list[str]] | None = None) -> list[str]:
    """HTML parts of the claims table (the page's, and the section of ``vio-gym report``)."""
    from vio_gym.report.page import _html_table

    rows = claim_rows(results, figures)
    n = {v: sum(r.verdict == v for r in results) for v in (REPRODUCED, "differs", NOT_MEASURABLE)}
    heads = {"paper": "the paper", "measured": "our measurement", "why": "why", "runs": "deciding runs"}
    return [
        "<h2>The paper's claims beside our measurement</h2>",
        f"<p>{len(results)} claims: {n[REPRODUCED]} reproduced, <span class='fail'>{n['differs']} differ</span>, "
        f"{n[NOT_MEASURABLE]} not measurable here. A run is tolerated by the shared criterion "
        "(vio_gym.metrics.tolerance, as on the cards and the report's thresholds table).</p>",
        _html_table(list(CLAIM_COLUMNS), rows, "Verdicts: reproduced / differs / not measurable here, and why; "
                    "the figure and runs that decide each. Machine-readable: claims.csv", headers=heads),
    ]


def write_paper(store: ResultStore, to: Path | None = None, *, claims: Claims | None = None,
                metric: str = "penalised_rmse") -> tuple[Path, list[ClaimResult]]:
    """Write the paper's page of ``store`` into ``to`` (default ``OUT/paper``); returns
    (index.html, the claims judged)."""
    from vio_gym.report.page import _CSS, _csv_text, _html_table
    from vio_gym.report.table import results_table

    _, rows = results_table(store)
    if not rows:
        raise StoreError("no finished runs to judge the paper's claims on; run 'vio-gym sweep' first", file=store.root)
    claims = claims or load_claims()
    results = evaluate(claims, rows, store.plan())
    to = Path(to) if to is not None else store.root / "paper"
    to.mkdir(parents=True, exist_ok=True)
    figs = write_figures(store, to, rows, metric=metric)
    atomic_write(to / "claims.csv", _csv_text(list(CLAIM_COLUMNS), claim_rows(results, figs)))
    name = (store.plan().get("scenario") or {}).get("name", store.root.name)
    parts = [f"<h1>vio-gym paper: {html.escape(name)}</h1>",
             f"<p>Claims from <code>{html.escape(str(claims.path or 'paper_claims.yaml'))}</code>, "
             f"judged on {len(rows)} finished runs of <code>{html.escape(str(store.root))}</code>.</p>"]
    parts += paper_section(results, figs)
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
    return atomic_write(to / "index.html", page), results
