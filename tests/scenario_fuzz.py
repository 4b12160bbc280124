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
import copy
import functools
import io
import itertools
import json
import math
import os
import random
import shutil
import sqlite3
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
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
#: Estimators a runnable scenario keeps: pure Python, available on every machine (a
#: native one's availability changes with what is built: the fuzz must not).
PORTABLE = ("msckf", "sliding_window", "gt_replay", "dead_reckoning", "dead_reckoning_raw")


def runnable(data: dict) -> dict:
    """A bundled scenario that validates on any machine: sequences that need an archive
    replaced by 2 s of the synthetic tunnel, estimators other than :data:`PORTABLE`
    dropped (msckf if none is left). The mutations start from it, so each one changes one
    thing, and the same on every machine."""
    data = json.loads(json.dumps(data))
    seqs = []
    for s in data.get("sequences") or []:
        sid = s if isinstance(s, str) else s.get("id")
        seqs.append(s if str(sid).startswith("synthetic/") else {"id": "synthetic/tunnel",
                                                                 "options": {"duration": 2.0}})
    data["sequences"] = seqs
    ests = [e for e in data.get("estimators") or [] if (e if isinstance(e, str) else e.get("name")) in PORTABLE]
    data["estimators"] = ests or ["msckf"]
    return data


@functools.lru_cache(maxsize=1)
def _bundled() -> tuple[tuple[str, str], ...]:
    out = []
    for p in sorted(SCENARIOS.glob("*.yaml")):
        data = yaml.safe_load(p.read_text())
        if isinstance(data, dict) and "protocols" in data:  # not a data file beside them (paper_claims)
            out.append((p.name, json.dumps(runnable(data))))
    return tuple(out)


def bundled() -> list[tuple[str, dict]]:
    """``(file name, runnable data)`` of every bundled scenario (a YAML file of
    ``scenarios/`` with ``protocols``), in name order."""
    return [(name, json.loads(text)) for name, text in _bundled()]


# -- mutations --------------------------------------------------------------------------
@dataclass(frozen=True)
class Mutation:
    """One malformed scenario: the ``scenario`` text, the level-table text (``levels``;
    None: the bundled one), where it differs (``where``, a key path) and how (``kind``).
    The texts are made when first read (``render``), so listing thousands is cheap."""

    base: str
    kind: str
    where: str
    render: Any = field(repr=False, compare=False, default=None)

    @functools.cached_property
    def _texts(self) -> tuple[str, str | None, str | None]:
        return self.render()

    @property
    def scenario(self) -> str:
        return self._texts[0]

    @property
    def levels(self) -> str | None:
        return self._texts[1]

    @property
    def absent(self) -> str | None:
        """For a falsy value of another type than the one replaced: the text with the
        key dropped instead; accepting the value as that (the same runs) is a defect."""
        return self._texts[2]

    @property
    def on_levels(self) -> bool:
        return self.where.startswith("levels:")

    @property
    def id(self) -> str:
        return f"{self.base}:{self.kind}:{self.where}"


def text_mutation(base: str, kind: str, where: str, scenario: str, levels: str | None = None,
                  absent: str | None = None) -> Mutation:
    """A mutation given by its texts."""
    return Mutation(base, kind, where, lambda: (scenario, levels, absent))


_SENTINEL = "zzdupkeyzz"
_FALSY = [0, False, "", [], {}, None]
_RETYPE = ["text", 7, 1.5, True, ["x"], {"x": 1}]
_HUGE = [1e300, -1e300, 2**63, -(2**63) - 1, 10**400]
_NONFINITE = [math.nan, math.inf, -math.inf]
_NEGATIVE = [-1, -0.5]


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=10**6, allow_unicode=True)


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
    data = copy.deepcopy(data)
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


def _category(v: Any) -> str:
    if isinstance(v, bool):
        return "bool"
    if isinstance(v, (int, float)):
        return "number"
    return type(v).__name__


def _falsy_other(value: Any, node: Any) -> bool:
    """A falsy value that is no null and not of the replaced value's kind (``0`` for a
    mapping, ``[]`` for a number): one a validator might take as absent."""
    return value is not None and not value and _category(value) != _category(node)


