"""Event timelines of a sweep's report: what happened when a scheduled fault struck.

One PNG per run with scheduled events (``timeline_<run_id>.png``, at most
:data:`MAX_FIGURES` runs, failures first): the events shaded over the run, the
estimator's status frame by frame, the online position error since the first event's
anchor (:mod:`vio_gym.metrics.events`) and, below, the error rate with each event's
recovery bound; onsets, recoveries and failures marked. The page's section also has one
row per event (``events.csv``): its outcome, error growth, recovery time, failure and
lasting offset.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.errors import StoreError, warn_data
from vio_gym.metrics.events import event_label

#: Most timeline figures a report draws (one per run).
MAX_FIGURES = 24

#: Status colours: OK, NOT_INITIALIZED, LOST.
_STATUS_COLORS = {0: "#4caf50", 1: "#9e9e9e", 2: "#e53935"}
_STATUS_NAMES = {0: "OK", 1: "not initialised", 2: "lost"}
_EVENT_COLORS = ("#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")

#: Columns of the events table (``events.csv``).
EVENT_COLUMNS = ("label", "sequence", "seed", "event", "models", "outcome", "growth_1s", "growth_2s",
                 "growth_5s", "growth_10s", "rmse_5s", "failure_after", "failure_reason", "recovery_time",
                 "reinitialisations", "frames_not_ok", "offset_position", "offset_heading", "peak_rate",
                 "rate_bound", "run_id")


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def timeline_figure(events: Sequence[Mapping[str, Any]], timeline: Mapping[str, Any], path: Path, *,
                    title: str = "") -> Path:
    """Draw one run's timeline (see the module docstring) into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array([_num(x) for x in timeline.get("t", [])])
    status = np.array([int(x) for x in timeline.get("status", [])], dtype=np.int64)
    err = np.array([_num(x) for x in timeline.get("error", [])])
    rate = np.array([_num(x) for x in timeline.get("rate", [])])
    t_end = float(t[-1]) if t.size else max([float(e.get("start", 0.0)) for e in events] + [1.0])
    fig, (ax_s, ax_e, ax_r) = plt.subplots(3, 1, figsize=(9.0, 5.6), sharex=True,
                                           gridspec_kw={"height_ratios": [0.55, 2.0, 1.4], "hspace": 0.12})
    # status strip: one bar per stretch of equal status
    if t.size:
        cuts = np.flatnonzero(np.diff(status)) + 1
        starts = np.concatenate([[0], cuts])
        ends = np.concatenate([cuts, [t.size]])
        for a, b in zip(starts, ends):
            t1 = t[b] if b < t.size else t[-1]
            ax_s.axvspan(t[a], t1, color=_STATUS_COLORS.get(int(status[a]), "k"), lw=0)
    ax_s.set_yticks([])
    ax_s.set_ylabel("status", rotation=0, ha="right", va="center")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in _STATUS_COLORS.values()]
    ax_s.legend(handles, list(_STATUS_NAMES.values()), loc="lower left", bbox_to_anchor=(1.005, -0.4),
                fontsize=7, frameon=False)
    for i, e in enumerate(events):
        c = _EVENT_COLORS[i % len(_EVENT_COLORS)]
        t0 = float(e.get("start", 0.0))
        t1 = t_end if e.get("end") is None else float(e["end"])
        for ax in (ax_e, ax_r):
            ax.axvspan(t0, max(t1, t0 + 1e-3), color=c, alpha=0.12, lw=0)
            ax.axvline(t0, color=c, lw=1.0)
        rec = e.get("recovery_time")
        if e.get("outcome") == "recovered" and rec is not None and rec > 0:
            for ax in (ax_e, ax_r):
                ax.axvline(t0 + rec, color=c, lw=1.0, ls="--")
        if e.get("failure_after") is not None:
            ax_e.axvline(t0 + float(e["failure_after"]), color="#e53935", lw=1.2, ls=":")
        bound = e.get("rate_bound")
        if bound:
            ax_r.hlines(bound, t0, t1, color=c, lw=1.0, ls="--")
        ax_e.plot([], [], color=c, lw=6, alpha=0.3, label=_wrap(f"{event_label(e)}: {_outcome(e)}", 34))
    if t.size:
        ax_e.plot(t, err, color="k", lw=1.0)
        bounds = [float(e["rate_bound"]) for e in events if e.get("rate_bound")]
        floor = min(bounds) / 30 if bounds else 1e-4
        # breaks where undefined; the log axis starts a little below the lowest bound
        shown = np.where(np.isfinite(rate), np.maximum(rate, floor), np.nan)
        ax_r.plot(t, shown, color="k", lw=0.8)
        if np.any(np.isfinite(rate)):
            ax_r.set_yscale("log")
            ax_r.set_ylim(floor * 0.8, max([float(np.nanmax(shown))] + bounds) * 2.0)
        if np.any(np.isfinite(err)):
            ax_e.set_ylim(0.0, max(float(np.nanmax(err)) * 1.1, 1e-3))
    ax_e.set_ylabel("error since 1st onset [m]" if len(events) > 1 else "error since onset [m]")
    ax_e.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False)
    ax_r.set_ylabel("error rate [m/s]")
    ax_r.set_xlabel("time since the first frame [s]")
    t0_axis = float(t[0]) if t.size else 0.0
    ax_r.set_xlim(t0_axis, t_end + 0.01 * (t_end - t0_axis))
    if title:
        ax_s.set_title(_wrap(title, 95), fontsize=9)
    from vio_gym.atomic import atomic_write

    def write(fh: Any) -> None:
        fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")

    try:
        atomic_write(path, write)
    finally:
        plt.close(fig)
    return path


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text


