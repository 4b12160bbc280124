"""The report of a sweep: figures, tables (HTML and CSV) and one HTML page.

Files written into the report folder (default ``OUT/report``)::

    index.html
    sensitivity_<protocol>.png           metric vs level grid of an oat protocol
    heatmap_<protocol>.png               heatmaps of a two-axis grid protocol (log colour scale)
    gallery_<protocol>_<label>.png       worst run per parameter of an estimator (failures first)
    thresholds_<protocol>.csv            failure thresholds, brackets, coverage, relative RMSE
    heatmap_<protocol>.csv               mean metric per grid cell and estimator
    morris_<protocol>.png, sobol_<protocol>.png, global_<protocol>.csv
                                         a global design's indices (vio_gym.report.sensitivity)
    results.csv                          the whole results table
    timeline_<run_id>.png, events.csv    runs with scheduled events (vio_gym.report.timeline)

The page is readable at 1280 px: every table sits in its own horizontally scrolling
box, free text (reasons) wraps, images scale to the page. Robustness cards
(``vio-gym card``) written into ``OUT/cards`` are linked when present.
"""

from __future__ import annotations

import csv
import html
import io
import math
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError, warn_data
from vio_gym.report import analysis, figures
from vio_gym.report.labels import LevelAxis, format_number, metric_label, plan_axes
from vio_gym.report.table import results_table, write_csv
from vio_gym.sweep.spec import RunRecord
from vio_gym.sweep.store import ResultStore

THRESHOLD_COLUMNS = (
    "estimator", "parameter", "nominal", "threshold_low", "bracket_low", "threshold_high",
    "bracket_high", "nominal_failed", "runs", "failed", "coverage_mean", "coverage_min",
    "rel_rmse_max", "rel_rmse_max_level",
)


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, (tuple, list)):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    return str(v)


def _bracket(b: tuple) -> str:
    """``[last passing, first failing]``; ``none up to L`` when no level on that side fails."""
    if not b or all(x is None for x in b):
        return "–"
    if b[1] is None:
        return f"none up to {_fmt(b[0])}"
    return f"[{_fmt(b[0])}, {_fmt(b[1])}]"


def threshold_table(rows: list[analysis.ThresholdRow]) -> list[dict[str, Any]]:
    """The machine-readable threshold rows (``thresholds_<protocol>.csv``)."""
    return [
        {
            "estimator": r.label,
            "parameter": r.parameter,
            "nominal": r.nominal,
            "threshold_low": r.lower,
            "bracket_low": _bracket(r.lower_bracket),
            "threshold_high": r.upper,
            "bracket_high": _bracket(r.upper_bracket),
            "nominal_failed": r.nominal_failed,
            "runs": r.n_runs,
            "failed": r.n_failed,
            "coverage_mean": r.coverage_mean,
            "coverage_min": r.coverage_min,
            "rel_rmse_max": r.rel_rmse_max,
            "rel_rmse_max_level": r.rel_rmse_max_level,
        }
        for r in rows
    ]


def _side(lax: LevelAxis, bracket: tuple) -> tuple[str, str]:
    """(tolerated level, first failing level) of one side, as a reader reads them."""
    passed, failed = (tuple(bracket) + (None, None))[:2]
    tol = "–" if passed is None else lax.value_text(passed)
    fail = "not reached" if failed is None else lax.value_text(failed)
    return tol, fail


def threshold_display(rows: list[analysis.ThresholdRow], axes: dict[str, LevelAxis]) -> list[dict[str, Any]]:
    """The threshold rows with human values (the page's table)."""
    out = []
    for r in rows:
        lax = axes.get(r.parameter) or LevelAxis(r.parameter, r.parameter)
        lo_tol, lo_fail = _side(lax, r.lower_bracket)
        hi_tol, hi_fail = _side(lax, r.upper_bracket)
        out.append({
            "estimator": r.label, "parameter": lax.title,
            "nominal": "–" if r.nominal is None else lax.value_text(r.nominal),
            "lo_fail": lo_fail, "lo_tol": lo_tol, "hi_tol": hi_tol, "hi_fail": hi_fail,
            "failed": f"{r.n_failed}/{r.n_runs}",
            "coverage": f"{format_number(r.coverage_mean)} (min {format_number(r.coverage_min)})",
            "rel": "–" if not math.isfinite(r.rel_rmse_max) else
            f"{r.rel_rmse_max:.3g} at {lax.value_text(r.rel_rmse_max_level)}",
        })
    return out


