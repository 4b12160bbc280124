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
      screen:                        # global design: Morris (or kind: sobol, N: 64)
        kind: morris
        trajectories: 10             # r; levels: 4 (even); seed: 0; resamples, confidence
        parameters:                  # range default: the table's extreme levels, in its unit
          b_a: {}
          f: {range: [0.95, 1.05], distribution: {name: normal, mean: 1.0, sd: 0.02}}
          occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}

A ``morris`` or ``sobol`` protocol is a SALib design (:mod:`vio_gym.sensitivity.design`;
``docs/sensitivity.md``); each design point is an ordinary run tagged with the point
(``axes``), and a point whose run another protocol already plans is that run.

In a perturbation template a string ``$name`` is replaced by the value of axis
``name`` (``$level`` in an ``oat`` protocol); ``$name*K`` and ``$name/K`` by the value
times or over K, and ``10^$name`` by ten to the value.

Every number (levels, config, failure rule, timeout) must be finite, and every integer
fit in 64 bits (``[-2**63, 2**63)``: the results store keeps them as SQLite integers).
Times have sane bounds: ``timeout`` and the failure rule's ``lost_timeout`` and
``init_timeout`` are at most :data:`MAX_SECONDS` (7 days: ``timeout: 1e300`` overflowed
every wait), at least 1 s (``timeout``) and 10 ms (the rule's; :data:`MIN_TIMEOUT`,
:data:`MIN_RULE_SECONDS`), and each sequence must play at least
:data:`vio_gym.sweep.validation.MIN_FRAMES` frames (10: 0.45 s of the 20 Hz tunnel), or
no run of it could be judged (``duration: 1e-9`` plays one frame, so every run would
fail). Where a mapping or a list is required (``failure_rule``, ``config``,
``options``, a parameter's entry, ``hold``, ``fixed``), ``null`` means
absent and any other value that is not one -- ``0``, ``false``, ``""``, ``[]`` -- is an
error rather than taken as absent. A key written twice in one mapping, and nesting
deeper than 32 levels, are errors (the file's line is named). Names (the
scenario's, labels, protocols, parameters) are safe file names: a letter or digit first,
then letters, digits, ``.``, ``_`` or ``-``, at most 100 characters.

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
                      "silent_divergence_min_error", "silent_divergence_fails", "hold_frames",
                      "hold_motion")
_METRICS = ("penalised_rmse", "ate_rmse", "final_ate_rmse")
#: The longest time (s) a scenario may give a run (``timeout``) or the failure rule
#: (``lost_timeout``, ``init_timeout``): 7 days.
MAX_SECONDS = 7 * 24 * 3600.0
_TIME_KEYS = ("lost_timeout", "init_timeout")
#: The shortest: a run's ``timeout`` at least 1 s (a run process takes longer to start), the
#: failure rule's times at least 10 ms (below any camera's frame interval: "at the first
#: invalid frame"; a smaller one would only round).
MIN_TIMEOUT, MIN_RULE_SECONDS = 1.0, 0.01
#: Integers of a scenario are SQLite integers in the results store: 64-bit signed.
INT_MIN, INT_MAX = -(2**63), 2**63 - 1
#: The most seeds a ``seeds: N`` count may ask for (a list may name any int64 seeds).
MAX_SEED_COUNT = 10_000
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
    """``oat`` (parameters one at a time), ``grid`` (cartesian axes), ``list``, or a
    global design: ``morris`` or ``sobol`` (its :class:`~vio_gym.sensitivity.design.Design`)."""

    name: str
    kind: str
    parameters: tuple[Parameter, ...] = ()
    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    perturbation: tuple[Mapping[str, Any], ...] = ()
    runs: tuple[tuple[str, tuple[Mapping[str, Any], ...]], ...] = ()
    design: Any = None

    @property
    def is_global(self) -> bool:
        return self.kind in GLOBAL_KINDS

    def points(self) -> Iterator[tuple[dict[str, Any], tuple[Mapping[str, Any], ...]]]:
        """(tags, perturbation stack) for every point of the protocol (a global design:
        one per design row, in row order, tagged with the point as ``axes``)."""
        if self.is_global:
            for i in range(len(self.design.X)):
                yield {"axes": self.design.point(i)}, self.design.stack(i)
        elif self.kind == "oat":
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
        return self._plan()[0]

    def design_runs(self) -> dict[str, list[dict[str, Any]]]:
        """For each global protocol, the run behind every design point: a list of
        ``{sequence, sequence_options, label, seed, run_ids}`` (``run_ids[i]`` is the run
        of design row i) per sequence, estimator label and seed."""
        return self._plan()[1]

    def _plan(self) -> tuple[list[RunSpec], dict[str, list[dict[str, Any]]]]:
        """Runs, and the runs of each global design point.

        The ``oat``, ``grid`` and ``list`` points come first, then the global designs. A
        design point whose run (everything but where it sits in the scenario: sequence,
        estimator, config and label, stack, seed, rule) is already planned -- by another
        protocol, or twice in one design -- reuses that run rather than adding one."""
        specs: dict[str, RunSpec] = {}
        content: dict[str, str] = {}
        designs: dict[str, list[dict[str, Any]]] = {p.name: [] for p in self.protocols if p.is_global}
        ordered = [p for p in self.protocols if not p.is_global] + [p for p in self.protocols if p.is_global]
        for seq, seq_opts in self.sequences:
            for est, cfg, label in self.estimators:
                points: list[tuple[Protocol | None, dict[str, Any], tuple]] = []
                if self.baseline:
                    points.append((None, {"protocol": "baseline"}, ()))
                for proto in ordered:
                    for tags, stack in proto.points():
                        points.append((proto, {"protocol": proto.name, **tags}, stack))
                per_seed: dict[tuple[str, int], list[str]] = {}
                for proto, tags, stack in points:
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
                        ckey = _content_key(spec)
                        rid = content.get(ckey) if proto is not None and proto.is_global else None
                        if rid is None:
                            rid = spec.run_id
                            specs.setdefault(rid, spec)
                            content.setdefault(ckey, rid)
                        if proto is not None and proto.is_global:
                            per_seed.setdefault((proto.name, seed), []).append(rid)
                for (pname, seed), ids in per_seed.items():
                    designs[pname].append({"sequence": seq, "sequence_options": thaw(seq_opts), "label": label,
                                           "seed": seed, "run_ids": ids})
        return list(specs.values()), designs

    def range_probes(self) -> list[RunSpec]:
        """Runs that are never run: each parameter of each global design alone at the two
        ends of its range (the rest of its wrapper at the others' lows), tagged with the
        parameter and the level, so validation names the parameter whose range a wrapper
        refuses (``protocols.P.parameters.NAME``) before it meets the whole design."""
        if not self.sequences or not self.estimators:
            return []
        (seq, seq_opts), (est, cfg, label) = self.sequences[0], self.estimators[0]
        out = []
        for proto in self.protocols:
            if not proto.is_global:
                continue
            for f in proto.design.factors:
                members = [g for g in proto.design.factors if g.group == f.group]
                for level in (f.low, f.high):
                    values = {**dict(f.hold), **{g.placeholder: g.low for g in members}, f.placeholder: level}
                    out.append(RunSpec(sequence=seq, sequence_options=seq_opts, estimator=est,
                                       estimator_config=cfg, perturbations=substitute(f.template, values),
                                       seed=self.seeds[0], failure_rule=self.failure_rule,
                                       tags={"protocol": proto.name, "parameter": f.name, "level": level,
                                             "label": label}, ground_truth=self.ground_truth))
        return out

    def parameter(self, protocol: str, name: str) -> Parameter | None:
        for proto in self.protocols:
            if proto.name == protocol:
                for par in proto.parameters:
                    if par.name == name:
                        return par
        return None


def _content_key(spec: RunSpec) -> str:
    """What a run computes: its spec without the tags that say where it sits in the
    scenario (the estimator's label stays: the results of two labels are apart)."""
    from vio_gym.sweep.spec import canonical_json

    d = spec.to_dict()
    d["tags"] = {"label": spec.label}
    return canonical_json(d)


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

    def optional_mapping(self, value: Any, key: str, allowed: Mapping[str, bool] | tuple[str, ...]) -> dict:
        """:meth:`mapping` where ``null`` means absent ({}); ``0``, ``false``, ``""``, ``[]``
        are errors, not absent."""
        return {} if value is None else self.mapping(value, key, allowed)

    def number(self, value: Any, key: str, *, positive: bool = False, low: float | None = None,
               high: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"must be a number, got {_short(value)}")
        try:
            v = float(value)
        except OverflowError:  # an integer beyond the float range
            raise self.fail(key, f"must be finite, got an integer of {len(str(abs(value)))} digits") from None
        if not math.isfinite(v):
            raise self.fail(key, f"must be finite, got {value!r}")
        if positive and not v > 0:
            raise self.fail(key, f"must be > 0, got {value!r}")
        if low is not None and v < low:
            raise self.fail(key, f"must be at least {low:g}, got {v:g}")
        if high is not None and v > high:
            raise self.fail(key, f"must be at most {high:g}, got {v:g}")
        return v

    def integer(self, value: Any, key: str, *, low: int = INT_MIN, high: int = INT_MAX) -> int:
        """An int (not a bool) within ``[low, high]`` (default: 64-bit signed)."""
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"must be an integer, got {_short(value)}")
        if not low <= value <= high:
            raise self.fail(key, f"must be an integer in [{low}, {high}], got {_short(value)}")
        return int(value)

    def text(self, value: Any, key: str, default: str = "") -> str:
        """Text, or ``default`` for null; a number, a list or a mapping is an error."""
        if value is None:
            return default
        if not isinstance(value, str):
            raise self.fail(key, f"must be text, got {_short(value)}")
        return value

    def json_value(self, value: Any, key: str) -> Any:
        """``value`` frozen; a non-JSON value, a non-finite number or an integer beyond 64
        bits raises, naming its key."""
        bad = find_non_finite(value, key)
        if bad is not None:
            raise self.fail(bad[0], f"must be finite, got {bad[1]!r}")
        big = find_big_int(value, key)
        if big is not None:
            raise self.fail(big[0], f"an integer must fit in 64 bits ([-2**63, 2**63)), got {_short(big[1])}")
        try:
            return freeze(value)
        except TypeError as exc:
            raise self.fail(key, str(exc)) from None

    def name(self, value: Any, key: str) -> str:
        if not is_safe_name(value):
            raise self.fail(key, f"must be a safe name ({_NAME_RULE}), got {value!r}")
        return value


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (a deep or long value stays one line)."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # ValueError: an integer too long for repr
        text = f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def find_big_int(value: Any, key: str = "") -> tuple[str, int] | None:
    """``(key, value)`` of the first integer outside 64 bits inside ``value``, or None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return None if INT_MIN <= value <= INT_MAX else (key, value)
    if isinstance(value, Mapping):
        for k, v in value.items():
            found = find_big_int(v, f"{key}.{k}" if key else str(k))
            if found is not None:
                return found
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = find_big_int(v, f"{key}[{i}]")
            if found is not None:
                return found
    return None


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing or malformed file, a key written twice in one mapping
    or nesting deeper than 32 levels raises ScenarioError naming the file and the line."""
    from vio_gym.yaml_input import load_yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError("file not found", file=path) from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # ValueError: a NUL in the path
        raise ScenarioError(f"cannot read file ({exc})", file=path) from None
    try:
        return load_yaml(text, error=ScenarioError, file=path, strict=True)
    except ScenarioError as exc:
        message = exc.message
        if message.startswith("malformed YAML (") and message.endswith(")"):
            message = f"not valid YAML: {message[len('malformed YAML ('):-1]}"
        raise ScenarioError(message, file=path, field=exc.field, line=exc.line) from None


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
    name = top.get("name")
    name = c.name(name if name is not None else (file.stem if file is not None else "scenario"), "name")
    description = c.text(top.get("description"), "description")

    sequences = _sequences(c, top["sequences"], allow_import)
    estimators = _estimators(c, top["estimators"], check_estimators, allow_import)
    seeds = _seeds(c, top.get("seeds", [0]))

    rule = c.optional_mapping(top.get("failure_rule"), "failure_rule", _FAILURE_RULE_KEYS)
    for k, v in rule.items():
        if k == "silent_divergence_fails":
            if not isinstance(v, bool):
                raise c.fail(f"failure_rule.{k}", f"must be true or false, got {_short(v)}")
        elif k in _TIME_KEYS and v is not None:
            c.number(v, f"failure_rule.{k}", low=MIN_RULE_SECONDS, high=MAX_SECONDS)
        elif v is not None:
            c.number(v, f"failure_rule.{k}", positive=True)
    timeout = c.number(top.get("timeout", 1800), "timeout", low=MIN_TIMEOUT, high=MAX_SECONDS)
    ground_truth = _ground_truth(c, top.get("ground_truth"))
    baseline = top.get("baseline", True)
    if not isinstance(baseline, bool):
        raise c.fail("baseline", f"must be true or false, got {baseline!r}")
    metric = top.get("metric", "penalised_rmse")
    if not isinstance(metric, str) or metric not in _METRICS:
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


