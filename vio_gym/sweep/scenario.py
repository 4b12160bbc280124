"""Scenario files: a whole sweep declared in one YAML file, validated, expanded to runs.

A scenario names the sequences, the estimators, the seeds, the failure rule and one or
more protocols; :func:`load_scenario` validates it (every error names the file and the
key) and :meth:`Scenario.expand` turns it into frozen :class:`RunSpec` objects.

Schema (keys marked * are required)::

    name*: demo                      # a safe file name: letters, digits, '.', '_', '-'
    description: free text
    sequences*:                      # ids, wildcards (cerberus/*), or {id, options}
      - id: synthetic/tunnel
        options: {duration: 20.0}
    estimators*:                     # registered names, or {name, config, label}
                                     # (module:Class only with allow_import)
      - msckf
      - {name: sliding_window, config: {window: 8}, label: sw8}
    seeds: [0, 1, 2]                 # or a count: 3 -> [0, 1, 2]; default [0]
    failure_rule: {lost_timeout: 1.0}   # keyword arguments of VioEnv
    ground_truth: {mode: auto, max_gap: 1.0}   # pairing of ground truth in the scores:
                                     # auto (default) | nearest | interpolate
    timeout: 600                     # seconds a run may take before it is killed
    baseline: true                   # add one unperturbed run per sequence/estimator/seed
    metric: penalised_rmse           # the RMSE the report plots
    failure_factor: null             # relative RMSE above which a run counts as failed
    levels: paper                    # level tables: a bundled table's name, or a
                                     # file relative to this one (levels/paper.yaml)
    protocols*:
      oat:                           # one parameter at a time
        kind: oat
        parameters:
          b_a: {}                    # everything from the level table 'b_a'
          f: {levels: [0.95, 1.0, 1.05]}     # the table's perturbation, other levels
          my_bias:                   # or fully inline
            perturbation: {name: ImuBias, accel_scale: $level}
            levels: [0.1, 1.0, 10.0]
            nominal: 1.0
      occlusion:                     # cartesian product of axes
        kind: grid
        table: occlusion             # axes and template from a multi-axis level table,
        axes: {dynamics: [0.1, 1, 10]}   # optionally fewer levels on some axes
      my_grid:                       # or inline
        kind: grid
        axes: {p: [10, 50], d: [0.1, 1.0]}      # lists, or names of single-axis tables
        perturbation: {name: Occlusion, rate: "$p*0.01", dynamics: $d}
      extra:                         # explicit stacks
        kind: list
        runs:
          - {label: blur_and_noise, perturbations: [{name: MotionBlur, length: 5}, ...]}

In a perturbation template a string ``$name`` is replaced by the value of axis
``name`` (``$level`` in an ``oat`` protocol); ``$name*K`` and ``$name/K`` by the value
times or over K, and ``10^$name`` by ten to the value.

Every number (levels, config, failure rule, timeout) must be finite. Names (the
scenario's, labels, protocols) are safe file names: a letter or digit first, then
letters, digits, ``.``, ``_`` or ``-``, at most 100 characters.

An estimator named ``module:Class``, or a config that makes a registered estimator run
code a file names (an external spec that is not shipped), is refused unless the caller
passes ``allow_import=True`` (``--allow-import``): see :mod:`vio_gym.trust`.

A level-table file (``levels``; ``scenarios/levels/paper.yaml``, bundled with the
package as ``levels: paper``) holds ``tables:``
mapping a parameter name to either a wrapper name, its ``fixed`` arguments and
``levels: {argument: values}`` (values may be ``{unit: "%", values: [...]}``, converted
to the argument's unit; two arguments make a grid table), or a template
``{perturbation: {...$level...}, levels: [...], nominal: value, unit: text}``.
"""

from __future__ import annotations

import difflib
import fnmatch
import importlib.util
import itertools
import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from vio_gym.errors import ScenarioError, find_non_finite
from vio_gym.sweep.spec import FrozenDict, RunSpec, freeze, thaw

