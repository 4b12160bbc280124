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
    realtime: {cpu_scale: 4, policy: drop}   # play at the sensor clock on a CPU 4x slower
                                     # (or a number: the cpu_scale; vio_gym.run.realtime)
    timeout: 600                     # seconds a run may take before it is killed
    baseline: true                   # add one unperturbed run per sequence/estimator/seed
    metric: penalised_rmse           # the RMSE the report plots
    failure_factor: null             # relative RMSE above which a run counts as failed
    levels: paper                    # level tables: a bundled table's name, or a
                                     # file relative to this one (levels/paper.yaml)
    protocols*:
      oat:                           # one parameter at a time
        kind: oat
        seeds: [0, 1, 2]             # any protocol: its own seeds (default: the scenario's)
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

Each protocol kind is a module of :mod:`vio_gym.sweep.protocols` that validates its own
keys and expands to points; this module holds what every scenario has and crosses the
points with the sequences, estimators and seeds. Every protocol may give its own
``seeds:`` (a list or a count, as the scenario's), which replace the scenario's for its
runs (the paper: three seeds for the OAT, one per grid cell); the baseline runs take the
scenario's seeds and every protocol's.

A ``morris`` or ``sobol`` protocol is a SALib design (:mod:`vio_gym.sweep.protocols.design`;
``docs/sensitivity.md``); each design point is an ordinary run tagged with the point
(``axes``), and a point whose run another protocol already plans is that run.

:meth:`Scenario.select` cuts a scenario to a subset of its runs (``vio-gym sweep --only
KEY=VALUE --fraction F``, :mod:`vio_gym.sweep.subset`); the summary the store keeps
says which (``subset``).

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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_gym.errors import ScenarioError
from vio_gym.sweep.protocols import (
    GLOBAL_KINDS,
    KINDS,
    Parameter,
    Protocol,
    find_kind,
    kind_names,
    kind_of,
)
from vio_gym.sweep.protocols.common import (
    INT_MAX,
    INT_MIN,
    NAME_RULE,
    AnyKeys,
    Checker,
    find_big_int,
    is_safe_name,
    levels,
    short,
    stack,
    substitute,
)
from vio_gym.sweep.spec import FrozenDict, RunSpec, thaw

# The names this module had before the protocol kinds became modules (other modules and
# tests import them from here).
_Checker, _AnyKeys, _short, _NAME_RULE = Checker, AnyKeys, short, NAME_RULE
_levels, _stack = levels, stack
__all__ = ["GLOBAL_KINDS", "INT_MAX", "INT_MIN", "KINDS", "MAX_SECONDS", "MAX_SEED_COUNT", "MIN_RULE_SECONDS",
           "MIN_TIMEOUT", "Parameter", "Protocol", "Scenario", "UNIT_DIVISORS", "bundled_dir", "bundled_names",
           "find_big_int", "is_safe_name", "load_scenario", "parse_scenario", "read_yaml", "scenario_summary",
           "substitute"]

_TOP_KEYS = {
    "name": False,
    "description": False,
    "sequences": True,
    "estimators": True,
    "seeds": False,
    "failure_rule": False,
    "ground_truth": False,
    "realtime": False,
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
#: The most seeds a ``seeds: N`` count may ask for (a list may name any int64 seeds).
MAX_SEED_COUNT = 10_000

@dataclass(frozen=True)
class Scenario:
    """A validated scenario file (or a subset of one: :meth:`select`)."""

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
    #: Real-time playback of every run (``cpu_scale``, ``policy``), or {}: none.
    realtime: Mapping[str, Any] = field(default_factory=FrozenDict)
    #: The run filter that cut this scenario from its file (``{only, fraction}``), or {}.
    subset: Mapping[str, Any] = field(default_factory=FrozenDict)

    def expand(self) -> list[RunSpec]:
        """All runs, in a stable order; identical runs appear once."""
        return self._plan()[0]

    def design_runs(self) -> dict[str, list[dict[str, Any]]]:
        """For each global protocol, the run behind every design point: a list of
        ``{sequence, sequence_options, label, seed, run_ids}`` (``run_ids[i]`` is the run
        of design row i) per sequence, estimator label and seed."""
        return self._plan()[1]

    def seeds_of(self, protocol: Protocol | None) -> tuple[int, ...]:
        """The seeds of a protocol's runs: its own, else the scenario's. The baseline
        (``None``) takes the scenario's seeds and then every protocol's own others."""
        if protocol is not None:
            return protocol.seeds or self.seeds
        out = list(self.seeds)
        for p in self.protocols:
            out.extend(s for s in p.seeds if s not in out)
        return tuple(out)

    def select(self, only: Mapping[str, Any] | None = None, fraction: float | None = None) -> Scenario:
        """This scenario cut to a subset of its runs (see :mod:`vio_gym.sweep.subset`):
        ``only`` ``{key: values}`` (estimator, sequence, protocol, parameter, seed) and
        a deterministic, stratified ``fraction`` of what is left."""
        from vio_gym.sweep.subset import select

        return select(self, only, fraction)

    def _points(self) -> list[tuple[Protocol | None, dict[str, Any], tuple]]:
        """Baseline, then the points of the ``oat``, ``grid``, ``list`` (any kind that is
        no global design) protocols, then those of the global designs."""
        points: list[tuple[Protocol | None, dict[str, Any], tuple]] = []
        if self.baseline:
            points.append((None, {"protocol": "baseline"}, ()))
        ordered = [p for p in self.protocols if not p.is_global] + [p for p in self.protocols if p.is_global]
        for proto in ordered:
            for tags, stack_ in proto.points():
                points.append((proto, {"protocol": proto.name, **tags}, stack_))
        return points

    def _spec(self, seq: str, seq_opts: Mapping[str, Any], est: str, cfg: Mapping[str, Any], label: str,
              tags: dict[str, Any], stack_: tuple, seed: int) -> RunSpec:
        return RunSpec(sequence=seq, sequence_options=seq_opts, estimator=est, estimator_config=cfg,
                       perturbations=stack_, seed=seed, failure_rule=self.failure_rule,
                       tags={**tags, "label": label}, ground_truth=self.ground_truth, realtime=self.realtime)

    def _plan(self) -> tuple[list[RunSpec], dict[str, list[dict[str, Any]]]]:
        """Runs, and the runs of each global design point.

        The ``oat``, ``grid`` and ``list`` points come first, then the global designs. A
        design point whose run (everything but where it sits in the scenario: sequence,
        estimator, config and label, stack, seed, rule) is already planned -- by another
        protocol, or twice in one design -- reuses that run rather than adding one. A
        subset's ``fraction`` keeps only the runs :func:`vio_gym.sweep.subset.thin` picks
        of the protocols that are no global design (a design is cut by :meth:`select`)."""
        specs: dict[str, RunSpec] = {}
        content: dict[str, str] = {}
        designs: dict[str, list[dict[str, Any]]] = {p.name: [] for p in self.protocols if p.is_global}
        points = self._points()
        kept = None
        if self.subset.get("fraction") is not None:
            from vio_gym.sweep.subset import thin

            kept = thin(self, points, float(self.subset["fraction"]))
        for seq, seq_opts in self.sequences:
            for est, cfg, label in self.estimators:
                per_seed: dict[tuple[str, int], list[str]] = {}
                for proto, tags, stack_ in points:
                    is_global = proto is not None and proto.is_global
                    for seed in self.seeds_of(proto):
                        spec = self._spec(seq, seq_opts, est, cfg, label, tags, stack_, seed)
                        if kept is not None and proto is not None and not is_global and spec.run_id not in kept:
                            continue
                        ckey = _content_key(spec)
                        rid = content.get(ckey) if is_global else None
                        if rid is None:
                            rid = spec.run_id
                            specs.setdefault(rid, spec)
                            content.setdefault(ckey, rid)
                        if is_global:
                            per_seed.setdefault((proto.name, seed), []).append(rid)
                for (pname, seed), ids in per_seed.items():
                    designs[pname].append({"sequence": seq, "sequence_options": thaw(seq_opts), "label": label,
                                           "seed": seed, "run_ids": ids})
        return list(specs.values()), designs

    def range_probes(self) -> list[RunSpec]:
        """Runs that are never run: the probes of each protocol kind that has them (each
        parameter of each global design alone at the two ends of its range, the rest of its
        wrapper at the others' lows), tagged with the parameter and the level, so
        validation names the parameter whose range a wrapper refuses
        (``protocols.P.parameters.NAME``) before it meets the whole design."""
        if not self.sequences or not self.estimators:
            return []
        (seq, seq_opts), (est, cfg, label) = self.sequences[0], self.estimators[0]
        out = []
        for proto in self.protocols:
            probes = kind_of(proto.kind).probes
            if probes is None:
                continue
            for tags, stack_ in probes(proto):
                out.append(self._spec(seq, seq_opts, est, cfg, label, {"protocol": proto.name, **tags}, stack_,
                                      self.seeds_of(proto)[0]))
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
    realtime = _realtime(c, top.get("realtime"))
    baseline = top.get("baseline", True)
    if not isinstance(baseline, bool):
        raise c.fail("baseline", f"must be true or false, got {baseline!r}")
    metric = top.get("metric", "penalised_rmse")
    if not isinstance(metric, str) or metric not in _METRICS:
        raise c.fail("metric", f"must be one of {', '.join(_METRICS)}, got {metric!r}")
    factor = top.get("failure_factor")
    if factor is not None:
        factor = c.number(factor, "failure_factor", positive=True)

    tables = _level_tables(c, top.get("levels"), file, allow_import)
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
        realtime=FrozenDict(realtime),
    )


def _realtime(c: _Checker, value: Any) -> dict[str, Any]:
    """The ``realtime`` block (:class:`vio_gym.run.realtime.RealTime`): ``{cpu_scale, policy}``
    as given, or {} for none; recorded costs (``costs``) are not a scenario's to give."""
    if value is None:
        return {}
    from vio_gym.errors import VioGymError
    from vio_gym.run.realtime import RealTime

    given = {"cpu_scale": value} if isinstance(value, (int, float)) and not isinstance(value, bool) else \
        dict(c.mapping(value, "realtime", {"cpu_scale": True, "policy": False}))
    try:
        rt = RealTime.from_any(given)
    except VioGymError as exc:
        raise c.fail(exc.field or "realtime", exc.message) from None
    return {"cpu_scale": rt.cpu_scale, "policy": rt.policy}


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
    return seed_list(c, value, "seeds")


def seed_list(c: Checker, value: Any, key: str) -> tuple[int, ...]:
    """Seeds given as a count (``3`` -> ``(0, 1, 2)``) or a list of distinct int64 seeds >= 0."""
    if isinstance(value, int) and not isinstance(value, bool):
        if not 1 <= value <= MAX_SEED_COUNT:
            raise c.fail(key, f"a seed count must be in [1, {MAX_SEED_COUNT}], got {_short(value)}")
        return tuple(range(value))
    seeds = c.nonempty_list(value, key)
    for i, s in enumerate(seeds):
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= INT_MAX:
            raise c.fail(f"{key}[{i}]", f"must be an integer in [0, 2**63 - 1], got {_short(s)}")
    if len(set(seeds)) != len(seeds):
        raise c.fail(key, "holds a seed twice")
    return tuple(seeds)


_TABLE_KEYS = ("perturbation", "levels", "nominal", "unit", "label", "description", "fixed", "axes")
#: Units a level table may be written in, with the divisor to the wrapper argument's own
#: unit (the wrappers take degrees, centimetres and pixels; rates as fractions).
UNIT_DIVISORS = {"%": 100.0, "percent": 100.0, "deg": 1.0, "cm": 1.0, "px": 1.0, "": 1.0}


def _level_tables(c: _Checker, value: Any, file: Path | None, allow_import: bool = False) -> dict[str, dict]:
    """Parameter tables of a level-table file (``scenarios/levels/paper.yaml``); a scenario
    file's table file is read only inside the folders the user named (:mod:`vio_gym.trust`)."""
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
        if file is not None:
            from vio_gym.trust import check_read

            check_read(path, allow_import=allow_import, file=file, field="levels")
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



def _protocols(c: _Checker, value: Any, tables: dict[str, dict]) -> tuple[Protocol, ...]:
    """Each protocol, parsed by the module of its kind (:data:`vio_gym.sweep.protocols.KINDS`)."""
    import dataclasses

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
        spec = find_kind(kind) if isinstance(kind, str) and kind else None
        if spec is None:
            raise c.fail(f"{key}.kind", f"must be one of {', '.join(kind_names())}, got {_short(kind)}")
        proto = c.mapping(proto, key, spec.all_keys())
        parsed = spec.parse(c, pname, proto, key, tables)
        if "seeds" in proto and proto["seeds"] is not None:
            parsed = dataclasses.replace(parsed, seeds=seed_list(c, proto["seeds"], f"{key}.seeds"))
        out.append(parsed)
    return tuple(out)

def scenario_summary(s: Scenario) -> dict[str, Any]:
    """A JSON summary of a scenario (what the store keeps beside the runs): each protocol's
    entry as its kind writes it, its own ``seeds`` when it has them, and the ``subset``
    when the scenario is one (:meth:`Scenario.select`)."""
    designs = s.design_runs() if any(p.is_global for p in s.protocols) else {}
    protocols = []
    for p in s.protocols:
        entry: dict[str, Any] = {"name": p.name, "kind": p.kind, **kind_of(p.kind).summary(p, designs)}
        if p.seeds:
            entry["seeds"] = list(p.seeds)
        protocols.append(entry)
    out = {
        "name": s.name,
        "path": None if s.path is None else str(s.path),
        "metric": s.metric,
        "failure_factor": s.failure_factor,
        "timeout": s.timeout,
        "seeds": list(s.seeds),
        "protocols": protocols,
        "source": thaw(s.source),
    }
    if s.subset:
        out["subset"] = thaw(s.subset)
    return out
