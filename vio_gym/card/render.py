"""A robustness card as Markdown, HTML (one page, readable at 1280 px) and JSON.

:func:`write_cards` writes ``<label>--<sequence>.md``, ``.html`` and ``.json`` per card
and an ``index.html`` listing them, atomically, into the cards folder.
"""

from __future__ import annotations

import dataclasses
import html
import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.card.events import html_section, markdown_section  # scheduled events (issue 29)
from vio_gym.card.model import FORMAT, Card, ParameterCard, Side
from vio_gym.report.labels import LevelAxis, format_number, metric_label


def json_values(v: Any, extras: Mapping[type, Callable[[Any], dict[str, Any]]] | None = None) -> Any:
    """``v`` as JSON values: dataclasses as objects of their fields (plus ``extras[type](v)``,
    e.g. properties), a :class:`LevelAxis` with its label, tuples as lists, non-finite
    floats as null."""
    extras = extras or {}
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, LevelAxis):
        return {**dataclasses.asdict(v), "label": v.label}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        out = {f.name: json_values(getattr(v, f.name), extras) for f in dataclasses.fields(v)}
        more = extras.get(type(v))
        if more is not None:
            out.update({k: json_values(x, extras) for k, x in more(v).items()})
        return out
    if isinstance(v, (list, tuple)):
        return [json_values(x, extras) for x in v]
    if isinstance(v, dict):
        return {str(k): json_values(x, extras) for k, x in v.items()}
    return v


_CARD_EXTRAS: dict[type, Callable[[Any], dict[str, Any]]] = {
    Side: lambda s: {"reached": s.reached, "width": s.width},
    ParameterCard: lambda p: {"anchor": p.anchor},
}


def to_json(card: Card) -> dict[str, Any]:
    """The card as JSON values (``format``: ``vio_gym-card/1``)."""
    doc = json_values(card, _CARD_EXTRAS)
    doc["format"] = FORMAT
    doc["name"] = card.name
    doc["criterion"]["text"] = card.criterion.describe()
    return doc


def _title(card: Card) -> str:
    where = ", ".join(card.sequences)
    return f"Robustness card: {card.label} on {where}" + (" (pooled)" if card.pooled else "")


def _level(axis: LevelAxis, v: Any) -> str:
    return "–" if v is None else axis.value_text(v)


def _side_cells(p: ParameterCard, s: Side) -> tuple[str, str]:
    ax = p.axis
    if s.swept_to is None:
        return "not swept", "–"
    tol = _level(ax, s.tolerated) if s.tolerated is not None else "none (first level fails)"
    fail = _level(ax, s.failing) if s.reached else f"not reached (swept to {_level(ax, s.swept_to)})"
    return tol, fail


def _seeds(seeds: Sequence[int]) -> str:
    return ", ".join(str(s) for s in seeds) or "–"


def _rows(card: Card) -> dict[str, list[list[str]]]:
    """The card's tables as text cells (shared by Markdown and HTML)."""
    t: dict[str, list[list[str]]] = {}
    t["nominal"] = [[metric_label(s.metric), format_number(s.median),
                     f"{format_number(s.low)} – {format_number(s.high)}", str(s.n)] for s in card.nominal]
    t["intervals"] = []
    for p in card.parameters:
        lo_tol, lo_fail = _side_cells(p, p.below)
        hi_tol, hi_fail = _side_cells(p, p.above)
        src = sorted({s.source for s in (p.below, p.above) if s.swept_to is not None})
        t["intervals"].append([p.axis.title, lo_fail, lo_tol, _level(p.axis, p.nominal), hi_tol, hi_fail,
                               " + ".join(src), _seeds(sorted(set(p.below.seeds) | set(p.above.seeds))),
                               p.anchor])
    t["envelope"] = []
    for env in card.envelopes:
        for row in env.rows:
            t["envelope"].append([
                env.across.value_text(row.value),
                "none (smallest level fails)" if row.tracks_up_to is None else env.along.value_text(row.tracks_up_to),
                (f"not reached (to {env.along.value_text(row.swept_to)})" if row.first_failing is None
                 else env.along.value_text(row.first_failing)) + (" (non-monotone: a larger level tracks again)"
                                                                   if row.non_monotone else ""),
                "; ".join(row.why) or "–", _seeds(row.seeds), env.anchor])
    t["modes"] = [[m, str(n), ", ".join(w) + (" …" if n > len(w) else "")] for m, n, w in card.failure_modes]
    for p in card.parameters:
        t[p.anchor] = [[_level(p.axis, lv.level), str(lv.runs), str(lv.passed), "; ".join(lv.reasons) or "–",
                        format_number(lv.median_rmse), _seeds(lv.seeds)] for lv in p.levels]
    return t


_INTERVAL_HEAD = ["parameter", "fails at (below)", "tolerated down to", "nominal", "tolerated up to",
                  "fails at (above)", "read from", "seeds"]