_TOP_KEYS = {
    "name": False,
    "description": False,
    "sequences": True,
    "estimators": True,
    "seeds": False,
    "failure_rule": False,
    "ground_truth": False,
    "timeout": False,
    "baseline": False,
    "metric": False,
    "failure_factor": False,
    "levels": False,
    "protocols": True,
}
_FAILURE_RULE_KEYS = ("lost_timeout", "init_timeout", "divergence", "silent_divergence",
                      "silent_divergence_min_error", "silent_divergence_fails")
_METRICS = ("penalised_rmse", "ate_rmse", "final_ate_rmse")
#: A safe file name: never empty, '.', '..', hidden, a path or a line break.
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
_NAME_RULE = "a letter or digit, then letters, digits, '.', '_' or '-' (at most 100)"


def is_safe_name(name: Any) -> bool:
    """True if ``name`` may be a file or folder name of a results folder (see the module doc)."""
    return isinstance(name, str) and _NAME_RE.fullmatch(name) is not None and ".." not in name
_PLACEHOLDER = re.compile(r"^(?:(10\^)?\$([A-Za-z_]\w*))(?:([*/])(-?[0-9.eE+-]+))?$")


@dataclass(frozen=True)
class Parameter:
    """One perturbed parameter of a protocol: a template and the levels it takes."""

    name: str
    perturbation: tuple[Mapping[str, Any], ...]
    levels: tuple[Any, ...]
    nominal: Any = None
    unit: str = ""
    label: str = ""


@dataclass(frozen=True)
class Protocol:
    """``oat`` (parameters one at a time), ``grid`` (cartesian axes) or ``list``."""

    name: str
    kind: str
    parameters: tuple[Parameter, ...] = ()
    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    perturbation: tuple[Mapping[str, Any], ...] = ()
    runs: tuple[tuple[str, tuple[Mapping[str, Any], ...]], ...] = ()

    def points(self) -> Iterator[tuple[dict[str, Any], tuple[Mapping[str, Any], ...]]]:
        """(tags, perturbation stack) for every point of the protocol."""
        if self.kind == "oat":
            for par in self.parameters:
                for level in par.levels:
                    stack = substitute(par.perturbation, {"level": level})
                    yield {"parameter": par.name, "level": level}, stack
        elif self.kind == "grid":
            names = [a for a, _ in self.axes]
            for values in itertools.product(*(v for _, v in self.axes)):
                point = dict(zip(names, values))
                yield {"axes": point}, substitute(self.perturbation, point)
        else:
            for label, stack in self.runs:
                yield {"parameter": label}, stack


@dataclass(frozen=True)
class Scenario:
    """A validated scenario file."""

    name: str
    path: Path | None
    description: str
    sequences: tuple[tuple[str, Mapping[str, Any]], ...]
    estimators: tuple[tuple[str, Mapping[str, Any], str], ...]
    seeds: tuple[int, ...]
    failure_rule: Mapping[str, Any]
    timeout: float
    baseline: bool
    metric: str
    failure_factor: float | None
    protocols: tuple[Protocol, ...]
    source: Mapping[str, Any] = field(default_factory=FrozenDict)
    ground_truth: Mapping[str, Any] = field(default_factory=FrozenDict)

    def expand(self) -> list[RunSpec]:
        """All runs, in a stable order; identical runs appear once."""
        specs: dict[str, RunSpec] = {}
        for seq, seq_opts in self.sequences:
            for est, cfg, label in self.estimators:
                points: list[tuple[dict[str, Any], tuple]] = []
                if self.baseline:
                    points.append(({"protocol": "baseline"}, ()))
                for proto in self.protocols:
                    for tags, stack in proto.points():
                        points.append(({"protocol": proto.name, **tags}, stack))
                for tags, stack in points:
                    for seed in self.seeds:
                        spec = RunSpec(
                            sequence=seq,
                            sequence_options=seq_opts,
                            estimator=est,
                            estimator_config=cfg,
                            perturbations=stack,
                            seed=seed,
                            failure_rule=self.failure_rule,
                            tags={**tags, "label": label},
                            ground_truth=self.ground_truth,
                        )
                        specs.setdefault(spec.run_id, spec)
        return list(specs.values())

    def parameter(self, protocol: str, name: str) -> Parameter | None:
        for proto in self.protocols:
            if proto.name == protocol:
                for par in proto.parameters:
                    if par.name == name:
                        return par
        return None


