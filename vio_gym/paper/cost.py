"""What a results folder of the paper's protocol holds and what it cost.

*Coverage*: the runs of the full protocol (the scenario the folder was swept from, before
any ``--only``/``--fraction`` cut: :mod:`vio_gym.sweep.subset`) beside the runs the folder
has finished, per system and protocol, and per claim the runs its verdict rests on
(``"openvins b_a: 11/33 runs"``).

*Cost*: per system and protocol, the wall time (each run's ``duration``) and CPU time
(each run's ``run_cpu_time``: its process's CPU, every thread, plus the estimator's child
processes; a run recorded before that metric existed, or whose ``run_cpu_time`` is below
its steps' CPU, counts its estimator steps alone, ``cost_total``, a lower bound, and says
so) summed over the finished runs -- *measured* --
and, when the folder holds only part of a protocol, the mean per run times the runs of
the full protocol -- *extrapolated*, labelled so. Run times are summed, not the sweep's
elapsed time: with N workers the sweep takes about 1/N of it.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

MEASURED, EXTRAPOLATED, NOT_MEASURED = "measured", "extrapolated", "not measured"
#: Columns of ``cost.csv``.
COST_COLUMNS = ("system", "protocol", "runs_done", "runs_full", "runs_planned", "errors", "wall_h", "cpu_h",
                "cpu_recorded", "mean_wall_s", "mean_cpu_s", "full_wall_h", "full_cpu_h", "basis")
ALL = "all"  # the protocol column of a system's total


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _key(tags: Mapping[str, Any], estimator: Any = None) -> tuple[str, str]:
    return str(tags.get("label", estimator)), str(tags.get("protocol"))


@dataclass(frozen=True)
class FullProtocol:
    """The runs of the protocol a folder was swept from (tags of each: label, protocol,
    parameter, level, axes, seed), the folder's filter, and how they were found."""

    runs: tuple[Mapping[str, Any], ...]
    subset: Mapping[str, Any] = field(default_factory=dict)
    source: str = "the folder's plan"
    note: str = ""

    def count(self, label: str, protocol: str | None = None) -> int:
        return sum(r["label"] == label and (protocol is None or r["protocol"] == protocol) for r in self.runs)

    @property
    def labels(self) -> list[str]:
        return list(dict.fromkeys(r["label"] for r in self.runs))

    def protocols(self, label: str) -> list[str]:
        return list(dict.fromkeys(r["protocol"] for r in self.runs if r["label"] == label))


def _tags_of(spec: Any) -> dict[str, Any]:
    """A run's tags (a RunSpec's or a plan entry's ``spec`` dict), with its seed."""
    if isinstance(spec, Mapping):
        tags, est, seed = spec.get("tags") or {}, spec.get("estimator"), spec.get("seed")
    else:
        tags, est, seed = spec.tags or {}, spec.estimator, spec.seed
    label, protocol = _key(tags, est)
    axes = tags.get("axes")
    return {"label": label, "protocol": protocol, "parameter": tags.get("parameter"), "level": tags.get("level"),
            "axes": dict(axes) if isinstance(axes, Mapping) else None, "seed": seed}