def _outcome(e: Mapping[str, Any]) -> str:
    out = e.get("outcome") or "not measured"
    if out == "recovered" and e.get("recovery_time") is not None:
        return f"recovered in {float(e['recovery_time']):.2f} s"
    if out == "failed" and e.get("failure_after") is not None:
        return f"failed {float(e['failure_after']):.2f} s after onset ({e.get('failure_reason')})"
    return out


def event_rows(records: Sequence[Any]) -> list[dict[str, Any]]:
    """One row per event of the given run records (:data:`EVENT_COLUMNS`)."""
    out = []
    for r in records:
        tags = r.spec.tags or {}
        for e in r.events:
            row = {k: e.get(k) for k in EVENT_COLUMNS}
            row.update(label=tags.get("label", r.spec.estimator), sequence=r.spec.sequence, seed=r.spec.seed,
                       event=event_label(e), run_id=r.run_id)
            out.append(row)
    return out


def page_section(store: Any, rows: Sequence[Mapping[str, Any]], to: Path) -> list[str]:
    """The report's "Events" section (HTML parts; [] when no run has a scheduled event);
    writes the timelines and ``events.csv`` into ``to``."""
    from vio_gym.atomic import atomic_write
    from vio_gym.report.page import _csv_text, _html_table, _safe

    ids = [r["run_id"] for r in rows if r["status"] != "error" and "event0_outcome" in r]
    if not ids:
        return []
    records = []
    for rid in ids:
        try:
            records.append(store.load(rid, trajectories=False))
        except StoreError as exc:
            warn_data(f"{exc.message}; left out of the event timelines", file=exc.file, field=exc.field)
    records = [r for r in records if r.events]
    if not records:
        return []
    table = event_rows(records)
    atomic_write(to / "events.csv", _csv_text(EVENT_COLUMNS, table))
    parts = ["<h2>Events: scheduled faults, error growth and recovery</h2>",
             "<p>Per scheduled event: the online position error since the last OK pose before the onset "
             "(aligned on that pose), the time until the error rate (over the next second) is "
             "back under the bound for 1 s, re-initialisations, and the offset that stays "
             "(docs/events.md, \"Event metrics\"). Machine-readable: <a href='events.csv'>events.csv</a>.</p>"]
    shown = [c for c in EVENT_COLUMNS if c not in ("run_id", "sequence", "rmse_5s", "peak_rate", "rate_bound")]
    parts.append(_html_table(shown, table, headers={
        "growth_1s": "growth 1 s [m]", "growth_2s": "growth 2 s [m]", "growth_5s": "growth 5 s [m]",
        "growth_10s": "growth 10 s [m]", "failure_after": "failure after [s]", "recovery_time": "recovery [s]",
        "reinitialisations": "re-inits", "frames_not_ok": "frames not OK", "offset_position": "offset [m]",
        "offset_heading": "heading offset [deg]"}))
    order = sorted(records, key=lambda r: (r.status != "failed", r.run_id))[:MAX_FIGURES]
    for r in order:
        if not r.timeline:
            continue
        tags = r.spec.tags or {}
        label = tags.get("label", r.spec.estimator)
        title = f"{label}, {r.spec.sequence}, seed {r.spec.seed}: " + "; ".join(event_label(e) for e in r.events)
        img = timeline_figure(r.events, r.timeline, to / f"timeline_{_safe(r.run_id)}.png", title=title)
        parts.append(f"<h3>{html.escape(label)} (run {html.escape(r.run_id)})</h3>")
        parts.append(f"<img src='{img.name}' alt='event timeline of run {html.escape(r.run_id)}'>")
    if len(records) > MAX_FIGURES:
        parts.append(f"<p>{len(records) - MAX_FIGURES} more runs with events: see events.csv.</p>")
    return parts