_THRESHOLD_HEADERS = {
    "estimator": "estimator", "parameter": "parameter", "nominal": "nominal level",
    "lo_fail": "fails at (below)", "lo_tol": "tolerated down to", "hi_tol": "tolerated up to",
    "hi_fail": "fails at (above)", "failed": "failed runs", "coverage": "coverage mean",
    "rel": "worst relative RMSE",
}


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if r.get(c) is None else r.get(c) for c in columns])
    return buf.getvalue()


#: Columns whose cells are free text (wrapped, never widening a table past the page).
_TEXT_COLUMNS = {"reason", "axes", "sequence", "estimator", "parameter"}


def _html_table(columns, rows, caption: str = "", headers: dict[str, str] | None = None) -> str:
    """A table in its own horizontally scrolling box (a wide table never widens the page)."""
    headers = headers or {}
    head = "".join(f"<th>{html.escape(headers.get(c, c))}</th>" for c in columns)
    cells = []
    for r in rows:
        tds = []
        for c in columns:
            cls = " class='text'" if c in _TEXT_COLUMNS else ""
            tds.append(f"<td{cls}>{html.escape(_fmt(r.get(c)))}</td>")
        cells.append("<tr>" + "".join(tds) + "</tr>")
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    return (f"<div class='scroll'><table>{cap}<thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(cells)}</tbody></table></div>")


_CSS = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1240px; padding: 0 1em; color: #222;
       line-height: 1.4; }
