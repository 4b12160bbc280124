"""The card's statements about scheduled events: does the estimator recover, and how fast?

Read from the results table's event columns (``event<i>_*``, :mod:`vio_gym.metrics.events`):
the runs of one card are grouped by event (its label: wrapper, argument, level, onset,
duration), and each group gets one statement that says only what its runs show:

- every run recovered (or was unaffected): "Recovers from <event> within <the slowest
  recovery> s (<n> of <n> seeds; ...)";
- every run unaffected: "Unaffected by <event>: ...";
- some did not: "Does not recover from <event> on <k> of <n> seeds (...)", naming failures
  and the time from the onset to them;
- runs that ended, or were not tracking, before the onset say nothing about the event
  and are counted as such.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

from vio_gym.card.model import Statement

#: The anchor of the card's section on scheduled events.
ANCHOR = "events"


def _events_of(row: Mapping[str, Any]) -> list[dict[str, Any]]:
    out = []
    i = 0
    while f"event{i}_outcome" in row or f"event{i}_label" in row:
        pre = f"event{i}_"
        out.append({k[len(pre):]: v for k, v in row.items() if k.startswith(pre)})
        i += 1
    return out


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _s(x: float) -> str:
    return f"{x:.2g}" if x < 1 else f"{x:.1f}"


def event_statements(rows: Sequence[Mapping[str, Any]]) -> list[Statement]:
    """One statement per scheduled event of ``rows`` (one card's runs, harness errors left
    out); [] when no run has one."""
    groups: dict[str, list[tuple[Mapping[str, Any], dict[str, Any]]]] = defaultdict(list)
    for r in rows:
        if r.get("status") == "error":
            continue
        for e in _events_of(r):
            if e.get("label"):
                groups[str(e["label"])].append((r, e))
    out = []
    for label in sorted(groups):
        out.append(_statement(label, groups[label]))
    return out


def _statement(label: str, runs: Sequence[tuple[Mapping[str, Any], dict[str, Any]]]) -> Statement:
    ids = tuple(r["run_id"] for r, _ in runs)
    seen = [(r, e) for r, e in runs if e.get("outcome") not in (None, "not reached", "not tracking")]
    unseen = len(runs) - len(seen)
    tail = f"; {unseen} run{'s' if unseen != 1 else ''} ended or had lost track before the onset" if unseen else ""
    n = len(seen)
    if not n:
        return Statement(f"No evidence about {label}: every run ended or had lost track before its onset.",
                         ANCHOR, ids)
    seeds = f"{n} of {n} run{'s' if n != 1 else ''}"
    bad = [(r, e) for r, e in seen if e.get("outcome") in ("does not recover", "failed")]
    growth = [g for _, e in seen if (g := _num(e.get("growth_2s"))) is not None]
    grow = f", error growth over 2 s at most {_s(max(growth))} m" if growth else ""
    if not bad:
        if all(e.get("outcome") == "unaffected" for _, e in seen):
            return Statement(f"Unaffected by {label}: the error rate stayed under its bound ({seeds}{grow}){tail}.",
                             ANCHOR, ids)
        times = [_num(e.get("recovery_time")) or 0.0 for _, e in seen]
        reinit = sum(int(e.get("reinitialisations") or 0) for _, e in seen)
        offs = [o for _, e in seen if (o := _num(e.get("offset_position"))) is not None]
        heads = [abs(h) for _, e in seen if (h := _num(e.get("offset_heading"))) is not None]
        extra = grow
        if reinit:
            extra += f", {reinit} re-initialisation{'s' if reinit != 1 else ''}"
        if offs:
            extra += f", lasting offset up to {_s(max(offs))} m"
        if heads:
            extra += f" and {_s(max(heads))} deg of heading"
        return Statement(f"Recovers from {label} within {_s(max(times))} s ({seeds}{extra}){tail}.", ANCHOR, ids)
    fails = [e for _, e in bad if e.get("outcome") == "failed"]
    what = []
    if fails:
        after = [a for e in fails if (a := _num(e.get("failure_after"))) is not None]
        reasons = sorted({str(e.get("failure_reason")) for e in fails if e.get("failure_reason")})
        when = f" {_s(min(after))}–{_s(max(after))} s after the onset" if len(after) > 1 else (
            f" {_s(after[0])} s after the onset" if after else "")
        what.append(f"{len(fails)} failed ({', '.join(reasons) or 'failure'}){when}")
    stuck = len(bad) - len(fails)
    if stuck:
        what.append(f"{stuck} tracked on with the error rate above its bound to the end")
    ok = n - len(bad)
    if ok:
        times = [_num(e.get("recovery_time")) or 0.0 for r, e in seen if (r, e) not in bad]
        what.append(f"{ok} recovered within {_s(max(times))} s")
    return Statement(f"Does not recover from {label} on {len(bad)} of {n} runs: {'; '.join(what)}{tail}.",
                     ANCHOR, ids)


def markdown_section(statements: Sequence[Statement]) -> list[str]:
    """The card's Markdown section of event evidence (lines; [] without events)."""
    mine = [s for s in statements if s.anchor == ANCHOR]
    if not mine:
        return []
    out = ["", f'<a id="{ANCHOR}"></a>', "## Scheduled events", "",
           "Per event, the runs it was measured on (record.json of each holds the event's metrics; the "
           "sweep's report draws their timelines). Metrics: docs/events.md, \"Event metrics\".", ""]
    for s in mine:
        out.append(f"- {s.text} Runs: {', '.join(f'`{r}`' for r in s.run_ids)}.")
    return out


def html_section(statements: Sequence[Statement]) -> list[str]:
    """The card's HTML section of event evidence (parts; [] without events)."""
    import html

    mine = [s for s in statements if s.anchor == ANCHOR]
    if not mine:
        return []
    out = [f"<h2 id='{ANCHOR}'>Scheduled events</h2>",
           "<p>Per event, the runs it was measured on (record.json of each holds the event's metrics; the "
           "sweep's report draws their timelines).</p><ul>"]
    out += [f"<li>{html.escape(s.text)} Runs: {html.escape(', '.join(s.run_ids))}.</li>" for s in mine]
    out.append("</ul>")
    return out
