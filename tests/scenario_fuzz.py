"""The malformed-scenario fuzz: deterministic mutations of every bundled scenario, each
judged through the command line (``vio-gym sweep --dry-run`` and ``vio-gym sweep``).

A mutation is the text of a scenario file (and of its level-table file) that differs
from a bundled scenario in one place: a key dropped, a value retyped, made falsy, huge,
negative or non-finite, nested a thousand deep, a mapping given for a list or a list for
a mapping, a key written twice, an unknown key added. Each one must be either

- **refused**: exit 2, one line ``vio-gym: error: FILE: FIELD: ...`` naming the scenario
  or its level-table file, no traceback, and nothing written (``sweep --out`` of it creates
  no folder); or
- **accepted**, and then valid: ``--dry-run`` lists its runs, and every run's spec is
  buildable by what a sweep does with it later: JSON without NaN that reads back as the
  same run, every integer an SQLite INTEGER, the scenario's timeout a wait the harness can
  make (``threading.TIMEOUT_MAX``), a sequence with frames enough to judge a run.

Anything else is a defect: a ``traceback`` (any exception escaping ``main``), an error
that is ``not one line`` or does not name the file, or ``accepted-but-invalid``.

The bench (``bench/bench_fuzz.py``) runs hundreds of mutations; the test suite a fixed
slice (``tests/test_validation_fuzz.py``).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import shutil
import sqlite3
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
LEVELS = SCENARIOS / "levels"
#: frames a played sequence must hold for a run to be judged (vio_gym.sweep.validation)
MIN_FRAMES = 10
#: nesting depth of the ``deep`` mutations: past PyYAML's and Python's recursion limits
DEEP = 1200


# -- the bundled scenarios, made runnable here ------------------------------------------
def runnable(data: dict) -> dict:
    """A bundled scenario that validates on this machine: sequences that need an archive
    replaced by 2 s of the synthetic tunnel, estimators that are not available here dropped
    (msckf if none is left). The mutations start from it, so each one changes one thing."""
    from vio_gym.estimators import estimator_status

    data = json.loads(json.dumps(data))
    seqs = []
    for s in data.get("sequences") or []:
        sid = s if isinstance(s, str) else s.get("id")
        seqs.append(s if str(sid).startswith("synthetic/") else {"id": "synthetic/tunnel",
                                                                 "options": {"duration": 2.0}})
    data["sequences"] = seqs
    status = estimator_status()
    ests = []
    for e in data.get("estimators") or []:
        name = e if isinstance(e, str) else e.get("name")
        if status.get(name, (True, ""))[0]:
            ests.append(e)
    data["estimators"] = ests or ["msckf"]
    return data


def bundled() -> list[tuple[str, dict]]:
    """``(file name, runnable data)`` of every bundled scenario, in name order."""
    return [(p.name, runnable(yaml.safe_load(p.read_text()))) for p in sorted(SCENARIOS.glob("*.yaml"))]


# -- mutations --------------------------------------------------------------------------
@dataclass(frozen=True)
class Mutation:
    """One malformed scenario: ``scenario`` text, the level-table text (None: the bundled
    one), where it differs (``where``, a key path) and how (``kind``)."""

    base: str
    kind: str
    where: str
    scenario: str
    levels: str | None = None

    @property
    def id(self) -> str:
        return f"{self.base}:{self.kind}:{self.where}"


class _Dup(str):
    """A key to be written twice (its second spelling is made equal in the text)."""


_SENTINEL = "zzdupkeyzz"
_FALSY = [0, False, "", [], {}, None]
_RETYPE = ["text", 7, 1.5, True, ["x"], {"x": 1}]
_HUGE = [1e300, -1e300, 2**63, -(2**63) - 1, 10**400]
_NONFINITE = [math.nan, math.inf, -math.inf]
_NEGATIVE = [-1, -0.5]


def _dump(data: Any) -> str:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=10**6, allow_unicode=True)
    return text


def _paths(node: Any, path: tuple = ()) -> Iterator[tuple[tuple, Any]]:
    yield path, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*path, i))


def _where(path: tuple) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "<top>"


def _set(data: Any, path: tuple, value: Any, *, drop: bool = False) -> Any:
    data = json.loads(json.dumps(data))
    if not path:
        return value
    node = data
    for p in path[:-1]:
        node = node[p]
    if drop:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def _deep_text(kind: str) -> str:
    return "[" * DEEP + "]" * DEEP if kind == "list" else "{a: " * DEEP + "1" + "}" * DEEP


def _values(node: Any) -> list[tuple[str, Any]]:
    """``(kind, replacement)`` for a node."""
    out: list[tuple[str, Any]] = [(f"falsy={v!r}", v) for v in _FALSY]
    out += [(f"retype={v!r}", v) for v in _RETYPE if type(v) is not type(node) or v != node]
    if not isinstance(node, (dict, list)):
        out += [(f"huge={v:g}" if isinstance(v, float) else f"huge=int{'+' if v > 0 else '-'}{len(str(abs(v)))}d", v)
                for v in _HUGE]
        out += [(f"nonfinite={v}", v) for v in _NONFINITE]
        out += [(f"negative={v}", v) for v in _NEGATIVE]
        out += [("list-for-scalar", [node]), ("mapping-for-scalar", {"value": node})]
        if isinstance(node, (int, float)) and not isinstance(node, bool):
            out += [("number-as-text", str(node)), ("tiny=1e-9", 1e-9), ("tiny=1e-300", 1e-300)]
    if isinstance(node, dict):
        out += [("list-for-mapping", [node]), ("keys-for-mapping", list(node))]
    if isinstance(node, list):
        out += [("mapping-for-list", {"items": node}), ("nested-list", [node])]
        if node and not isinstance(node[0], (dict, list)):
            out += [("text-items", [f"v{i}" for i in range(len(node))]), ("items-as-text", [str(v) for v in node]),
                    ("duplicate-item", [*node, node[0]]), ("null-item", [None, *node[1:]])]
    return out


def scenario_mutations(base: str, data: dict) -> Iterator[Mutation]:
    """Every mutation of one runnable scenario, in a fixed order."""
    for path, node in _paths(data):
        if not path:
            continue
        w = _where(path)
        yield Mutation(base, "drop", w, _dump(_set(data, path, None, drop=True)))
        for kind, value in _values(node):
            yield Mutation(base, kind, w, _dump(_set(data, path, value)))
        for deep in ("list", "mapping"):
            marker = "zzdeepzz"
            text = _dump(_set(data, path, marker)).replace(marker, _deep_text(deep))
            yield Mutation(base, f"deep-{deep}", w, text)
        if isinstance(node, dict):
            yield Mutation(base, "unknown-key", w, _dump(_set(data, path, {**node, "zzunknown": 1})))
            for k, v in node.items():
                twice = _set(data, path, {**node, _SENTINEL: v})
                yield Mutation(base, "duplicate-key-same", f"{w}.{k}",
                               _dump(twice).replace(_SENTINEL, str(k)))
                other = _set(data, path, {**node, _SENTINEL: "other"})
                yield Mutation(base, "duplicate-key-other", f"{w}.{k}",
                               _dump(other).replace(_SENTINEL, str(k)))
    top = dict(data)
    for k in list(top):
        twice = {**top, _SENTINEL: top[k]}
        yield Mutation(base, "duplicate-top-key", k, _dump(twice).replace(_SENTINEL, str(k)))
    yield Mutation(base, "top-list", "<top>", _dump([data]))
    yield Mutation(base, "top-text", "<top>", "just text\n")
    yield Mutation(base, "top-empty", "<top>", "")
    yield Mutation(base, "not-yaml", "<top>", _dump(data) + "protocols: [unclosed\n")
    yield Mutation(base, "tab-indent", "<top>", _dump(data).replace("  ", "\t", 1))


def level_mutations(base: str, data: dict) -> Iterator[Mutation]:
    """Mutations of the level-table file ``levels/paper.yaml`` a runnable scenario names."""
    tables = yaml.safe_load((LEVELS / "paper.yaml").read_text())
    scenario = _dump(data)
    used = _used_tables(data)
    for path, node in _paths(tables):
        if len(path) < 2 or (len(path) >= 2 and path[0] == "tables" and path[1] not in used):
            continue
        w = "levels:" + _where(path)
        yield Mutation(base, "drop", w, scenario, _dump(_set(tables, path, None, drop=True)))
        for kind, value in _values(node):
            yield Mutation(base, kind, w, scenario, _dump(_set(tables, path, value)))
        if isinstance(node, dict):
            for k, v in node.items():
                twice = _set(tables, path, {**node, _SENTINEL: "other"})
                yield Mutation(base, "duplicate-key-other", f"{w}.{k}", scenario,
                               _dump(twice).replace(_SENTINEL, str(k)))


def _used_tables(data: dict) -> set[str]:
    out: set[str] = set()
    for proto in (data.get("protocols") or {}).values():
        if not isinstance(proto, dict):
            continue
        if "table" in proto:
            out.add(proto["table"])
        for name, entry in (proto.get("parameters") or {}).items():
            out.add(str((entry or {}).get("table", name)) if isinstance(entry, dict) else str(name))
    return out


def all_mutations() -> list[Mutation]:
    """Every mutation of every bundled scenario (and of the level table the first one
    that names ``levels/paper.yaml`` uses)."""
    out: list[Mutation] = []
    levels_done = False
    for name, data in bundled():
        out += list(scenario_mutations(name, data))
        if not levels_done and data.get("levels") == "levels/paper.yaml":
            out += list(level_mutations(name, data))
            levels_done = True
    return out


def select(mutations: list[Mutation], n: int, seed: int = 0) -> list[Mutation]:
    """``n`` mutations chosen deterministically, every (file, kind) before any twice."""
    rng = random.Random(seed)
    groups: dict[tuple[str, str], list[Mutation]] = {}
    for m in mutations:
        key = (m.base + (" levels" if m.levels is not None else ""), m.kind.split("=")[0])
        groups.setdefault(key, []).append(m)
    for g in groups.values():
        rng.shuffle(g)
    keys = sorted(groups)
    rng.shuffle(keys)
    out: list[Mutation] = []
    depth = 0
    while len(out) < n and any(depth < len(g) for g in groups.values()):
        for k in keys:
            if depth < len(groups[k]) and len(out) < n:
                out.append(groups[k][depth])
        depth += 1
    return out


# -- judging ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Outcome:
    """``verdict``: refused | accepted | traceback | not-one-line | unnamed-file |
    wrote-output | accepted-but-invalid; ``detail``: the error line or what broke."""

    mutation: Mutation
    verdict: str
    detail: str

    @property
    def ok(self) -> bool:
        return self.verdict in ("refused", "accepted")


def cli(argv: list[str]) -> tuple[int | None, str, str, str]:
    """``(exit code, stdout, stderr, traceback)`` of ``vio-gym ARGV`` in this process;
    an exception escaping ``main`` is the traceback (exit None)."""
    import traceback

    from vio_gym.cli import main

    out, err = io.StringIO(), io.StringIO()
    tb = ""
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
        except BaseException:  # noqa: BLE001 - what the fuzz is looking for
            code, tb = None, traceback.format_exc()
    return code, out.getvalue(), err.getvalue(), tb


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _ints(value: Any) -> Iterator[int]:
    if isinstance(value, bool):
        return
    if isinstance(value, int):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _ints(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _ints(v)


def later_problems(path: Path) -> str:
    """What a sweep of an accepted scenario would meet after validation ('' if nothing):
    each run's spec through JSON (no NaN) and back, its integers through SQLite, the
    timeout through a wait, each sequence's frames."""
    from vio_gym.env import VioEnv
    from vio_gym.sweep.scenario import load_scenario, scenario_summary
    from vio_gym.sweep.spec import RunSpec, thaw

    s = load_scenario(path)
    specs = s.expand()
    db = sqlite3.connect(":memory:")
    try:
        threading.Lock().acquire(timeout=s.timeout)
    except (OverflowError, ValueError) as exc:
        return f"timeout {s.timeout!r}: {exc}"
    try:
        json.dumps(scenario_summary(s), allow_nan=False)
    except (ValueError, TypeError) as exc:
        return f"scenario summary: {exc}"
    seen = set()
    for spec in specs:
        d = spec.to_dict()
        try:
            again = RunSpec.from_dict(json.loads(json.dumps(d, allow_nan=False)))
        except (ValueError, TypeError) as exc:
            return f"run {spec.run_id}: spec not JSON: {exc}"
        if again.run_id != spec.run_id:
            return f"run {spec.run_id}: read back as {again.run_id}"
        for v in _ints(d):
            try:
                db.execute("select ?", (v,))
            except OverflowError as exc:
                return f"run {spec.run_id}: integer {v}: {exc}"
        key = json.dumps([spec.sequence, thaw(spec.sequence_options)], sort_keys=True)
        if key not in seen:
            seen.add(key)
            env = VioEnv(spec.sequence, sequence_options=thaw(spec.sequence_options))
            try:
                frames = len(env.sequence)
            finally:
                env.close()
            if frames < MIN_FRAMES:
                return f"sequence {spec.sequence} {thaw(spec.sequence_options)}: {frames} frames"
    return ""