def scenario_mutations(base: str, data: dict) -> Iterator[Mutation]:
    """Every mutation of one runnable scenario, in a fixed order."""
    for path, node in _paths(data):
        if not path:
            continue
        w = _where(path)
        yield Mutation(base, "drop", w, lambda path=path: (_dump(_set(data, path, None, drop=True)), None, None))
        for kind, value in _values(node):
            absent = _falsy_other(value, node) and isinstance(path[-1], str)
            yield Mutation(base, kind, w, lambda path=path, value=value, absent=absent: (
                _dump(_set(data, path, value)), None, _dump(_set(data, path, None, drop=True)) if absent else None))
        for deep in ("list", "mapping"):
            yield Mutation(base, f"deep-{deep}", w, lambda path=path, deep=deep: (
                _dump(_set(data, path, "zzdeepzz")).replace("zzdeepzz", _deep_text(deep)), None, None))
        if isinstance(node, dict):
            yield Mutation(base, "unknown-key", w, lambda path=path, node=node: (
                _dump(_set(data, path, {**node, "zzunknown": 1})), None, None))
            for k, v in node.items():
                for kind, second in (("duplicate-key-same", v), ("duplicate-key-other", "other")):
                    yield Mutation(base, kind, f"{w}.{k}", lambda path=path, node=node, k=k, second=second: (
                        _dump(_set(data, path, {**node, _SENTINEL: second})).replace(_SENTINEL, str(k)), None, None))
    for k in list(data):
        yield Mutation(base, "duplicate-top-key", k, lambda k=k: (
            _dump({**data, _SENTINEL: data[k]}).replace(_SENTINEL, str(k)), None, None))
    yield Mutation(base, "top-list", "<top>", lambda: (_dump([data]), None, None))
    yield text_mutation(base, "top-text", "<top>", "just text\n")
    yield text_mutation(base, "top-empty", "<top>", "")
    yield Mutation(base, "not-yaml", "<top>", lambda: (_dump(data) + "protocols: [unclosed\n", None, None))
    yield Mutation(base, "tab-indent", "<top>", lambda: (_dump(data).replace("  ", "\t", 1), None, None))


def level_mutations(base: str, data: dict) -> Iterator[Mutation]:
    """Mutations of the level-table file ``levels/paper.yaml`` a runnable scenario names."""
    tables = yaml.safe_load((LEVELS / "paper.yaml").read_text())
    used = _used_tables(data)
    for path, node in _paths(tables):
        if len(path) < 2 or (path[0] == "tables" and path[1] not in used):
            continue
        w = "levels:" + _where(path)
        yield Mutation(base, "drop", w, lambda path=path: (_dump(data), _dump(_set(tables, path, None, drop=True)),
                                                           None))
        for kind, value in _values(node):
            yield Mutation(base, kind, w, lambda path=path, value=value: (
                _dump(data), _dump(_set(tables, path, value)), None))
        if isinstance(node, dict):
            for k in node:
                yield Mutation(base, "duplicate-key-other", f"{w}.{k}", lambda path=path, node=node, k=k: (
                    _dump(data), _dump(_set(tables, path, {**node, _SENTINEL: "other"})).replace(_SENTINEL, str(k)),
                    None))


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
    that names ``levels/paper.yaml`` uses), texts not made yet."""
    out: list[Mutation] = []
    levels_done = False
    for name, data in bundled():
        out += list(scenario_mutations(name, data))
        if not levels_done and data.get("levels") == "levels/paper.yaml":
            out += list(level_mutations(name, data))
            levels_done = True
    return out


def select(mutations: list[Mutation], n: int, seed: int = 0) -> list[Mutation]:
    """``n`` mutations chosen deterministically: one of every kind before any kind twice,
    the files taken in turn within a kind (each kind starting at another file)."""
    rng = random.Random(seed)
    by_kind: dict[str, dict[str, list[Mutation]]] = {}
    for m in mutations:
        file = m.base + (" levels" if m.on_levels else "")
        by_kind.setdefault(m.kind.split("=")[0], {}).setdefault(file, []).append(m)
    kinds = sorted(by_kind)
    rng.shuffle(kinds)
    queues = []
    for i, kind in enumerate(kinds):
        files = sorted(by_kind[kind])
        files = files[i % len(files):] + files[: i % len(files)]
        for f in files:
            rng.shuffle(by_kind[kind][f])
        queue = [m for group in itertools.zip_longest(*(by_kind[kind][f] for f in files)) for m in group if m]
        queues.append(queue)
    out: list[Mutation] = []
    for group in itertools.zip_longest(*queues):
        out += [m for m in group if m is not None]
        if len(out) >= n:
            break
    return out[:n]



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


def _taken_as_absent(m: Mutation, folder: Path) -> str:
    """'' unless ``m``'s falsy value gives the runs the key's absence gives."""
    from vio_gym.errors import VioGymError
    from vio_gym.sweep.scenario import load_scenario

    if m.absent is None:
        return ""
    other = folder / "absent.yaml"
    other.write_text(m.absent)
    try:
        dropped = {s.run_id for s in load_scenario(other).expand()}
    except VioGymError:
        return ""
    finally:
        other.unlink()
    given = {s.run_id for s in load_scenario(folder / f"fuzz_{m.base}").expand()}
    return "the value was taken as absent (the same runs as without the key)" if given == dropped else ""


def judge(m: Mutation, folder: Path) -> Outcome:
    """Write ``m`` into an empty ``folder`` (with its level table) and run the command line on it."""
    if folder.exists():
        shutil.rmtree(folder)
    (folder / "levels").mkdir(parents=True)
    (folder / "levels" / "paper.yaml").write_text(m.levels if m.levels is not None else
                                                 (LEVELS / "paper.yaml").read_text())
    if (SCENARIOS / "rigs").is_dir():  # calibrations a scenario names relative to the repository
        shutil.copytree(SCENARIOS / "rigs", folder / "scenarios" / "rigs")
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
                problem = later_problems(path) or _taken_as_absent(m, folder)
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


# -- the command line -------------------------------------------------------------------
#: A scenario that validates and runs in a second (gt_replay on 0.5 s of the tunnel).
GOOD_SCENARIO = """\
name: fuzz
sequences: [{id: synthetic/tunnel, options: {duration: 0.5}}]
estimators: [gt_replay]
protocols:
  oat:
    kind: oat
    parameters:
      f: {perturbation: {name: FocalLengthError, scale: $level}, levels: [0.95, 1.05]}
