"""The results table of a sweep: one row per run, exported as text, CSV or Parquet."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError, VioGymError
from vio_gym.sweep.store import BASE_COLUMNS, ResultStore

#: Metrics shown first (others follow alphabetically).
MAIN_METRICS = ("ate_rmse", "ate_pct_path", "penalised_rmse", "final_ate_rmse", "final_span_coverage",
                "final_poses", "final_penalised_rmse", "coverage", "diverged", "silent_divergence")


def results_table(store: ResultStore, *, planned_only: bool = True) -> tuple[list[str], list[dict[str, Any]]]:
    """(columns, rows) of the finished runs; metric columns after the run columns."""
    rows = store.rows(planned_only=planned_only)
    metric_cols = sorted({k for r in rows for k in r} - set(BASE_COLUMNS))
    ordered = [m for m in MAIN_METRICS if m in metric_cols] + [m for m in metric_cols if m not in MAIN_METRICS]
    return list(BASE_COLUMNS) + ordered, rows


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.6g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return str(value)


#: Columns ``vio-gym results`` prints by default (``point`` is parameter=level or the
#: grid axes; ``sequence`` joins them when a sweep has more than one).
NARROW_COLUMNS = ("run_id", "status", "label", "protocol", "point", "seed", "penalised_rmse", "ate_pct_path",
                  "coverage", "diverged", "reason")
_SHORT_NAMES = {"penalised_rmse": "pen_rmse[m]", "ate_pct_path": "ate[%path]", "ate_rmse": "ate[m]",
                "coverage": "cov"}


def final_cell(row: dict[str, Any]) -> str:
    """A run's final ATE as printed: with its span and penalised value when the final
    trajectory covers only part of the mission (``final_partial``), never alone."""
    v = row.get("final_ate_rmse")
    text = f"{v:.4g}" if isinstance(v, float) and math.isfinite(v) else _cell(v)
    if row.get("final_partial") is True and text:
        span = row.get("final_span_coverage")
        pen = row.get("final_penalised_rmse")
        pct = f"{100 * span:.0f} %" if isinstance(span, (int, float)) else "?"
        pen_text = f"{pen:.4g}" if isinstance(pen, (int, float)) else "n/a"
        text += f" ({row.get('final_poses')} poses, {pct} of path; pen. {pen_text})"
    return text


def point_of(row: dict[str, Any]) -> str:
    """Where a run sits in its protocol: ``b_a=0.8``, ``rate=30,dynamics=1`` or empty."""
    if isinstance(row.get("axes"), dict):
        return ",".join(f"{k}={_cell(v)}" for k, v in row["axes"].items())
    if row.get("parameter") is not None:
        level = row.get("level")
        return str(row["parameter"]) + ("" if level is None else f"={_cell(level)}")
    return ""


def select_columns(columns: Sequence[str], rows: Sequence[dict[str, Any]], spec: str | None) -> list[str]:
    """The columns to print: ``None`` the narrow default, ``all`` every column, or a
    comma-separated list (``point`` may be among them); an unknown name raises
    VioGymError naming ``--columns`` with the closest known one."""
    if spec is None:
        out = list(NARROW_COLUMNS)
        if len({r.get("sequence") for r in rows}) > 1:
            out.insert(3, "sequence")
        return [c for c in out if c in columns or c == "point"]
    if spec.strip() == "all":
        return list(columns)
    known = list(columns) + ["point"]
    out = []
    for name in (c.strip() for c in spec.split(",")):
        if not name:
            continue
        if name not in known:
            import difflib

            close = difflib.get_close_matches(name, known, n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise VioGymError(f"unknown column {name!r}{hint}; known: {', '.join(known)}", field="--columns")
        out.append(name)
    if not out:
        raise VioGymError("names no column; give a comma-separated list or 'all'", field="--columns")
    return out


def format_narrow(columns: Sequence[str], rows: Sequence[dict[str, Any]], *, reason_width: int = 30) -> str:
    """The results as a narrow text table: short headers, numbers to 4 significant
    digits, the reason cut to ``reason_width`` characters (``…`` marks a cut)."""
    if not rows:
        return "(no finished runs)"
    heads = [_SHORT_NAMES.get(c, c) for c in columns]
    cells = []
    for r in rows:
        line = []
        for c in columns:
            v = point_of(r) if c == "point" else r.get(c)
            text = f"{v:.4g}" if isinstance(v, float) and math.isfinite(v) else _cell(v)
            if c == "final_ate_rmse":
                text = final_cell(r)
            elif c == "diverged":
                text = "DIVERGED" if v is True else ""
            if c == "reason" and len(text) > reason_width:
                text = text[: reason_width - 1] + "…"
            line.append(text)
        cells.append(line)
    widths = [max(len(h), *(len(row[i]) for row in cells)) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join(line.rstrip() for line in lines)


def format_table(columns: Sequence[str], rows: Sequence[dict[str, Any]], *, max_width: int = 40) -> str:
    """A plain-text table (runs in rows), cells cut at ``max_width`` characters."""
    if not rows:
        return "(no finished runs)"
    cells = [[_cell(r.get(c))[:max_width] for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join(line.rstrip() for line in lines)


def write_csv(path: str | Path, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> Path:
    """Write the table as CSV (atomically); dicts (grid axes) as JSON text."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) if isinstance(r.get(c), (dict, list)) or r.get(c) is None
                    else r.get(c) for c in columns])
    return atomic_write(path, buf.getvalue())


def write_parquet(path: str | Path, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> Path:
    """Write the table as Parquet (atomically); needs pyarrow."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise VioGymError(
            "Parquet export needs pyarrow (pip install 'vio-gym[parquet]'); use --csv", field="--parquet"
        ) from None
    data = {}
    for c in columns:
        vals = [r.get(c) for r in rows]
        if any(isinstance(v, (dict, list)) for v in vals) or c == "level":
            vals = [None if v is None else json.dumps(v) if not isinstance(v, str) else v for v in vals]
        data[c] = vals
    try:
        table = pa.table(data)
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise StoreError(f"cannot build a Parquet table ({exc})") from None
    return atomic_write(path, lambda fh: pq.write_table(table, fh))