def _sequences(c: _Checker, value: Any, allow_import: bool = False) -> tuple[tuple[str, Mapping[str, Any]], ...]:
    out: list[tuple[str, Mapping[str, Any]]] = []
    for i, entry in enumerate(c.nonempty_list(value, "sequences")):
        key = f"sequences[{i}]"
        if isinstance(entry, str):
            entry = {"id": entry}
        entry = c.mapping(entry, key, {"id": True, "options": False})
        sid = entry["id"]
        if not isinstance(sid, str) or not sid:
            raise c.fail(f"{key}.id", f"must be a sequence id, got {sid!r}")
        options = c.optional_mapping(entry.get("options"), f"{key}.options", _AnyKeys())
        options = c.json_value(options, f"{key}.options")
        if "duration" in options:
            c.number(options["duration"], f"{key}.options.duration", positive=True)
        if c.file is not None:  # a file is data: its paths stay in the folders the user named
            from vio_gym.trust import check_sequence

            check_sequence(sid, options, allow_import=allow_import, file=c.file, field=key)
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
        config = c.optional_mapping(entry.get("config"), f"{key}.config", _AnyKeys())
        config = thaw(c.json_value(config, f"{key}.config"))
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
        if not 1 <= value <= MAX_SEED_COUNT:
            raise c.fail("seeds", f"a seed count must be in [1, {MAX_SEED_COUNT}], got {_short(value)}")
        return tuple(range(value))
    seeds = c.nonempty_list(value, "seeds")
    for i, s in enumerate(seeds):
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= INT_MAX:
            raise c.fail(f"seeds[{i}]", f"must be an integer in [0, 2**63 - 1], got {_short(s)}")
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
    for k in ("unit", "label", "description"):
        if k in t:
            t[k] = c.text(t[k], f"{key}.{k}")
    if isinstance(t["perturbation"], str):
        fixed = c.optional_mapping(t.get("fixed"), f"{key}.fixed", _AnyKeys())
        levels = t.get("levels")
        if not isinstance(levels, Mapping) or not levels:
            raise c.fail(f"{key}.levels", "must map argument names to level lists")
        axes, units, template = {}, {}, {"name": t["perturbation"], **fixed}
        single = len(levels) == 1
        for arg, spec in levels.items():
            unit = ""
            if isinstance(spec, Mapping):
                spec = c.mapping(spec, f"{key}.levels.{arg}", ("unit", "values"))
                unit = c.text(spec.get("unit"), f"{key}.levels.{arg}.unit")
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
            raise c.fail(f"{key}[{i}]", f"a level must be a number or a name, got {_short(v)}")
        if isinstance(v, float) and not math.isfinite(v):
            raise c.fail(f"{key}[{i}]", f"a level must be finite, got {v!r}")
        if isinstance(v, int) and not INT_MIN <= v <= INT_MAX:
            raise c.fail(f"{key}[{i}]", f"an integer level must fit in 64 bits, got {_short(v)}")
        if isinstance(v, str) and _is_number_text(v):
            raise c.fail(f"{key}[{i}]", f"the level {v!r} is a number written as text: write it without quotes")
    names = [isinstance(v, str) for v in levels]
    if any(names) and not all(names):
        i = names.index(not names[0])
        raise c.fail(f"{key}[{i}]", f"mixes numbers and names: the levels must be all numbers or all names, "
                                    f"got {levels[i]!r} after {levels[0]!r}")
    if len(set(map(repr, levels))) != len(levels):
        raise c.fail(key, "holds a level twice")
    return tuple(levels)