.scroll { overflow-x: auto; max-width: 100%; margin: 1em 0; }
table { border-collapse: collapse; font-size: 12px; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; vertical-align: top; }
th { background: #f0f0f0; } td:first-child, td:nth-child(2) { text-align: left; }
td.text { text-align: left; white-space: normal; min-width: 8em; max-width: 36em; overflow-wrap: anywhere; }
caption { text-align: left; font-weight: bold; margin-bottom: .3em; }
img { max-width: 100%; height: auto; border: 1px solid #eee; display: block; margin: .5em 0; }
code { overflow-wrap: anywhere; }
.fail { color: #b00; }
"""


def _safe(label: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)


def _gallery_record(store: ResultStore, run_id: str) -> RunRecord:
    """The run's record with its trajectories; when they do not check out (missing,
    another size or SHA-256 than the record says, unreadable), one warning naming the
    file and the record without them (its panel says there is no pose to draw)."""
    try:
        return store.load(run_id, trajectories=True)
    except StoreError as exc:
        warn_data(f"{exc.message}; its gallery panel is drawn without it", file=exc.file, field=exc.field)
        return store.load(run_id, trajectories=False)


def write_report(store: ResultStore, to: Path | None = None, *, metric: str | None = None) -> Path:
    """Write the report of ``store`` into ``to`` (default ``OUT/report``); returns index.html."""
    columns, rows = results_table(store)
    if not rows:
        raise StoreError("no finished runs to report on; run 'vio-gym sweep' first", file=store.root)
    plan = store.plan()
    summary = plan.get("scenario", {})
    metric = metric or summary.get("metric") or "penalised_rmse"
    if metric not in ("penalised_rmse", "ate_rmse", "final_ate_rmse"):
        raise StoreError(f"unknown metric {metric!r}; choose penalised_rmse, ate_rmse or final_ate_rmse",
                         field="--metric")
    factor = summary.get("failure_factor")
    to = Path(to) if to is not None else store.root / "report"
    to.mkdir(parents=True, exist_ok=True)
    name = summary.get("name", store.root.name)
    n_ok = sum(r["status"] == "ok" for r in rows)
    n_failed = sum(r["status"] == "failed" for r in rows)
    n_never = sum(analysis.outcome(r) == "never initialised" for r in rows)
    n_err = sum(r["status"] == "error" for r in rows)
    silent = [r for r in rows if r.get("silent_divergence") is True]
    planned = len(plan.get("runs", [])) or len(rows)
    all_axes = plan_axes(plan)

    parts = [
        f"<h1>vio-gym report: {html.escape(name)}</h1>",
        f"<p>{len(rows)} of {planned} planned runs finished: {n_ok} ok, "
        f"<span class='fail'>{n_failed} failed</span> ({n_never} of them never initialised), "
        f"{n_err} harness errors (left out of every figure and table but the last). "
        f"Plotted metric: {html.escape(metric_label(metric))} (<code>{html.escape(metric)}</code>: ATE RMSE "
        f"after SE(3) alignment{', with the 0.025 m/s drift penalty after a failure' if metric == 'penalised_rmse' else ''}). "
        f"<span class='fail'>{len(silent)} silently diverged</span> (reported OK while their error "
        "passed the failure rule's fraction of the distance travelled).</p>",
    ]
    if summary.get("subset"):  # a run filter cut the scenario (vio-gym sweep --only / --fraction)
        from vio_gym.sweep.subset import describe_subset

        parts.append(f"<p><b>Subset</b> of the scenario: {html.escape(describe_subset(summary['subset']))}.</p>")
    cards = store.root / "cards" / "index.html"
    if cards.is_file():
        rel = Path("..") / "cards" / "index.html" if to == store.root / "report" else cards.resolve()
        parts.append(f"<p>Robustness cards: <a href='{html.escape(str(rel))}'>cards/index.html</a>.</p>")
    write_csv(to / "results.csv", columns, rows)

    for proto in summary.get("protocols", []):
        pname, kind = proto["name"], proto["kind"]
        axes = all_axes.get(pname, {})
        if kind == "oat":
            params = {p["name"]: p for p in proto.get("parameters", [])}
            cs = analysis.curves(rows, pname, metric, params, factor)
            if not cs:
                continue
            nominals = {p: analysis.guess_nominal(params.get(p, {}).get("levels") or cs[p][0].levels,
                                                  params.get(p, {}).get("nominal")) for p in cs}
            layout = figures._grid_layout(list(cs))
            extra = [p for p in cs if p not in layout]
            img = figures.sensitivity_grid(
                cs, to / f"sensitivity_{pname}.png", metric=metric, parameters=params, axes=axes,
                nominals=nominals, title=f"{name}: protocol {pname}, one parameter at a time",
            )
            parts.append(f"<h2>Sensitivity: protocol <code>{html.escape(pname)}</code></h2>")
            parts.append(f"<img src='{img.name}' alt='sensitivity grid of protocol {html.escape(pname)}'>")
            if extra:
                img2 = figures.sensitivity_grid(
                    cs, to / f"sensitivity_{pname}_other.png", metric=metric, parameters=params, axes=axes,
                    nominals=nominals, layout=extra, title=f"{name}: protocol {pname}, other parameters",
                )
                parts.append(f"<img src='{img2.name}' alt='other parameters'>")
            summ = analysis.summary_rows(rows, pname, metric, params, factor)
            th = threshold_table(summ)
            atomic_write(to / f"thresholds_{pname}.csv", _csv_text(THRESHOLD_COLUMNS, th))
            from vio_gym.metrics.tolerance import Criterion  # the card's and the gate's criterion

            rule = f"a run is tolerated when it {Criterion(factor=factor or 2.0).describe()}, as on the cards"
            parts.append(_html_table(
                list(_THRESHOLD_HEADERS), threshold_display(summ, axes),
                f"Failure thresholds: walking out from the nominal level, the last level tolerated at every seed "
                f"and the first that was not ({rule}) on each side; coverage and worst relative RMSE "
                "(mean over seeds, vs the unperturbed run). Machine-readable: "
                f"thresholds_{pname}.csv", headers=_THRESHOLD_HEADERS,
            ))
            worst = analysis.worst_runs(rows, pname, metric, factor)
            for label in sorted({lb for lb, _ in worst}):
                panels = []
                for (lb, par), row in sorted(worst.items()):
                    if lb == label:
                        panels.append((par, _gallery_record(store, row["run_id"]), row))
                img3 = figures.gallery(
                    panels, to / f"gallery_{pname}_{_safe(label)}.png", metric=metric, parameters=params,
                    axes=axes, title=f"{label}: worst run per parameter ({pname}; failed runs first)",
                )
                parts.append(f"<h3>Trajectory gallery: {html.escape(label)}</h3>")
                parts.append(f"<img src='{img3.name}' alt='trajectory gallery {html.escape(label)}'>")
        elif kind == "grid":
            grid_axes = [(a, v) for a, v in proto.get("axes", [])]
            maps = analysis.heatmaps(rows, pname, metric, grid_axes, factor)
            if not maps:
                continue
            img = figures.heatmap_figure(maps, to / f"heatmap_{pname}.png", metric=metric, axes=axes,
                                         title=f"{name}: protocol {pname}")
            parts.append(f"<h2>Grid: protocol <code>{html.escape(pname)}</code></h2>")
            parts.append(f"<img src='{img.name}' alt='heatmap of protocol {html.escape(pname)}'>")
            cells = []
            for hm in maps:
                for i, rv in enumerate(hm.row_levels):
                    for j, cv in enumerate(hm.col_levels):
                        if hm.n[i, j]:
                            cells.append({"estimator": hm.label, hm.row_axis: rv, hm.col_axis: cv,
                                          metric: float(hm.mean[i, j]), "runs": int(hm.n[i, j]),
                                          "failed": int(hm.failed[i, j]),
                                          "never_initialised": int(hm.never[i, j]) if hm.never is not None else 0})
            cols = ["estimator", maps[0].row_axis, maps[0].col_axis, metric, "runs", "failed", "never_initialised"]
            atomic_write(to / f"heatmap_{pname}.csv", _csv_text(cols, cells))
            heads = {a: (axes[a].label if a in axes else a) for a in (maps[0].row_axis, maps[0].col_axis)}
            heads[metric] = metric_label(metric)
            heads["never_initialised"] = "never initialised"
            parts.append(_html_table(cols, cells, f"{metric_label(metric)} per grid cell (mean over seeds)",
                                     headers=heads))
        elif kind in ("morris", "sobol") and proto.get("design"):
            from vio_gym.report.sensitivity import page_section

            parts += page_section(summary, proto, rows, to, metric=metric)
        elif kind == "list":
            sel = [r for r in rows if r.get("protocol") == pname]
            cols = ["label", "parameter", "seed", "status", metric, "coverage", "reason"]
            parts.append(f"<h2>Runs: protocol <code>{html.escape(pname)}</code></h2>")
            parts.append(_html_table(cols, sel))

    base = [r for r in rows if r.get("protocol") == "baseline"]
    if base:
        cols = ["label", "sequence", "seed", "status", "ate_rmse", "ate_pct_path", "penalised_rmse", "coverage",
                "duration"]
        parts.append("<h2>Unperturbed runs (the baseline of relative RMSE)</h2>")
        parts.append(_html_table(cols, base, headers={"ate_rmse": "ATE RMSE [m]", "ate_pct_path": "ATE [% of path]",
                                                      "penalised_rmse": "penalised RMSE [m]",
                                                      "duration": "wall time [s]"}))
    from vio_gym.report import timeline  # scheduled events (issue 29)

    parts += timeline.page_section(store, rows, to)
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        cols = ["label", "protocol", "parameter", "level", "axes", "seed", "status", "reason"]
        parts.append("<h2>Failed and errored runs</h2>")
        parts.append(_html_table(cols, bad))
    if silent:
        cols = ["label", "protocol", "parameter", "level", "axes", "seed", "status", "ate_rmse", "ate_pct_path",
                "silent_divergence_time"]
        parts.append("<h2>Silent divergence: runs that reported OK while diverging</h2>")
        parts.append(_html_table(cols, silent, "error above the failure rule's fraction of the distance "
                                               "travelled while the estimator's status was OK (time of the first such frame, s)"))
    if name == "paper":  # scenarios/paper.yaml: its claims beside our measurement (vio-gym paper OUT: the whole page)
        from vio_gym.paper.page import report_section

        parts += report_section(store, rows, plan)
    parts.append("<p>Full table: <a href='results.csv'>results.csv</a>.</p>")
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>vio-gym report: {html.escape(name)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(parts)
        + "</body></html>"
    )
    return atomic_write(to / "index.html", page)
