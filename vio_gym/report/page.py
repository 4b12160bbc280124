"""The report of a sweep: figures, tables (HTML and CSV) and one HTML page.

Files written into the report folder (default ``OUT/report``)::

    index.html
    sensitivity_<protocol>.png           RMSE vs level grid of an oat protocol
    heatmap_<protocol>.png               RMSE heatmaps of a two-axis grid protocol
    gallery_<protocol>_<label>.png       worst run per parameter of an estimator
    thresholds_<protocol>.csv            failure thresholds, brackets, coverage, relative RMSE
    heatmap_<protocol>.csv               mean RMSE per grid cell and estimator
    results.csv                          the whole results table
"""

from __future__ import annotations

import csv
import html
import io
import math
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError
from vio_gym.report import analysis, figures
from vio_gym.report.table import results_table, write_csv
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
    return str(v)


def _bracket(b: tuple) -> str:
    """``[last passing, first failing]``; ``none up to L`` when no level on that side fails."""
    if not b or all(x is None for x in b):
        return "–"
    if b[1] is None:
        return f"none up to {_fmt(b[0])}"
    return f"[{_fmt(b[0])}, {_fmt(b[1])}]"


def threshold_table(rows: list[analysis.ThresholdRow]) -> list[dict[str, Any]]:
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


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if r.get(c) is None else r.get(c) for c in columns])
    return buf.getvalue()


def _html_table(columns, rows, caption: str = "") -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(_fmt(r.get(c)))}</td>" for c in columns) + "</tr>" for r in rows
    )
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_CSS = """
body { font-family: sans-serif; margin: 2em; max-width: 1300px; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 12px; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f0f0f0; } td:first-child, td:nth-child(2) { text-align: left; }
caption { text-align: left; font-weight: bold; margin-bottom: .3em; }
img { max-width: 100%; border: 1px solid #eee; }
.fail { color: #b00; }
"""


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
    n_err = sum(r["status"] == "error" for r in rows)
    silent = [r for r in rows if r.get("silent_divergence") is True]
    planned = len(plan.get("runs", [])) or len(rows)

    parts = [
        f"<h1>vio-gym report: {html.escape(name)}</h1>",
        f"<p>{len(rows)} of {planned} planned runs finished: {n_ok} ok, "
        f"<span class='fail'>{n_failed} failed</span>, {n_err} errors. "
        f"Plotted metric: <code>{html.escape(metric)}</code> (ATE RMSE after SE(3) alignment"
        f"{', with the 0.025 m/s drift penalty after a failure' if metric == 'penalised_rmse' else ''}). "
        f"<span class='fail'>{len(silent)} silently diverged</span> (reported OK while their error "
        "passed the failure rule's fraction of the distance travelled).</p>",
    ]
    write_csv(to / "results.csv", columns, rows)

    for proto in summary.get("protocols", []):
        pname, kind = proto["name"], proto["kind"]
        if kind == "oat":
            params = {p["name"]: p for p in proto.get("parameters", [])}
            cs = analysis.curves(rows, pname, metric, params)
            if not cs:
                continue
            layout = figures._grid_layout(list(cs))
            extra = [p for p in cs if p not in layout]
            img = figures.sensitivity_grid(
                cs, to / f"sensitivity_{pname}.png", metric=metric, parameters=params,
                title=f"{name}: {pname} — RMSE vs perturbation level (mean ± std over seeds)",
            )
            parts.append(f"<h2>Sensitivity: protocol <code>{html.escape(pname)}</code></h2>")
            parts.append(f"<img src='{img.name}' alt='sensitivity grid'>")
            if extra:
                img2 = figures.sensitivity_grid(
                    cs, to / f"sensitivity_{pname}_other.png", metric=metric, parameters=params,
                    layout=extra, title=f"{name}: {pname} — other parameters",
                )
                parts.append(f"<img src='{img2.name}' alt='other parameters'>")
            th = threshold_table(analysis.summary_rows(rows, pname, metric, params, factor))
            atomic_write(to / f"thresholds_{pname}.csv", _csv_text(THRESHOLD_COLUMNS, th))
            rule = "the failure rule" + (f" or relative RMSE > {factor:g}" if factor else "")
            parts.append(_html_table(
                THRESHOLD_COLUMNS, th,
                f"Failure thresholds (first failing level each side of nominal, by {rule}), "
                "brackets [last passing, first failing], coverage and worst relative RMSE "
                "(mean over seeds, vs the unperturbed run)",
            ))
            worst = analysis.worst_runs(rows, pname, metric)
            labels = sorted({lb for lb, _ in worst})
            for label in labels:
                panels = []
                for (lb, par), row in sorted(worst.items()):
                    if lb != label:
                        continue
                    rec = store.load(row["run_id"], trajectories=True)
                    panels.append((par, rec, row))
                safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)
                img3 = figures.gallery(
                    panels, to / f"gallery_{pname}_{safe}.png", metric=metric, parameters=params,
                    title=f"{label}: worst run per parameter ({pname})",
                )
                parts.append(f"<h3>Trajectory gallery: {html.escape(label)}</h3>")
                parts.append(f"<img src='{img3.name}' alt='trajectory gallery {html.escape(label)}'>")
        elif kind == "grid":
            axes = [(a, v) for a, v in proto.get("axes", [])]
            maps = analysis.heatmaps(rows, pname, metric, axes)
            if not maps:
                continue
            img = figures.heatmap_figure(maps, to / f"heatmap_{pname}.png", metric=metric,
                                         title=f"{name}: {pname} — {metric} per cell (mean over seeds)")
            parts.append(f"<h2>Grid: protocol <code>{html.escape(pname)}</code></h2>")
            parts.append(f"<img src='{img.name}' alt='heatmap'>")
            cells = []
            for hm in maps:
                for i, rv in enumerate(hm.row_levels):
                    for j, cv in enumerate(hm.col_levels):
                        if hm.n[i, j]:
                            cells.append({"estimator": hm.label, hm.row_axis: rv, hm.col_axis: cv,
                                          metric: float(hm.mean[i, j]), "runs": int(hm.n[i, j]),
                                          "failed": int(hm.failed[i, j])})
            cols = ["estimator", maps[0].row_axis, maps[0].col_axis, metric, "runs", "failed"]
            atomic_write(to / f"heatmap_{pname}.csv", _csv_text(cols, cells))
            parts.append(_html_table(cols, cells, f"{metric} per grid cell"))
        elif kind == "list":
            sel = [r for r in rows if r.get("protocol") == pname]
            cols = ["label", "parameter", "seed", "status", metric, "coverage", "reason"]
            parts.append(f"<h2>Runs: protocol <code>{html.escape(pname)}</code></h2>")
            parts.append(_html_table(cols, sel))

    base = [r for r in rows if r.get("protocol") == "baseline"]
    if base:
        cols = ["label", "sequence", "seed", "status", "ate_rmse", "penalised_rmse", "coverage", "duration"]
        parts.append("<h2>Unperturbed runs (the baseline of relative RMSE)</h2>")
        parts.append(_html_table(cols, base))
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
    parts.append("<p>Full table: <a href='results.csv'>results.csv</a>.</p>")
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'>"
        f"<title>vio-gym report: {html.escape(name)}</title><style>{_CSS}</style></head><body>"
        + "\n".join(parts)
        + "</body></html>"
    )
    return atomic_write(to / "index.html", page)