"""
#: ``verb words``: what comes before the option under test (a valid rest of the line:
#: if the bad value were accepted, the command would run cheaply, or fail on the value).
_BASES = {
    ("build",): ["build", "openvins"],
    ("card",): ["card", "store"],
    ("cerberus", "segments"): ["cerberus", "segments", "--ground-truth", "gt.txt"],
    ("compare",): ["compare", "store", "store"],
    ("eval",): ["eval", "gt.txt", "est.txt"],
    ("run",): ["run", "gt_replay", "synthetic/tunnel", "--duration", "0.5"],
    ("search", "threshold"): ["search", "threshold", "--axis", "FocalLengthError.scale", "--limit", "1.2",
                              "-o", "duration=0.5"],
    ("search", "failure"): ["search", "failure", "--dim", "FocalLengthError.scale:0.95:1.05", "-o", "duration=0.5",
                            "--max-examples", "1"],
    ("search", "worst"): ["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "-o", "duration=0.5",
                          "--budget", "1"],
    ("sweep",): ["sweep", "fuzz.yaml", "--dry-run"],
    ("synth",): ["synth", "tunnel", "--out", "seq", "--duration", "0.5"],
    ("vocab", "build"): ["vocab", "build"],
    ("vocab", "path"): ["vocab", "path"],
}
_FLOAT_BAD = ["nan", "inf", "-inf", "abc", ""]
_INT_BAD = ["abc", "1.5", "", "1e3"]
#: int options that name a seed, a count of runs or workers: 2**63 too must be refused
_BIG_INT = "9223372036854775808"
_BIG_INT_OPTIONS = {("search", "threshold"): {"--seed", "--seeds"}, ("search", "failure"): {"--seed", "--max-examples"},
                    ("search", "worst"): {"--seed", "--budget"}, ("sweep",): {"--workers"}}
#: where a value is not a number: what the line must name
_POSITIONAL = [
    (["sweep", "no_such.yaml", "--dry-run"], "no_such.yaml"),
    (["sweep", "", "--dry-run"], "error"),
    (["sweep", ".", "--dry-run"], "."),
    (["sweep", "a\x00b.yaml", "--dry-run"], "a"),
    (["sweep", "gt.txt", "--dry-run"], "gt.txt"),
    (["sweep", "fuzz.yaml", "--executor", "bogus"], "--executor"),
    (["sweep", "fuzz.yaml", "--out", "gt.txt", "--quiet"], "gt.txt"),
    (["results", "no_such_folder"], "no_such_folder"),
    (["results", "gt.txt"], "gt.txt"),
    (["results", "."], "not a vio-gym results folder"),
    (["report", "no_such_folder"], "no_such_folder"),
    (["report", "gt.txt"], "gt.txt"),
    (["card", "no_such_folder"], "no_such_folder"),
    (["card", "gt.txt"], "gt.txt"),
    (["compare", "store", "no_such_folder"], "no_such_folder"),
    (["compare", "no_such_folder", "store"], "no_such_folder"),
    (["sensitivity", "no_such_folder"], "no_such_folder"),
    (["sensitivity", "store"], "no morris or sobol protocol"),
    (["sensitivity", "store", "--metric", "bogus"], "--metric"),
    (["eval", "no_such.txt", "est.txt"], "no_such.txt"),
    (["eval", "gt.txt", "no_such.txt"], "no_such.txt"),
    (["eval", "gt.txt", "fuzz.yaml"], "fuzz.yaml"),
    (["eval", "store", "est.txt"], "store"),
    (["inspect", "no_such.bag"], "no_such.bag"),
    (["export", "synthetic/nope", "exported"], "synthetic/nope"),
    (["run", "gt_replay", "synthetic/nope"], "synthetic/nope"),
    (["run", "nope", "synthetic/tunnel"], "nope"),
    (["run", "gt_replay", "synthetic/tunnel", "--duration", "0.5", "-c", "k=[x"], "--config"),
    (["run", "gt_replay", "synthetic/tunnel", "--duration", "1e-9"], "frame"),
    (["list", "bogus"], "bogus"),
    (["cache", "bogus"], "bogus"),
    (["search", "threshold", "--axis", "Nope.scale", "--limit", "1.2"], "Nope"),
    (["search", "threshold", "--axis", "FocalLengthError.scale", "--limit", "1.2", "-o", "duration=1e-9"],
     "--sequence"),
    (["search", "threshold", "--axis", "FocalLengthError.scale", "--limit", "1.2", "-o", f"seed={_BIG_INT}"],
     "--option"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "--config", '{"position_noise": 1e999}'],
     "--config"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "--config", '{"k": ' + "9" * 30 + "}"],
     "--config"),
    (["search", "worst", "--dim", "FocalLengthError.scale"], "--dim"),
    (["search", "worst", "--dim", "FocalLengthError.scale:a:b"], "--dim"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "--out", "gt.txt"], "gt.txt"),
    (["sweep", "fuzz.yaml", "--timeout", "1e300"], "--timeout"),
    (["sweep", "fuzz.yaml", "--timeout", "1e-9"], "--timeout"),
    (["sweep", "fuzz.yaml", "--workers", "-1"], "--workers"),
]


def _typed_options() -> list[tuple[tuple[str, ...], str, type]]:
    """``(verb words, option, int|float)`` of every typed option of every verb."""
    import argparse

    from vio_gym.cli import build_parser

    def subs(p):
        return [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]

    out = []
    for verb, parser in subs(build_parser())[0].choices.items():
        inner = subs(parser)
        leaves = [((verb, v), p) for a in inner for v, p in a.choices.items()] if inner else [((verb,), parser)]
        for words, p in leaves:
            for a in p._actions:
                if a.option_strings and a.type is not None and words in _BASES:
                    kind = int if a.type is int else float
                    out.append((words, a.option_strings[-1], kind))
    return out


def cli_cases() -> list[tuple[list[str], str]]:
    """``(argv, what the one error line must name)`` of every bad command line, in order."""
    cases = []
    for words, option, kind in _typed_options():
        values = _FLOAT_BAD if kind is float else list(_INT_BAD)
        if kind is int and option in _BIG_INT_OPTIONS.get(words, ()):
            values = [*values, _BIG_INT]
        for v in values:
            cases.append(([*_BASES[words], option, v], option))
    return cases + [(list(a), n) for a, n in _POSITIONAL]


def cli_folder(folder: Path) -> Path:
    """A working folder for the command-line fuzz: ``fuzz.yaml``, its finished results
    folder ``store`` (3 runs of gt_replay), TUM trajectories ``gt.txt`` and ``est.txt``."""
    from vio_gym.sweep import load_scenario, run_sweep

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "fuzz.yaml").write_text(GOOD_SCENARIO)
    summary = run_sweep(load_scenario(folder / "fuzz.yaml"), folder / "store", workers=1, progress=False,
                        stream=io.StringIO())
    assert summary.errors == 0, summary
    rows = [f"{0.1 * i:.1f} {0.5 * i:.3f} 0 0 0 0 0 1" for i in range(40)]
    (folder / "gt.txt").write_text("\n".join(rows) + "\n")
    (folder / "est.txt").write_text("\n".join(rows) + "\n")
    return folder


def _snapshot(root: Path) -> dict[str, float]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if "vio_gym_cache" not in p.parts}


def judge_cli(argv: list[str], needle: str, folder: Path) -> tuple[str, str]:
    """``(verdict, line)`` of one bad command line run in ``folder``: refused, or
    traceback | not-one-line | unnamed | accepted | wrote-output."""
    before = _snapshot(folder)
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        code, _, err, tb = cli(argv)
    finally:
        os.chdir(cwd)
    if tb or "Traceback" in err:
        return "traceback", (tb or err).strip().splitlines()[-1]
    lines = err.strip().splitlines()
    changed = sorted(set(_snapshot(folder).items()) ^ set(before.items()))
    if code == 0:
        return "accepted", f"exit 0; wrote {changed[:3]}" if changed else "exit 0"
    if code != 2 or len(lines) != 1 or not lines[0].startswith("vio-gym: error: "):
        return "not-one-line", f"exit {code}: {err.strip()[:300]}"
    if needle not in lines[0]:
        return "unnamed", lines[0]
    if changed:
        return "wrote-output", f"{lines[0]}; changed {changed[:3]}"
    return "refused", lines[0]