_NOMINAL_HEAD = ["metric (unperturbed)", "median", "spread (min – max)", "seeds"]
_ENVELOPE_HEAD = ["across", "tolerated up to", "first not tolerated", "why not", "seeds"]
_MODES_HEAD = ["failure mode", "runs", "where"]
_LEVEL_HEAD = ["level", "runs", "tolerated", "why not", "median penalised RMSE [m]", "seeds"]


def _md_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def cell(x: str) -> str:
        return str(x).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def to_markdown(card: Card) -> str:
    """The card as Markdown (anchors link each statement to its evidence)."""
    t = _rows(card)
    rep = card.reproduce
    out = [f"# {_title(card)}", ""]
    out.append(f"*Scenario `{rep.get('scenario')}`, {rep.get('runs')} runs, seeds {_seeds(rep.get('seeds', []))}; "
               f"estimator `{card.estimator}` version {', '.join(rep.get('versions', {}).get('estimator', ['?']))}; "
               f"vio_gym {', '.join(rep.get('versions', {}).get('vio_gym', ['?']))}.*")
    if card.pooled:
        out.append(f"*Pooled over {len(card.sequences)} sequences: a level fails if it fails on any of them.*")
    out += ["", f"**Criterion**: a run is tolerated when it {card.criterion.describe()}.", ""]
    out += ["## Deployment statements", ""]
    for i, s in enumerate(card.statements, 1):
        out.append(f"{i}. {s.text} ([evidence](#{s.anchor}))")
    out += ["", '<a id="nominal"></a>', "## Nominal accuracy", ""]
    out.append(_md_table(_NOMINAL_HEAD, t["nominal"]) if t["nominal"] else "No unperturbed run in this folder.")
    if card.nominal_outcomes:
        out += ["", "Unperturbed runs: " + "; ".join(card.nominal_outcomes) + "."]
    out += ["", "## Tolerated intervals", ""]
    if t["intervals"]:
        out.append(_md_table(_INTERVAL_HEAD, [r[:-1] for r in t["intervals"]]))
    else:
        out.append("No one-at-a-time parameter in this sweep.")
    for env in card.envelopes:
        out += ["", f'<a id="{env.anchor}"></a>', f"## Envelope: {env.along.title} × {env.across.title} "
                f"(protocol `{env.protocol}`)", "",
                f"For each {env.across.label}: the largest {env.along.label} still tolerated (the criterion "
                "above: tracking, and penalised RMSE within the bound), walking up from the smallest.", ""]
        out.append(_md_table(_ENVELOPE_HEAD, [r[:-1] for r in t["envelope"] if r[-1] == env.anchor]))
    out += ["", "## Failure modes seen", ""]
    out.append(_md_table(_MODES_HEAD, t["modes"]) if t["modes"] else "None: every run tracked.")
    if card.harness_errors:
        out += ["", f"{card.harness_errors} runs ended in a harness error (not a result of the estimator; left out "
                    "of this card): run the sweep again to rerun them."]
    out += markdown_section(card.statements)
    out += ["", "## Evidence", ""]
    for p in card.parameters:
        out += [f'<a id="{p.anchor}"></a>', f"### {p.axis.title} (protocol `{p.protocol}`, parameter "
                f"`{p.parameter}`)", "", f"Levels: {p.axis.label}; nominal {_level(p.axis, p.nominal)}.", ""]
        out.append(_md_table(_LEVEL_HEAD, t[p.anchor]))
        for s in (p.below, p.above):
            if s.note:
                out.append(f"\n{s.side}: {s.note} (seeds {_seeds(s.seeds)}).")
        out.append("")
    out += ["## Reproduce", "", "```"]
    out += list(rep.get("commands", []))
    out += ["```", "", "```yaml", _setup(rep), "```", ""]
    return "\n".join(out)


def _setup(rep: dict[str, Any]) -> str:
    """What the runs were, as YAML (estimator, sequences, failure rule, seeds, versions)."""
    import yaml

    keep = {k: rep[k] for k in ("estimator", "sequences", "failure_rule", "ground_truth", "seeds") if k in rep}
    keep["versions"] = {k: ", ".join(v) for k, v in rep.get("versions", {}).items()}
    return yaml.safe_dump(keep, sort_keys=True, default_flow_style=None, allow_unicode=True, width=100).rstrip()