def _is_number_text(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _stack(c: _Checker, value: Any, key: str) -> tuple[Mapping[str, Any], ...]:
    seq = isinstance(value, (list, tuple))
    items = value if seq else [value]
    out = []
    for i, p in enumerate(items):
        k = f"{key}[{i}]" if seq else key
        if not isinstance(p, Mapping) or not isinstance(p.get("name"), str):
            raise c.fail(k, f"a perturbation must be a mapping with a 'name', got {_short(p)}")
        frozen = c.json_value(p, k)
        _check_placeholders(c, frozen, k)
        out.append(frozen)
    return tuple(out)


def _check_placeholders(c: _Checker, template: Any, key: str) -> None:
    """Every ``$name*K`` / ``$name/K`` of a template has a finite, nonzero number K."""
    if isinstance(template, Mapping):
        for k, v in template.items():
            _check_placeholders(c, v, f"{key}.{k}")
    elif isinstance(template, (list, tuple)):
        for i, v in enumerate(template):
            _check_placeholders(c, v, f"{key}[{i}]")
    elif isinstance(template, str):
        m = _PLACEHOLDER.match(template.strip())
        if m and m.group(4) is not None:
            try:
                k = float(m.group(4))
            except ValueError:
                k = math.nan
            if not math.isfinite(k) or (m.group(3) == "/" and k == 0):
                raise c.fail(key, f"{template!r}: the factor after {m.group(3)!r} must be a finite number"
                                  f"{' other than 0' if m.group(3) == '/' else ''}")


def _scaled(template: Any) -> set[str]:
    """Placeholders a template does arithmetic on (``$x*K``, ``$x/K``, ``10^$x``): their
    levels must be numbers."""
    if isinstance(template, Mapping):
        return set().union(*(_scaled(v) for v in template.values())) if template else set()
    if isinstance(template, (list, tuple)):
        return set().union(*(_scaled(v) for v in template)) if template else set()
    if isinstance(template, str):
        m = _PLACEHOLDER.match(template.strip())
        return {m.group(2)} if m and (m.group(1) or m.group(3)) else set()
    return set()


def _numeric_levels(c: _Checker, name: str, levels: tuple, stack: Any, key: str) -> None:
    """A placeholder the template scales takes only numbers (a name would crash the product)."""
    if name in _scaled(stack):
        for i, v in enumerate(levels):
            if isinstance(v, str):
                raise c.fail(f"{key}[{i}]", f"the template scales ${name}, so its levels must be numbers, got {v!r}")


_GLOBAL_COMMON = {"kind": True, "parameters": True, "seed": False, "resamples": False, "confidence": False}
_PROTOCOL_KEYS = {
    "oat": {"kind": True, "parameters": True},
    "grid": {"kind": True, "axes": False, "perturbation": False, "table": False},
    "list": {"kind": True, "runs": True},
    "morris": {**_GLOBAL_COMMON, "trajectories": False, "levels": False},
    "sobol": {**_GLOBAL_COMMON, "N": True, "second_order": False},
}
#: Protocol kinds whose points are a global design (:mod:`vio_gym.sensitivity`).
GLOBAL_KINDS = ("morris", "sobol")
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
        if not isinstance(kind, str) or kind not in _PROTOCOL_KEYS:
            raise c.fail(f"{key}.kind", f"must be one of {', '.join(_PROTOCOL_KEYS)}, got {_short(kind)}")
        proto = c.mapping(proto, key, _PROTOCOL_KEYS[kind])
        if kind == "oat":
            out.append(Protocol(pname, kind, parameters=_oat(c, proto["parameters"], key, tables)))
        elif kind == "grid":
            axes, stack = _grid(c, proto, key, tables)
            missing = _placeholders(stack) - {a for a, _ in axes}
            if missing:
                raise c.fail(f"{key}.perturbation", f"uses ${sorted(missing)[0]}, which is not an axis")
            for a, levels in axes:
                _numeric_levels(c, a, levels, stack, f"{key}.axes.{a}")
            out.append(Protocol(pname, kind, axes=axes, perturbation=stack))
        elif kind in GLOBAL_KINDS:
            out.append(Protocol(pname, kind, design=_global(c, kind, proto, key, tables)))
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
        c.name(name, k)
        entry = c.optional_mapping(entry, k, _PARAM_KEYS)
        table_name = entry.get("table", name)
        if not isinstance(table_name, str):
            raise c.fail(f"{k}.table", f"must be a level table's name, got {_short(table_name)}")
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
        _numeric_levels(c, "level", levels, stack, f"{k}.levels")
        out.append(
            Parameter(
                name=str(name),
                perturbation=stack,
                levels=levels,
                nominal=merged.get("nominal"),
                unit=c.text(merged.get("unit"), f"{k}.unit"),
                label=c.text(merged.get("label"), f"{k}.label"),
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
    if not isinstance(name, str):
        raise c.fail(f"{key}.table", f"must be a level table's name, got {_short(name)}")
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
        if not isinstance(stack, (Mapping, list, tuple)):
            raise c.fail(f"{k}.perturbations", f"must be a list of perturbations ([] for none), got {_short(stack)}")
        stack = _stack(c, stack, f"{k}.perturbations") if stack else ()
        out.append((label, stack))
    return tuple(out)


_GLOBAL_PARAM_KEYS = ("table", "axis", "range", "distribution", "hold", "perturbation", "unit", "label")


def _count(c: _Checker, value: Any, key: str, *, low: int, high: int = INT_MAX) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise c.fail(key, f"must be an integer >= {low}, got {_short(value)}")
    if value > high:
        raise c.fail(key, f"must be an integer <= {high}, got {_short(value)}")
    return int(value)


def _global(c: _Checker, kind: str, proto: dict, key: str, tables: dict[str, dict]):
    """The SALib design of a ``morris`` or ``sobol`` protocol (see :mod:`vio_gym.sensitivity.design`)."""
    from vio_gym.sensitivity.design import is_power_of_two, sample_design

    settings: dict[str, Any] = {"seed": _count(c, proto.get("seed", 0), f"{key}.seed", low=0, high=2**32 - 1)}
    settings["resamples"] = _count(c, proto.get("resamples", 1000), f"{key}.resamples", low=10, high=100_000)
    conf = c.number(proto.get("confidence", 0.95), f"{key}.confidence")
    if not 0.0 < conf < 1.0:
        raise c.fail(f"{key}.confidence", f"must be between 0 and 1 (exclusive), got {conf!r}")
    settings["confidence"] = conf
    if kind == "morris":
        settings["trajectories"] = _count(c, proto.get("trajectories", 10), f"{key}.trajectories", low=2,
                                          high=10_000)
        levels = _count(c, proto.get("levels", 4), f"{key}.levels", low=2, high=1000)
        if levels % 2:
            raise c.fail(f"{key}.levels", f"must be even (Morris' grid with the step p / (2 (p - 1))), got {levels}")
        settings["levels"] = levels
    else:
        n = _count(c, proto["N"], f"{key}.N", low=2, high=2**20)
        if not is_power_of_two(n):
            lo = 1 << (n.bit_length() - 1)
            raise c.fail(f"{key}.N", f"must be a power of two (Sobol' sequence balance), got {n}; "
                                     f"try {lo} or {lo * 2}")
        settings["N"] = n
        second = proto.get("second_order", False)
        if not isinstance(second, bool):
            raise c.fail(f"{key}.second_order", f"must be true or false, got {second!r}")
        settings["second_order"] = second
    factors = _factors(c, proto["parameters"], f"{key}.parameters", tables)
    return sample_design(kind, factors, settings, file=c.file, field=key)


def _factors(c: _Checker, value: Any, key: str, tables: dict[str, dict]) -> list:
    """The parameters of a global protocol as :class:`~vio_gym.sensitivity.design.Factor`."""
    from vio_gym.sensitivity.design import Factor

    if not isinstance(value, Mapping) or not value:
        raise c.fail(key, "must be a non-empty mapping of parameter names")
    out: list[Factor] = []
    axes_of: dict[str, tuple[str, ...]] = {}
    for name, entry in value.items():
        k = f"{key}.{name}"
        c.name(name, k)
        entry = c.optional_mapping(entry, k, _GLOBAL_PARAM_KEYS)
        hold_allowed: tuple[str, ...] = ()
        if "perturbation" in entry:
            for bad in ("table", "axis"):
                if bad in entry:
                    raise c.fail(f"{k}.{bad}", "an inline 'perturbation' takes no level table")
            template = _stack(c, entry["perturbation"], f"{k}.perturbation")
            if _placeholders(template) != {"level"}:
                raise c.fail(f"{k}.perturbation", "an inline template must use $level, and only $level")
            if "range" not in entry:
                raise c.fail(f"{k}.range", "is required for an inline perturbation")
            levels, unit, placeholder, group, table_name = None, "", "level", str(name), ""
        else:
            table_name = entry.get("table", name)
            if not isinstance(table_name, str):
                raise c.fail(f"{k}.table", f"must be a level table's name, got {_short(table_name)}")
            table = tables.get(table_name)
            if table is None:
                why = _closest(table_name, tables) if tables else " (the scenario names no level tables: add 'levels: paper')"
                raise c.fail(f"{k}.table" if "table" in entry else k, f"no level table {table_name!r}{why}")
            template = table["perturbation"]
            multi = "axes" in table and len(table["axes"]) >= 2
            if multi:
                axes = dict(table["axes"])
                axis = entry.get("axis", name if name in axes else None)
                if axis is not None and not isinstance(axis, str):
                    raise c.fail(f"{k}.axis", f"must be an axis name, got {_short(axis)}")
                if axis is None:
                    raise c.fail(f"{k}.axis", f"table {table_name!r} has axes {', '.join(axes)}: say which one")
                if axis not in axes:
                    raise c.fail(f"{k}.axis", f"table {table_name!r} has no axis {axis!r}; it has {', '.join(axes)}")
                levels, placeholder = axes[axis], str(axis)
                unit = str(table.get("units", {}).get(axis, "") or "")
                group = f"table:{table_name}"
                axes_of[group] = tuple(axes)
                hold_allowed = tuple(a for a in axes if a != axis)
            else:
                if "axis" in entry:
                    raise c.fail(f"{k}.axis", f"table {table_name!r} has one axis: give no 'axis'")
                if "levels" not in table:
                    raise c.fail(k, f"level table {table_name!r} has no levels")
                levels, placeholder, group = table["levels"], "level", str(name)
                unit = str(table.get("unit", "") or "")
        unit = c.text(entry.get("unit"), f"{k}.unit", default=unit)
        low, high = _range(c, entry.get("range"), levels, f"{k}.range")
        dist, shape = _distribution(c, entry.get("distribution"), low, high, f"{k}.distribution")
        hold = {}
        if "hold" in entry:
            given = c.optional_mapping(entry["hold"], f"{k}.hold", _AnyKeys())
            for a, v in given.items():
                if a not in hold_allowed:
                    allowed = ", ".join(hold_allowed) or "nothing (no other axis)"
                    raise c.fail(f"{k}.hold.{a}", f"is no other axis of the table; it may hold {allowed}")
                hold[str(a)] = c.number(v, f"{k}.hold.{a}")
        label = c.text(entry.get("label"), f"{k}.label")
        out.append(Factor(name=str(name), template=template, placeholder=placeholder, group=group, low=low,
                          high=high, distribution=dist, shape=shape, hold=FrozenDict(hold), unit=unit,
                          table=table_name, label=label))
    return _merge_groups(c, out, axes_of, key)


def _merge_groups(c: _Checker, factors: list, axes_of: dict[str, tuple[str, ...]], key: str) -> list:
    """Check the factors sharing a multi-axis table (one wrapper): one factor per axis,
    every other axis held, holds that agree; each factor then carries the group's holds."""
    import dataclasses

    out = list(factors)
    for group, axes in axes_of.items():
        members = [f for f in factors if f.group == group]
        seen: dict[str, str] = {}
        hold: dict[str, float] = {}
        for f in members:
            if f.placeholder in seen:
                raise c.fail(f"{key}.{f.name}.axis", f"axis {f.placeholder!r} is already parameter {seen[f.placeholder]!r}")
            seen[f.placeholder] = f.name
        for f in members:
            for a, v in f.hold.items():
                if a in seen:
                    raise c.fail(f"{key}.{f.name}.hold.{a}", f"axis {a!r} is parameter {seen[a]!r}: it cannot be held")
                if a in hold and hold[a] != v:
                    raise c.fail(f"{key}.{f.name}.hold.{a}", f"holds {v!r}, another parameter of the table holds {hold[a]!r}")
                hold[a] = v
        table = members[0].table
        for a in axes:
            if a not in seen and a not in hold:
                raise c.fail(f"{key}.{members[0].name}.hold",
                             f"axis {a!r} of table {table!r} is no parameter: hold it (hold: {{{a}: value}}) "
                             "or add a parameter for it")
        for i, f in enumerate(out):
            if f.group == group:
                out[i] = dataclasses.replace(f, hold=FrozenDict(hold))
    return out


def _range(c: _Checker, value: Any, levels: tuple | None, key: str) -> tuple[float, float]:
    """``(low, high)``: given, or the table's extreme levels."""
    if value is None:
        nums = [v for v in (levels or ()) if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if levels is None or len(nums) != len(levels) or len(nums) < 2:
            raise c.fail(key, "is required (the table's levels are not numbers)")
        return float(min(nums)), float(max(nums))
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise c.fail(key, f"must be [low, high], got {value!r}")
    low, high = c.number(value[0], f"{key}[0]"), c.number(value[1], f"{key}[1]")
    if not low < high:
        raise c.fail(key, f"low must be below high, got [{low:g}, {high:g}]")
    return low, high


def _distribution(c: _Checker, value: Any, low: float, high: float, key: str) -> tuple[str, tuple[float, ...]]:
    """``(name, shape)`` of a parameter's distribution over its range."""
    from vio_gym.sensitivity.design import DISTRIBUTIONS

    if value is None or value == "uniform":
        return "uniform", ()
    if isinstance(value, str):
        value = {"name": value}
    entry = c.mapping(value, key, ("name", "peak", "mean", "sd"))
    name = entry.get("name")
    if not isinstance(name, str) or name not in DISTRIBUTIONS:
        raise c.fail(f"{key}.name", f"must be one of {', '.join(DISTRIBUTIONS)}, got {name!r}")
    needs = {"uniform": (), "log-uniform": (), "triangular": ("peak",), "normal": ("mean", "sd")}[name]
    for extra in set(entry) - {"name", *needs}:
        raise c.fail(f"{key}.{extra}", f"a {name} distribution takes {', '.join(needs) or 'no other key'}")
    shape = []
    for n in needs:
        if n not in entry:
            raise c.fail(f"{key}.{n}", f"is required for a {name} distribution")
        shape.append(c.number(entry[n], f"{key}.{n}"))
    if name == "log-uniform" and not low > 0:
        raise c.fail(f"{key}.name", f"a log-uniform range must be positive, got [{low:g}, {high:g}]")
    if name == "triangular" and not low <= shape[0] < high:
        raise c.fail(f"{key}.peak", f"must lie in the range [{low:g}, {high:g}), got {shape[0]:g}")
    if name == "normal":
        if not shape[1] > 0:
            raise c.fail(f"{key}.sd", f"must be > 0, got {shape[1]:g}")
        if not low <= shape[0] <= high:
            raise c.fail(f"{key}.mean", f"must lie in the range [{low:g}, {high:g}], got {shape[0]:g}")
    return str(name), tuple(shape)


def scenario_summary(s: Scenario) -> dict[str, Any]:
    """A JSON summary of a scenario (what the store keeps beside the runs)."""
    designs = s.design_runs() if any(p.is_global for p in s.protocols) else {}
    protocols = []
    for p in s.protocols:
        entry: dict[str, Any] = {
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
        if p.is_global:
            entry["parameters"] = [f.summary() for f in p.design.factors]
            entry["design"] = {**p.design.summary(), "runs": designs[p.name]}
        protocols.append(entry)
    return {
        "name": s.name,
        "path": None if s.path is None else str(s.path),
        "metric": s.metric,
        "failure_factor": s.failure_factor,
        "timeout": s.timeout,
        "seeds": list(s.seeds),
        "protocols": protocols,
        "source": thaw(s.source),
    }
