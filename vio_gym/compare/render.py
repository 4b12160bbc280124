"""A comparison as a Markdown summary (for a CI log), JSON (for machines) and JUnit XML
(one test case per parameter, a failure where NEW is worse, skipped where inconclusive)."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from typing import Any

from vio_gym.card.render import json_values
from vio_gym.compare.comparison import CellDiff, Comparison, ComparisonReport, GroupResult, Shift
from vio_gym.report.labels import LevelAxis, format_number

FORMAT = "vio_gym-compare/1"
_MARK = {"worse": "WORSE", "better": "better", "same": "same", "inconclusive": "INCONCLUSIVE"}
_EXIT_TEXT = {0: "no regression beyond the tolerance", 1: "regression beyond tolerance",
              3: "inconclusive: no regression shown, and no equivalence either"}


def _ci(g: GroupResult) -> str:
    if g.accuracy.ci is None:
        return "–"
    lo, hi = g.accuracy.ci
    return f"[{lo:.3g}, {hi:.3g}]"


def _level(axis: LevelAxis | None, v: float | None) -> str:
    if v is None:
        return "none"
    return axis.value_text(v) if axis is not None else format_number(v)


def _shift_text(g: GroupResult) -> str:
    parts = []
    for s in g.shifts:
        if s.moved == "none":
            continue
        parts.append(f"{s.side}: fails at {_level(g.axis, s.base_failing)} → {_level(g.axis, s.new_failing)} "
                     f"({s.moved})")
    return "; ".join(parts) or "–"


def to_markdown(report: ComparisonReport) -> str:
    """The summary a CI log shows: verdicts per parameter, then what changed."""
    out = []
    st = report.settings
    for c in report.comparisons:
        out.append(f"## vio-gym compare: {c.new_label} ({c.new}) against {c.base_label} ({c.base}): "
                   f"**{_MARK[c.verdict]}**")
        out.append("")
        out.append(f"Metric `{c.metric}`; paired by {c.pairing}; α = {c.alpha:g} for `worse`/`better` (family-wise: "
                   f"Holm over the parameters and the pooled test); `same` needs equivalence shown at "
                   f"{c.equivalence_alpha:g}: the error ratio within ±{c.tolerance * 100:g} % (two one-sided tests) "
                   f"and fewer than {c.failure_margin * 100:g} % of the pairs failing only in NEW. A run of either "
                   f"folder is tolerated when it {st.get('criterion', '')}.")
        extra = []
        if c.unpaired_base or c.unpaired_new:
            extra.append(f"unpaired runs: {c.unpaired_base} only in BASE, {c.unpaired_new} only in NEW")
        if c.errors_base or c.errors_new:
            extra.append(f"harness errors left out: {c.errors_base} in BASE, {c.errors_new} in NEW")
        if c.copies:
            extra.append(f"{c.copies} copies of the unperturbed run (a parameter at its identity level) counted once "
                         "in the pooled test")
        if extra:
            out.append("")
            out.append("; ".join(extra) + ".")
        out += ["", "| parameter | verdict | pairs | median ratio NEW/BASE | interval | Holm p: accuracy | "
                    "new failures | fixed | Holm p: failures (worse / better) | equivalence p: ratio / failures | "
                    "threshold shift | why |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for g in (*c.groups, c.overall):
            out.append(f"| {g.title} | {_MARK[g.verdict]} | {g.pairs} | {format_number(g.accuracy.median_ratio)} | "
                       f"{_ci(g)} | {g.p_accuracy:.3g} | {len(g.new_failures)} | {len(g.fixed)} | "
                       f"{g.p_worse:.3g} / {g.p_better:.3g} | {g.p_equivalent:.3g} / {g.p_failures_within:.3g} | "
                       f"{_shift_text(g)} | {g.why.replace('|', '/')} |")
        undecided = [g for g in c.groups if g.verdict == "inconclusive"]
        if undecided:
            out += ["", "### What would decide the inconclusive ones", ""]
            out += [f"- {g.title}: {g.decide}" for g in undecided]
        changed = [g for g in c.groups if g.new_failures or g.fixed]
        if changed:
            out += ["", "### Failures that changed", ""]
            for g in changed:
                for t in g.new_failures:
                    out.append(f"- new failure, {g.title}: {t}")
                for t in g.fixed:
                    out.append(f"- fixed, {g.title}: {t}")
        moved = [d for d in c.cells if math.isfinite(d.ratio) and abs(math.log(max(d.ratio, 1e-300)))
                 > math.log(1.0 + c.tolerance)]
        if moved:
            out += ["", f"### Points whose error changed by more than {c.tolerance * 100:g} %", "",
                    "| parameter | point | seeds | BASE [m] | NEW [m] | ratio |", "|---|---|---|---|---|---|"]
            for d in sorted(moved, key=lambda d: -abs(math.log(d.ratio)))[:30]:
                seeds = ",".join(map(str, d.seeds_new)) if d.seeds_new == d.seeds_base else \
                    f"{','.join(map(str, d.seeds_base))} / {','.join(map(str, d.seeds_new))}"
                out.append(f"| {d.group} | {d.point} | {seeds} | {format_number(d.base)} | {format_number(d.new)} | "
                           f"{d.ratio:.3g} |")
            if len(moved) > 30:
                out.append(f"\n({len(moved) - 30} more in the JSON output.)")
        out.append("")
    verdict = report.verdict
    out.append(f"**Verdict: {_MARK[verdict]}** (exit code {report.exit_code}: {_EXIT_TEXT[report.exit_code]})")
    return "\n".join(out) + "\n"


def _jsonable(v: Any) -> Any:
    return json_values(v, {Shift: lambda s: {"moved": s.moved}, CellDiff: lambda c: {"ratio": c.ratio}})


def to_json(report: ComparisonReport) -> dict[str, Any]:
    """Everything: settings, verdicts, tests, threshold shifts and every paired point."""
    comps = []
    for c in report.comparisons:
        d = _jsonable(c)
        d["verdict"] = c.verdict
        comps.append(d)
    return {"format": FORMAT, "verdict": report.verdict, "exit_code": report.exit_code,
            "settings": _jsonable(dict(report.settings)), "comparisons": comps}


def to_json_text(report: ComparisonReport) -> str:
    return json.dumps(to_json(report), indent=1, sort_keys=True, allow_nan=False)


def to_junit(report: ComparisonReport) -> str:
    """JUnit XML: a test suite per estimator pair, a test case per parameter (and
    ``overall``), a ``<failure>`` where NEW is worse, ``<skipped>`` where inconclusive
    (with what would decide it)."""
    root = ET.Element("testsuites", name="vio-gym compare")
    for c in report.comparisons:
        cases: list[tuple[GroupResult, Comparison]] = [(g, c) for g in (*c.groups, c.overall)]
        suite = ET.SubElement(root, "testsuite", name=f"{c.new_label} vs {c.base_label}", tests=str(len(cases)),
                              failures=str(sum(g.verdict == "worse" for g, _ in cases)), errors="0",
                              skipped=str(sum(g.verdict == "inconclusive" for g, _ in cases)))
        for g, _ in cases:
            case = ET.SubElement(suite, "testcase", classname=f"vio_gym.compare.{c.new_label}", name=g.title)
            if g.verdict == "worse":
                fail = ET.SubElement(case, "failure", message=f"worse: {g.why}", type="regression")
                fail.text = "\n".join(("new failures:", *g.new_failures)) if g.new_failures else g.why
            elif g.verdict == "inconclusive":
                skip = ET.SubElement(case, "skipped", message=f"inconclusive: {g.why}")
                skip.text = f"would decide: {g.decide}"
            else:
                out = ET.SubElement(case, "system-out")
                out.text = f"{g.verdict}: {g.why}"
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"