def judge(m: Mutation, folder: Path) -> Outcome:
    """Write ``m`` into an empty ``folder`` (with its level table) and run the command line on it."""
    if folder.exists():
        shutil.rmtree(folder)
    (folder / "levels").mkdir(parents=True)
    (folder / "levels" / "paper.yaml").write_text(m.levels if m.levels is not None else
                                                 (LEVELS / "paper.yaml").read_text())
    path = folder / f"fuzz_{m.base}"
    path.write_text(m.scenario)
    before = _tree(folder)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        code, _, err, tb = cli(["sweep", path.name, "--dry-run"])
        if tb or "Traceback" in err:
            return Outcome(m, "traceback", (tb or err).strip().splitlines()[-1])
        if code == 0:
            try:
                problem = later_problems(path)
            except Exception as exc:  # noqa: BLE001 - a later crash is the defect
                problem = f"{type(exc).__name__}: {exc}"
            return Outcome(m, "accepted-but-invalid" if problem else "accepted", problem)
        lines = err.strip().splitlines()
        if code != 2 or len(lines) != 1 or not lines[0].startswith("vio-gym: error: "):
            return Outcome(m, "not-one-line", f"exit {code}: {err.strip()[:300]}")
        if path.name not in lines[0] and "paper.yaml" not in lines[0]:
            return Outcome(m, "unnamed-file", lines[0])
        code2, _, err2, tb2 = cli(["sweep", path.name, "--out", "out", "--quiet"])
        if tb2 or code2 != 2:
            return Outcome(m, "traceback" if tb2 else "not-one-line", (tb2 or err2).strip()[-300:])
        if _tree(folder) != before:
            return Outcome(m, "wrote-output", ", ".join(sorted(_tree(folder) - before)))
        return Outcome(m, "refused", lines[0])
    finally:
        os.chdir(cwd)