_CSS = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1180px; padding: 0 1em; color: #222; line-height: 1.45; }
.scroll { overflow-x: auto; max-width: 100%; margin: .8em 0; }
table { border-collapse: collapse; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
td { max-width: 32em; overflow-wrap: anywhere; }
ol li { margin: .35em 0; }
pre { background: #f6f6f6; padding: .6em; overflow-x: auto; white-space: pre-wrap; overflow-wrap: anywhere; }
.meta { color: #555; }
"""


def _html_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<div class='scroll'><table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table></div>"


def to_html(card: Card, *, report: str | None = None) -> str:
    """The card as one HTML page; ``report``: a link to the sweep's report, if any."""
    t = _rows(card)
    rep = card.reproduce
    e = html.escape
    parts = [f"<h1>{e(_title(card))}</h1>"]
    parts.append(f"<p class='meta'>Scenario <code>{e(str(rep.get('scenario')))}</code>, {rep.get('runs')} runs, "
                 f"seeds {e(_seeds(rep.get('seeds', [])))}; estimator <code>{e(card.estimator)}</code> version "
                 f"{e(', '.join(rep.get('versions', {}).get('estimator', ['?'])))}; vio_gym "
                 f"{e(', '.join(rep.get('versions', {}).get('vio_gym', ['?'])))}"
                 + (f"; pooled over {len(card.sequences)} sequences" if card.pooled else "")
                 + (f". <a href='{e(report)}'>Figures: the sweep's report</a>" if report else "") + ".</p>")
    parts.append(f"<p><b>Criterion</b>: a run is tolerated when it {e(card.criterion.describe())}.</p>")
    parts.append("<h2>Deployment statements</h2><ol>")
    parts += [f"<li>{e(s.text)} (<a href='#{e(s.anchor)}'>evidence</a>)</li>" for s in card.statements]
    parts.append("</ol>")
    parts.append("<h2 id='nominal'>Nominal accuracy</h2>")
    parts.append(_html_table(_NOMINAL_HEAD, t["nominal"]) if t["nominal"] else "<p>No unperturbed run.</p>")
    parts.append("<h2>Tolerated intervals</h2>")
    parts.append(_html_table(_INTERVAL_HEAD, [r[:-1] for r in t["intervals"]]) if t["intervals"]
                 else "<p>No one-at-a-time parameter in this sweep.</p>")
    for env in card.envelopes:
        parts.append(f"<h2 id='{e(env.anchor)}'>Envelope: {e(env.along.title)} × {e(env.across.title)}</h2>")
        parts.append(f"<p>For each {e(env.across.label)}: the largest {e(env.along.label)} still tolerated (the "
                     "criterion above: tracking, and penalised RMSE within the bound), walking up from the "
                     "smallest.</p>")
        parts.append(_html_table(_ENVELOPE_HEAD, [r[:-1] for r in t["envelope"] if r[-1] == env.anchor]))
    parts.append("<h2>Failure modes seen</h2>")
    parts.append(_html_table(_MODES_HEAD, t["modes"]) if t["modes"] else "<p>None: every run tracked.</p>")
    if card.harness_errors:
        parts.append(f"<p>{card.harness_errors} runs ended in a harness error (left out of this card).</p>")
    parts += html_section(card.statements)
    parts.append("<h2>Evidence</h2>")
    for p in card.parameters:
        parts.append(f"<h3 id='{e(p.anchor)}'>{e(p.axis.title)} <small>(protocol {e(p.protocol)}, parameter "
                     f"{e(p.parameter)})</small></h3>")
        parts.append(f"<p>Levels: {e(p.axis.label)}; nominal {e(_level(p.axis, p.nominal))}.</p>")
        parts.append(_html_table(_LEVEL_HEAD, t[p.anchor]))
        for s in (p.below, p.above):
            if s.note:
                parts.append(f"<p>{e(s.side)}: {e(s.note)} (seeds {e(_seeds(s.seeds))}).</p>")
    parts.append("<h2>Reproduce</h2><pre>" + e("\n".join(rep.get("commands", []))) + "</pre>")
    parts.append("<pre>" + e(_setup(rep)) + "</pre>")
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            f"<title>{e(_title(card))}</title><style>{_CSS}</style></head><body>" + "\n".join(parts)
            + "</body></html>")


def write_cards(cards: Sequence[Card], out: str | Path, *, report: Path | None = None) -> list[Path]:
    """Write every card as ``.md``, ``.html`` and ``.json`` into ``out`` and an
    ``index.html``; returns the Markdown files. ``report``: the sweep's report page,
    linked from each card when it exists."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    link = None
    if report is not None and Path(report).is_file():
        import os

        link = os.path.relpath(Path(report).resolve(), out.resolve())
    written = []
    for c in cards:
        written.append(atomic_write(out / f"{c.name}.md", to_markdown(c)))
        atomic_write(out / f"{c.name}.html", to_html(c, report=link))
        atomic_write(out / f"{c.name}.json", json.dumps(to_json(c), indent=1, sort_keys=True, allow_nan=False))
    items = "".join(f"<li><a href='{html.escape(c.name)}.html'>{html.escape(_title(c))}</a> "
                    f"(<a href='{html.escape(c.name)}.md'>Markdown</a>, <a href='{html.escape(c.name)}.json'>JSON</a>)"
                    f"<ol>{''.join(f'<li>{html.escape(s.text)}</li>' for s in c.statements)}</ol></li>"
                    for c in cards)
    atomic_write(out / "index.html", "<!DOCTYPE html><html><head><meta charset='utf-8'><title>Robustness cards"
                 f"</title><style>{_CSS}</style></head><body><h1>Robustness cards</h1><ul>{items}</ul></body></html>")
    return written