def full_protocol(plan: Mapping[str, Any], root: Path | None = None) -> FullProtocol:
    """The full protocol of a folder's ``plan`` (``ResultStore.plan()``).

    Without a subset it is the plan itself. With one (``plan.json``'s
    ``scenario.subset``), the scenario's ``source`` (kept in the plan) is parsed again and
    expanded, as a scenario file at the folder's ``scenario.yaml``, then at the path the
    plan names, then as the bundled scenario of that file name: a ``levels:`` table file is
    read only where :mod:`vio_gym.trust` lets a scenario file read (its folder, the current
    folder, vio_gym's own). When neither
    works, the plan's runs stand in and ``note`` says why.
    """
    summary = plan.get("scenario") or {}
    planned = tuple(_tags_of(r.get("spec") or {}) for r in plan.get("runs", []))
    subset = summary.get("subset") or {}
    if not subset:
        return FullProtocol(planned)
    source = summary.get("source")
    if not isinstance(source, Mapping):
        return FullProtocol(planned, subset, note="the plan keeps no scenario source: the full protocol is unknown; "
                                                  "counts are of the folder's plan")
    from vio_gym.errors import VioGymError
    from vio_gym.sweep.scenario import parse_scenario

    candidates = []
    if root is not None:
        candidates.append(Path(root) / "scenario.yaml")
    if isinstance(summary.get("path"), str) and summary["path"]:
        candidates.append(Path(summary["path"]))
        from vio_gym.sweep.scenario import bundled_dir

        bundled = bundled_dir() / Path(summary["path"]).name  # a bundled scenario, as installed
        if bundled.is_file():
            candidates.append(bundled)
    why = []
    for file in candidates:
        try:
            sc = parse_scenario(dict(source), file=file, check_estimators=False)
            return FullProtocol(tuple(_tags_of(s) for s in sc.expand()), subset, source=f"{file}'s scenario")
        except VioGymError as exc:
            why.append(str(exc))
    return FullProtocol(planned, subset, note="cannot expand the scenario before its cut (" + "; ".join(why)
                        + "): counts are of the folder's plan")


def _matches(run: Mapping[str, Any], label: str, protocol: str, parameters: Sequence[str] | None,
             at: Mapping[str, Sequence[float]] | None) -> bool:
    if run.get("label") != label or run.get("protocol") != protocol:
        return False
    if parameters is not None and run.get("parameter") not in parameters:
        return False
    if at:
        axes = run.get("axes") or {}
        return all(_finite(axes.get(a)) and any(abs(float(axes[a]) - float(x)) < 1e-9 for x in xs)
                   for a, xs in at.items())
    return True