def substitute(template: Any, values: Mapping[str, Any]) -> Any:
    """``template`` with ``$name``, ``$name*K`` and ``10^$name`` strings replaced.

    A value too large for a float (``10^$x`` at x = 400) becomes infinity, which the
    wrappers refuse by name when the stack is built (validation)."""
    if isinstance(template, Mapping):
        return FrozenDict({k: substitute(v, values) for k, v in template.items()})
    if isinstance(template, (list, tuple)):
        return tuple(substitute(v, values) for v in template)
    if isinstance(template, str):
        m = _PLACEHOLDER.match(template.strip())
        if m and m.group(2) in values:
            value = values[m.group(2)]
            if m.group(1) or m.group(3):
                value = float(value)
                if m.group(1):
                    try:
                        value = 10.0 ** value
                    except OverflowError:
                        value = math.inf
                if m.group(3) == "*":
                    value = value * float(m.group(4))
                elif m.group(3) == "/":
                    value = value / float(m.group(4))
            return freeze(value)
    return template


def _placeholders(template: Any) -> set[str]:
    if isinstance(template, Mapping):
        return set().union(*(_placeholders(v) for v in template.values())) if template else set()
    if isinstance(template, (list, tuple)):
        return set().union(*(_placeholders(v) for v in template)) if template else set()
    if isinstance(template, str):
        m = _PLACEHOLDER.match(template.strip())
        return {m.group(2)} if m else set()
    return set()


