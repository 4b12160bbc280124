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
MAIN_METRICS = ("ate_rmse", "ate_pct_path", "penalised_rmse", "final_ate_rmse", "coverage", "silent_divergence")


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