def done_rows(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The finished runs (``ok`` or ``failed``; harness errors are rerun, not results)."""
    return [r for r in rows if r.get("status") in ("ok", "failed")]


def claim_basis(claim: Any, rows: Sequence[Mapping[str, Any]], full: FullProtocol) -> tuple[str, bool]:
    """(text, on a subset) of the runs a claim's verdict rests on: per system with runs
    in the full protocol, per parameter (``"openvins b_a: 11/33 runs"``) or grid
    (``"openvins occlusion at rate=30: 3/9 runs"``), finished runs / runs of the full
    protocol. ("", False) for a claim no run decides."""
    rule = claim.rule
    if rule.get("kind") == "none":
        return "", False
    protocol = rule["protocol"]
    done = done_rows(rows)
    params: list[str] | None = None
    if rule["kind"] == "threshold":
        params = [rule["parameter"]]
    elif "parameters" in rule:
        params = list(rule["parameters"])
    at = {a: (v if isinstance(v, list) else [v]) for a, v in (rule.get("at") or {}).items()}
    where = (" at " + ", ".join(f"{a}={'/'.join(format(float(x), 'g') for x in xs)}" for a, xs in at.items())
             if at else "")
    parts, partial = [], False
    for lb in claim.systems:
        groups = [[p] for p in params] if params is not None and rule["kind"] != "order" else [params]
        items = []
        for g in groups:
            n_full = sum(_matches(r, lb, protocol, g, at) for r in full.runs)
            if not n_full:
                continue
            n_done = sum(_matches(r, lb, protocol, g, at) for r in done)
            partial |= n_done < n_full
            if g is None:
                name = protocol + where
            else:
                name = ", ".join(g) if len(g) <= 3 else f"{protocol} ({len(g)} parameters)"
            items.append(f"{name}: {n_done}/{n_full}")
        if items:
            parts.append(f"{lb} " + ", ".join(items) + " runs")
    return "; ".join(parts), partial


@dataclass(frozen=True)
class Cost:
    """What one system's protocol (or, ``protocol == "all"``, all of them) cost."""

    system: str
    protocol: str
    runs_done: int
    runs_full: int
    runs_planned: int
    errors: int
    wall_s: float
    cpu_s: float
    cpu_recorded: int  # finished runs whose whole CPU (run_cpu_time) was recorded
    full_wall_s: float | None
    full_cpu_s: float | None
    basis: str

    @property
    def mean_wall_s(self) -> float | None:
        return self.wall_s / self.runs_done if self.runs_done else None

    @property
    def mean_cpu_s(self) -> float | None:
        return self.cpu_s / self.runs_done if self.runs_done else None

    def row(self) -> dict[str, Any]:
        """The ``cost.csv`` row (hours for totals, seconds for the means)."""

        def h(s: float | None) -> float | None:
            return None if s is None else round(s / 3600.0, 4)

        def s3(s: float | None) -> float | None:
            return None if s is None else round(s, 3)

        return {"system": self.system, "protocol": self.protocol, "runs_done": self.runs_done,
                "runs_full": self.runs_full, "runs_planned": self.runs_planned, "errors": self.errors,
                "wall_h": h(self.wall_s) if self.runs_done else None,
                "cpu_h": h(self.cpu_s) if self.runs_done else None, "cpu_recorded": self.cpu_recorded,
                "mean_wall_s": s3(self.mean_wall_s), "mean_cpu_s": s3(self.mean_cpu_s),
                "full_wall_h": h(self.full_wall_s), "full_cpu_h": h(self.full_cpu_s), "basis": self.basis}


def run_cpu(row: Mapping[str, Any]) -> tuple[float, bool]:
    """(CPU s of a finished run, whether it is the whole run's): ``run_cpu_time``, else
    the estimator's steps (``cost_total``), else 0. A ``run_cpu_time`` below the steps'
    (recorded before it counted the reaped native workers) gives way to ``cost_total``,
    a lower bound."""
    steps = float(row["cost_total"]) if _finite(row.get("cost_total")) else 0.0
    if _finite(row.get("run_cpu_time")) and float(row["run_cpu_time"]) >= steps:
        return float(row["run_cpu_time"]), True
    return steps, False


def costs(rows: Sequence[Mapping[str, Any]], full: FullProtocol) -> list[Cost]:
    """Per system (the full protocol's labels, then any other in the folder) and protocol,
    then the system's total (``protocol == "all"``): see the module docstring."""
    done = defaultdict(list)
    errors: dict[tuple[str, str], int] = defaultdict(int)
    for r in rows:
        k = (str(r.get("label")), str(r.get("protocol")))
        if r.get("status") in ("ok", "failed"):
            done[k].append(r)
        elif r.get("status") == "error":
            errors[k] += 1
    labels = full.labels + [lb for lb, _ in done if lb not in full.labels]
    out: list[Cost] = []
    for lb in dict.fromkeys(labels):
        protos = full.protocols(lb) + [p for (x, p) in done if x == lb and p not in full.protocols(lb)]
        mine: list[Cost] = []
        for proto in dict.fromkeys(protos):
            rs = done.get((lb, proto), [])
            n_full = max(full.count(lb, proto), len(rs))
            wall = sum(float(r["duration"]) for r in rs if _finite(r.get("duration")))
            cpus = [run_cpu(r) for r in rs]
            cpu = sum(c for c, _ in cpus)
            if not rs:
                fw = fc = None
                basis = NOT_MEASURED
            elif len(rs) >= n_full:
                fw, fc, basis = wall, cpu, MEASURED
            else:
                fw, fc = wall / len(rs) * n_full, cpu / len(rs) * n_full
                basis = f"{EXTRAPOLATED} from {len(rs)}/{n_full} runs"
            mine.append(Cost(lb, proto, len(rs), n_full, 0, errors.get((lb, proto), 0), wall, cpu,
                             sum(whole for _, whole in cpus), fw, fc, basis))
        if not mine:
            continue
        n_done, n_full = sum(c.runs_done for c in mine), sum(c.runs_full for c in mine)
        missing = [c.protocol for c in mine if c.basis == NOT_MEASURED]
        if n_done == 0:
            basis = NOT_MEASURED
        elif all(c.basis == MEASURED for c in mine):
            basis = MEASURED
        else:
            basis = EXTRAPOLATED + (f" (without {', '.join(missing)}: not measured)" if missing else "")
        known = [c for c in mine if c.full_wall_s is not None]
        total = Cost(lb, ALL, n_done, n_full, 0, sum(c.errors for c in mine), sum(c.wall_s for c in mine),
                     sum(c.cpu_s for c in mine), sum(c.cpu_recorded for c in mine),
                     sum(c.full_wall_s for c in known) if known else None,  # type: ignore[misc]
                     sum(c.full_cpu_s for c in known) if known else None,  # type: ignore[misc]
                     basis)
        out += mine + [total]
    return out


def with_planned(cost_rows: list[Cost], plan: Mapping[str, Any]) -> list[Cost]:
    """``cost_rows`` with ``runs_planned`` (the folder's plan: the subset swept) filled in."""
    from dataclasses import replace

    n: dict[tuple[str, str], int] = defaultdict(int)
    for r in plan.get("runs", []):
        spec = r.get("spec") or {}
        lb, proto = _key(spec.get("tags") or {}, spec.get("estimator"))
        n[(lb, proto)] += 1
        n[(lb, ALL)] += 1
    return [replace(c, runs_planned=n.get((c.system, c.protocol), 0)) for c in cost_rows]


def _hours(s: float | None) -> str:
    if s is None:
        return "–"
    return f"{s / 3600.0:.2f}" if s >= 36 else f"{s / 3600.0:.4f}"


def format_costs(cost_rows: Sequence[Cost]) -> str:
    """The cost table as plain text (``vio-gym paper`` prints it; a system with no
    finished run shows its total alone)."""
    head = ("system", "protocol", "runs", "wall h", "CPU h", "CPU/run s", "full wall h", "full CPU h", "basis")
    cells = [head]
    lower = False
    idle = {c.system for c in cost_rows if c.protocol == ALL and c.runs_done == 0}
    for c in cost_rows:
        if c.system in idle and c.protocol != ALL:
            continue  # a system with no run: its total alone
        star = "*" if c.runs_done and c.cpu_recorded < c.runs_done else ""
        lower |= bool(star)
        cells.append((c.system, c.protocol, f"{c.runs_done}/{c.runs_full}", _hours(c.wall_s) if c.runs_done else "–",
                      (_hours(c.cpu_s) + star) if c.runs_done else "–",
                      f"{c.mean_cpu_s:.1f}" if c.mean_cpu_s is not None else "–",
                      _hours(c.full_wall_s), _hours(c.full_cpu_s), c.basis))
    widths = [max(len(row[i]) for row in cells) for i in range(len(head))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(row, widths)).rstrip() for row in cells]
    lines.append("wall and CPU summed over the finished runs (a sweep on N workers takes about 1/N of the wall "
                 "time); full: measured when every run of the full protocol is done, else the mean per run x "
                 "the runs of the full protocol (extrapolated)")
    if lower:
        lines.append("* some runs were recorded before run_cpu_time existed: their CPU is the estimator's steps "
                     "alone (cost_total), a lower bound")
    return "\n".join(lines)


def subset_statement(rows: Sequence[Mapping[str, Any]], full: FullProtocol) -> list[str]:
    """What part of the full protocol the folder holds, as lines (the first says whether it
    is a subset): the filter, and runs finished of the full protocol per system."""
    from vio_gym.sweep.subset import describe_subset

    done = done_rows(rows)
    n_done = defaultdict(int)
    for r in done:
        n_done[str(r.get("label"))] += 1
    per = [f"{lb} {n_done.get(lb, 0)}/{full.count(lb)}" for lb in full.labels]
    total_done = sum(n_done.get(lb, 0) for lb in full.labels)
    total = len(full.runs)
    lines = []
    if full.subset:
        lines.append(f"SUBSET: this folder was swept with the filter {describe_subset(full.subset)} "
                     f"(plan.json); it holds {total_done} of the {total} runs of the full protocol")
    elif total_done < total:
        lines.append(f"SUBSET: {total - total_done} of the {total} runs of the protocol are missing "
                     "(not run yet, or harness errors); it holds " + f"{total_done}")
    else:
        lines.append(f"the folder holds the full protocol: {total_done}/{total} runs")
    lines.append("runs finished / runs of the full protocol per system: " + ", ".join(per))
    if full.note:
        lines.append(full.note)
    return lines