class _Checker:
    """Validation helpers that raise ScenarioError naming the file and the key."""

    def __init__(self, file: Path | None) -> None:
        self.file = file

    def fail(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(message, file=self.file, field=key)

    def mapping(self, value: Any, key: str, allowed: Mapping[str, bool] | tuple[str, ...]) -> dict:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"must be a mapping, got {type(value).__name__}")
        allowed_keys = list(allowed)
        for k in value:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), allowed_keys, n=1, cutoff=0.5)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                where = f"{key}.{k}" if key else str(k)
                raise self.fail(
                    where, f"unknown key{hint}; allowed: {', '.join(allowed_keys)}"
                )
        if isinstance(allowed, Mapping):
            for k, required in allowed.items():
                if required and k not in value:
                    raise self.fail(f"{key}.{k}" if key else k, "is required")
        return dict(value)

    def nonempty_list(self, value: Any, key: str) -> list:
        if not isinstance(value, (list, tuple)):
            raise self.fail(key, f"must be a list, got {type(value).__name__}")
        if not value:
            raise self.fail(key, "is empty: give at least one entry")
        return list(value)

    def number(self, value: Any, key: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(key, f"must be finite, got {value!r}")
        if positive and not value > 0:
            raise self.fail(key, f"must be > 0, got {value!r}")
        return float(value)

    def json_value(self, value: Any, key: str) -> Any:
        """``value`` frozen; a non-JSON value or a non-finite number raises, naming its key."""
        bad = find_non_finite(value, key)
        if bad is not None:
            raise self.fail(bad[0], f"must be finite, got {bad[1]!r}")
        try:
            return freeze(value)
        except TypeError as exc:
            raise self.fail(key, str(exc)) from None

    def name(self, value: Any, key: str) -> str:
        if not is_safe_name(value):
            raise self.fail(key, f"must be a safe name ({_NAME_RULE}), got {value!r}")
        return value


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing or malformed file raises ScenarioError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError("file not found", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read file ({exc})", file=path) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(
            f"not valid YAML: {problem}",
            file=path,
            line=None if mark is None else mark.line + 1,
        ) from None


def load_scenario(path: str | Path, *, check_estimators: bool = True, allow_import: bool = False) -> Scenario:
    """Read and validate a scenario file.

    Args:
        path: the YAML file, or the name of a bundled scenario (``smoke``, ``demo``,
            ``paper_oat``, ``paper_occlusion``) when no such file exists.
        check_estimators: check estimator names against the registry (the closest
            registered name is suggested for an unknown one).
        allow_import: allow estimators named ``module:Class`` and configs that run code
            a file names (see :mod:`vio_gym.trust`); refused otherwise.
    """
    path = Path(path)
    if not path.exists() and is_safe_name(str(path)) and (bundled_dir() / f"{path}.yaml").is_file():
        path = bundled_dir() / f"{path}.yaml"
    data = read_yaml(path)
    if data is None:
        raise ScenarioError("file is empty", file=path)
    return parse_scenario(data, file=path, check_estimators=check_estimators, allow_import=allow_import)


def bundled_dir() -> Path:
    """The folder of the scenarios and level tables installed with the package."""
    import vio_gym.scenarios

    return Path(vio_gym.scenarios.__file__).resolve().parent


def bundled_names(kind: str = "scenarios") -> list[str]:
    """Names of the bundled scenarios (``kind="scenarios"``) or level tables (``"levels"``)."""
    folder = bundled_dir() if kind == "scenarios" else bundled_dir() / "levels"
    return sorted(p.stem for p in folder.glob("*.yaml"))


def parse_scenario(
    data: Any, *, file: Path | None = None, check_estimators: bool = True, allow_import: bool = False
) -> Scenario:
    """Validate a scenario given as a parsed mapping (see :func:`load_scenario`)."""
    c = _Checker(file)
    top = c.mapping(data, "", _TOP_KEYS)
    name = c.name(top.get("name") or (file.stem if file is not None else "scenario"), "name")
    description = top.get("description") or ""
    if not isinstance(description, str):
        raise c.fail("description", "must be text")

    sequences = _sequences(c, top["sequences"])
    estimators = _estimators(c, top["estimators"], check_estimators, allow_import)
    seeds = _seeds(c, top.get("seeds", [0]))

    rule = c.mapping(top.get("failure_rule") or {}, "failure_rule", _FAILURE_RULE_KEYS)
    for k, v in rule.items():
        if k == "silent_divergence_fails":
            if not isinstance(v, bool):
                raise c.fail(f"failure_rule.{k}", f"must be true or false, got {v!r}")
        elif v is not None:
            c.number(v, f"failure_rule.{k}", positive=True)
    timeout = c.number(top.get("timeout", 1800), "timeout", positive=True)
    ground_truth = _ground_truth(c, top.get("ground_truth"))
    baseline = top.get("baseline", True)
    if not isinstance(baseline, bool):
        raise c.fail("baseline", f"must be true or false, got {baseline!r}")
    metric = top.get("metric", "penalised_rmse")
    if metric not in _METRICS:
        raise c.fail("metric", f"must be one of {', '.join(_METRICS)}, got {metric!r}")
    factor = top.get("failure_factor")
    if factor is not None:
        factor = c.number(factor, "failure_factor", positive=True)

    tables = _level_tables(c, top.get("levels"), file)
    protocols = _protocols(c, top["protocols"], tables)

    return Scenario(
        name=name,
        path=file,
        description=description,
        sequences=sequences,
        estimators=estimators,
        seeds=seeds,
        failure_rule=FrozenDict(rule),
        timeout=timeout,
        baseline=baseline,
        metric=metric,
        failure_factor=factor,
        protocols=protocols,
        source=c.json_value(data, ""),
        ground_truth=FrozenDict(ground_truth),
    )


def _ground_truth(c: _Checker, value: Any) -> dict[str, Any]:
    """The ``ground_truth`` block: the fields given (validated), or {} for the default."""
    if value is None:
        return {}
    from vio_gym.errors import TrajectoryError
    from vio_gym.metrics.association import GroundTruthAssociation

    given = {"mode": value} if isinstance(value, str) else c.mapping(value, "ground_truth",
                                                                      ("mode", "max_gap", "max_diff"))
    try:
        GroundTruthAssociation.from_any(dict(given))
    except TrajectoryError as exc:
        raise c.fail(exc.field or "ground_truth", exc.message) from None
    return dict(given)


def _sequences(c: _Checker, value: Any) -> tuple[tuple[str, Mapping[str, Any]], ...]:
    out: list[tuple[str, Mapping[str, Any]]] = []
    for i, entry in enumerate(c.nonempty_list(value, "sequences")):
        key = f"sequences[{i}]"
        if isinstance(entry, str):
            entry = {"id": entry}
        entry = c.mapping(entry, key, {"id": True, "options": False})
        sid = entry["id"]
        if not isinstance(sid, str) or not sid:
            raise c.fail(f"{key}.id", f"must be a sequence id, got {sid!r}")
        options = c.mapping(entry.get("options") or {}, f"{key}.options", _AnyKeys())
        options = c.json_value(options, f"{key}.options")
        for sid_ in _expand_wildcard(c, sid, f"{key}.id"):
            out.append((sid_, options))
    return tuple(out)


class _AnyKeys(tuple):
    """Allowed-keys marker for mappings whose keys are free (options, configs)."""

    def __contains__(self, item: object) -> bool:
        return True


def _expand_wildcard(c: _Checker, sid: str, key: str) -> list[str]:
    if not any(ch in sid for ch in "*?["):
        return [sid]
    from vio_gym.data.catalog import list_sequences

    names = sorted(n for n in list_sequences() if fnmatch.fnmatchcase(n, sid))
    if not names:
        raise c.fail(key, f"wildcard {sid!r} matches no known sequence")
    return names


def _estimators(
    c: _Checker, value: Any, check: bool, allow_import: bool
) -> tuple[tuple[str, Mapping[str, Any], str], ...]:
    out: list[tuple[str, Mapping[str, Any], str]] = []
    labels: set[str] = set()
    for i, entry in enumerate(c.nonempty_list(value, "estimators")):
        key = f"estimators[{i}]"
        if isinstance(entry, str):
            entry = {"name": entry}
        entry = c.mapping(entry, key, {"name": True, "config": False, "label": False})
        name = entry["name"]
        if not isinstance(name, str) or not name:
            raise c.fail(f"{key}.name", f"must be an estimator name, got {name!r}")
        config = c.mapping(entry.get("config") or {}, f"{key}.config", _AnyKeys())
        if not allow_import:
            from vio_gym.trust import check_trusted

            field = f"{key}.name" if ":" in name else f"{key}.config"
            check_trusted(name, config, allow_import=False, file=c.file, field=field)
        if check:
            _check_estimator(c, name, f"{key}.name")
        label = entry.get("label", name)
        if not is_safe_name(label):
            hint = "; give a label" if "label" not in entry else ""
            raise c.fail(f"{key}.label", f"must be a safe name ({_NAME_RULE}), got {label!r}{hint}")
        if label in labels:
            raise c.fail(f"{key}.label", f"label {label!r} is used twice; give each entry its own label")
        labels.add(label)
        out.append((name, c.json_value(config, f"{key}.config"), label))
    return tuple(out)


def _check_estimator(c: _Checker, name: str, key: str) -> None:
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found or not attr:
            raise c.fail(key, f"estimator {name!r}: module {module!r} cannot be imported")
        return
    try:
        from vio_gym.estimators import estimator_names
    except ImportError:  # the registry is not installed: nothing to check against
        return
    names = list(estimator_names())
    if name not in names:
        close = difflib.get_close_matches(name, names, n=1, cutoff=0.0)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise c.fail(
            key,
            f"unknown estimator {name!r}{hint} (registered: {', '.join(sorted(names))}; "
            "or module:Class with --allow-import)",
        )


def _seeds(c: _Checker, value: Any) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise c.fail("seeds", f"a seed count must be >= 1, got {value}")
        return tuple(range(value))
    seeds = c.nonempty_list(value, "seeds")
    for i, s in enumerate(seeds):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise c.fail(f"seeds[{i}]", f"must be a non-negative integer, got {s!r}")
    if len(set(seeds)) != len(seeds):
        raise c.fail("seeds", "holds a seed twice")
    return tuple(seeds)


_TABLE_KEYS = ("perturbation", "levels", "nominal", "unit", "label", "description", "fixed", "axes")
#: Units a level table may be written in, with the divisor to the wrapper argument's own
#: unit (the wrappers take degrees, centimetres and pixels; rates as fractions).
UNIT_DIVISORS = {"%": 100.0, "percent": 100.0, "deg": 1.0, "cm": 1.0, "px": 1.0, "": 1.0}


def _level_tables(c: _Checker, value: Any, file: Path | None) -> dict[str, dict]:
    """Parameter tables of a level-table file (``scenarios/levels/paper.yaml``)."""
    if value is None:
        return {}
    if not isinstance(value, str) or not value:
        raise c.fail("levels", f"must be a bundled table's name or a file path, got {value!r}")
    if is_safe_name(value) and not value.endswith((".yaml", ".yml")):
        path = bundled_dir() / "levels" / f"{value}.yaml"
        if not path.is_file():
            known = ", ".join(bundled_names("levels"))
            raise c.fail("levels", f"no bundled level table {value!r} (bundled: {known}; or give a file path)")
    else:
        base = file.parent if file is not None else Path.cwd()
        path = (base / value).resolve()
    data = read_yaml(path)
    if not isinstance(data, Mapping):
        raise ScenarioError("a level-table file must be a mapping", file=path)
    tables = data.get("tables", data)
    if not isinstance(tables, Mapping):
        raise ScenarioError("'tables' must map parameter names to tables", file=path, field="tables")
    tc = _Checker(path)
    out: dict[str, dict] = {}
    for pname, table in tables.items():
        if isinstance(table, Mapping) and "perturbation" in table:
            key = f"tables.{pname}" if "tables" in data else str(pname)
            out[str(pname)] = _table_entry(tc, table, key)
    return out


def _table_entry(c: _Checker, table: Mapping, key: str) -> dict:
    """A table as ``{perturbation, levels | axes, unit, ...}``.

    Two spellings: a template (``perturbation: {name: ..., arg: $level}``, ``levels: [...]``)
    or a wrapper name with ``fixed`` arguments and ``levels: {argument: values}``, where
    values may be ``{unit: "%", values: [...]}`` (converted to the argument's unit).
    """
    t = {k: v for k, v in table.items() if k in _TABLE_KEYS}
    if isinstance(t["perturbation"], str):
        fixed = c.mapping(t.get("fixed") or {}, f"{key}.fixed", _AnyKeys())
        levels = t.get("levels")
        if not isinstance(levels, Mapping) or not levels:
            raise c.fail(f"{key}.levels", "must map argument names to level lists")
        axes, units, template = {}, {}, {"name": t["perturbation"], **fixed}
        single = len(levels) == 1
        for arg, spec in levels.items():
            unit = ""
            if isinstance(spec, Mapping):
                spec = c.mapping(spec, f"{key}.levels.{arg}", ("unit", "values"))
                unit = str(spec.get("unit", ""))
                spec = spec.get("values")
            if unit not in UNIT_DIVISORS:
                raise c.fail(f"{key}.levels.{arg}.unit", f"unknown unit {unit!r}; known: {', '.join(UNIT_DIVISORS)}")
            axes[str(arg)] = _levels(c, spec, f"{key}.levels.{arg}")
            units[str(arg)] = unit
            ph = "$level" if single else f"${arg}"
            div = UNIT_DIVISORS[unit]
            template[str(arg)] = ph if div == 1.0 else f"{ph}/{div:g}"
        out = {"perturbation": (c.json_value(template, f"{key}.perturbation"),), "axes": axes,
               "units": units}
        if single:
            (arg,) = axes
            out["levels"] = axes[arg]
            out["unit"] = t.get("unit") or units[arg] or ("x: 10^x × nominal" if arg == "x" else arg)
        for k in ("nominal", "label", "description"):
            if k in t:
                out[k] = t[k]
        return out
    if "levels" in t:
        t["levels"] = _levels(c, t["levels"], f"{key}.levels")
    t["perturbation"] = _stack(c, t["perturbation"], f"{key}.perturbation")
    return t


def _levels(c: _Checker, value: Any, key: str) -> tuple[Any, ...]:
    levels = c.nonempty_list(value, key)
    for i, v in enumerate(levels):
        if isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise c.fail(f"{key}[{i}]", f"a level must be a number or a name, got {v!r}")
        if isinstance(v, float) and not math.isfinite(v):
            raise c.fail(f"{key}[{i}]", f"a level must be finite, got {v!r}")
    if len(set(map(repr, levels))) != len(levels):
        raise c.fail(key, "holds a level twice")
    return tuple(levels)


def _stack(c: _Checker, value: Any, key: str) -> tuple[Mapping[str, Any], ...]:
    seq = isinstance(value, (list, tuple))
    items = value if seq else [value]
    out = []
    for i, p in enumerate(items):
        k = f"{key}[{i}]" if seq else key
        if not isinstance(p, Mapping) or not isinstance(p.get("name"), str):
            raise c.fail(k, f"a perturbation must be a mapping with a 'name', got {p!r}")
        out.append(c.json_value(p, k))
    return tuple(out)


_PROTOCOL_KEYS = {
    "oat": {"kind": True, "parameters": True},
    "grid": {"kind": True, "axes": False, "perturbation": False, "table": False},
    "list": {"kind": True, "runs": True},
}
_PARAM_KEYS = ("perturbation", "levels", "nominal", "unit", "label", "table")


def _protocols(c: _Checker, value: Any, tables: dict[str, dict]) -> tuple[Protocol, ...]:
    if not isinstance(value, Mapping) or not value:
        raise c.fail("protocols", "must be a non-empty mapping of protocol names")
    out = []
    for pname, proto in value.items():
        key = f"protocols.{pname}"
        if not is_safe_name(pname) or pname == "baseline":
            raise c.fail(key, f"a protocol name must be a safe name ({_NAME_RULE}) and not 'baseline'")
        if not isinstance(proto, Mapping):
            raise c.fail(key, "must be a mapping")
        kind = proto.get("kind")
        if kind not in _PROTOCOL_KEYS:
            raise c.fail(f"{key}.kind", f"must be one of oat, grid, list, got {kind!r}")
        proto = c.mapping(proto, key, _PROTOCOL_KEYS[kind])
        if kind == "oat":
            out.append(Protocol(pname, kind, parameters=_oat(c, proto["parameters"], key, tables)))
        elif kind == "grid":
            axes, stack = _grid(c, proto, key, tables)
            missing = _placeholders(stack) - {a for a, _ in axes}
            if missing:
                raise c.fail(f"{key}.perturbation", f"uses ${sorted(missing)[0]}, which is not an axis")
            out.append(Protocol(pname, kind, axes=axes, perturbation=stack))
        else:
            out.append(Protocol(pname, kind, runs=_runs(c, proto["runs"], f"{key}.runs")))
    return tuple(out)


def _oat(c: _Checker, value: Any, key: str, tables: dict[str, dict]) -> tuple[Parameter, ...]:
    key = f"{key}.parameters"
    if not isinstance(value, Mapping) or not value:
        raise c.fail(key, "must be a non-empty mapping of parameter names")
    out = []
    for name, entry in value.items():
        k = f"{key}.{name}"
        entry = c.mapping(entry or {}, k, _PARAM_KEYS)
        table_name = entry.get("table", name)
        table = tables.get(table_name)
        if "table" in entry and table is None:
            raise c.fail(f"{k}.table", f"no level table {table_name!r}{_closest(table_name, tables)}")
        merged = {**(table or {}), **{kk: vv for kk, vv in entry.items() if kk != "table"}}
        for needed in ("perturbation", "levels"):
            if needed not in merged:
                why = (
                    f"no level table {table_name!r}{_closest(str(table_name), tables)}"
                    if table is None
                    else f"level table {table_name!r} has none"
                )
                raise c.fail(f"{k}.{needed}", f"is required ({why})")
        levels = _levels(c, merged["levels"], f"{k}.levels")
        stack = _stack(c, merged["perturbation"], f"{k}.perturbation")
        missing = _placeholders(stack) - {"level"}
        if missing:
            raise c.fail(f"{k}.perturbation", f"uses ${sorted(missing)[0]}; an oat template may use only $level")
        if "level" not in _placeholders(stack):
            raise c.fail(f"{k}.perturbation", "does not use $level, so every level would be the same run")
        out.append(
            Parameter(
                name=str(name),
                perturbation=stack,
                levels=levels,
                nominal=merged.get("nominal"),
                unit=str(merged.get("unit", "") or ""),
                label=str(merged.get("label", "") or ""),
            )
        )
    return tuple(out)


def _closest(name: str, names: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(str(name), list(names), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def _grid(c: _Checker, proto: dict, key: str, tables: dict[str, dict]) -> tuple[tuple, tuple]:
    """Axes and template of a grid: inline, or from a multi-axis level table whose
    axes ``axes`` may restrict to fewer levels."""
    if "table" not in proto:
        for needed in ("axes", "perturbation"):
            if needed not in proto:
                raise c.fail(f"{key}.{needed}", "is required (or give 'table')")
        return _axes(c, proto["axes"], f"{key}.axes", tables), _stack(
            c, proto["perturbation"], f"{key}.perturbation")
    name = proto["table"]
    table = tables.get(name)
    if table is None or "axes" not in table or len(table["axes"]) < 2:
        raise c.fail(f"{key}.table", f"no multi-axis level table {name!r}{_closest(str(name), tables)}")
    axes = dict(table["axes"])
    if "axes" in proto:
        given = dict(_axes(c, proto["axes"], f"{key}.axes", tables))
        for a in given:
            if a not in axes:
                raise c.fail(f"{key}.axes.{a}", f"table {name!r} has no axis {a!r}; it has {', '.join(axes)}")
        axes.update(given)
    stack = proto.get("perturbation")
    stack = table["perturbation"] if stack is None else _stack(c, stack, f"{key}.perturbation")
    return tuple(axes.items()), stack


def _axes(c: _Checker, value: Any, key: str, tables: dict[str, dict]) -> tuple:
    if not isinstance(value, Mapping) or not value:
        raise c.fail(key, "must be a non-empty mapping of axis names to levels")
    out = []
    for name, levels in value.items():
        k = f"{key}.{name}"
        if isinstance(levels, str):
            table = tables.get(levels)
            if table is None or "levels" not in table:
                raise c.fail(k, f"no level table {levels!r}{_closest(levels, tables)}")
            levels = list(table["levels"])
        out.append((str(name), _levels(c, levels, k)))
    return tuple(out)


def _runs(c: _Checker, value: Any, key: str) -> tuple:
    out = []
    labels = set()
    for i, entry in enumerate(c.nonempty_list(value, key)):
        k = f"{key}[{i}]"
        entry = c.mapping(entry, k, {"label": True, "perturbations": True})
        label = entry["label"]
        if not is_safe_name(label) or label in labels:
            raise c.fail(f"{k}.label", f"must be a unique safe name ({_NAME_RULE}), got {label!r}")
        labels.add(label)
        stack = entry["perturbations"]
        stack = _stack(c, stack, f"{k}.perturbations") if stack else ()
        out.append((label, stack))
    return tuple(out)


def scenario_summary(s: Scenario) -> dict[str, Any]:
    """A JSON summary of a scenario (what the store keeps beside the runs)."""
    return {
        "name": s.name,
        "path": None if s.path is None else str(s.path),
        "metric": s.metric,
        "failure_factor": s.failure_factor,
        "timeout": s.timeout,
        "seeds": list(s.seeds),
        "protocols": [
            {
                "name": p.name,
                "kind": p.kind,
                "parameters": [
                    {
                        "name": par.name,
                        "levels": list(par.levels),
                        "nominal": par.nominal,
                        "unit": par.unit,
                        "label": par.label,
                    }
                    for par in p.parameters
                ],
                "axes": [[a, list(v)] for a, v in p.axes],
            }
            for p in s.protocols
        ],
        "source": thaw(s.source),
    }
