"""Global designs: the parameters of a ``morris`` or ``sobol`` protocol and SALib's sample.

The kinds themselves are :mod:`vio_gym.sweep.protocols.morris` and
:mod:`vio_gym.sweep.protocols.sobol`; this module is what they share (and what
:mod:`vio_gym.sensitivity` analyses).

A :class:`Factor` is one perturbed parameter with a range in its level table's own unit
and scale (``x`` in [-2, 2] for the 10^x tables, degrees for ``R_IC``, per cent for the
occlusion rate, ...) and a distribution over it. A :class:`Design` is SALib's sample
over the factors, one row per design point; :meth:`Design.stack` turns a row into the
perturbation stack of an ordinary run, built from the same templates as the ``oat`` and
``grid`` protocols, so every design point is a run like any other.

Two samplers (SALib):

- ``morris`` (:func:`SALib.sample.morris.sample`): ``trajectories`` r one-at-a-time
  paths through a ``levels``-point grid of the unit hypercube, r (D + 1) points for D
  factors. Path k is drawn from the same random stream whatever r is, so raising
  ``trajectories`` keeps the first paths (and their runs).
- ``sobol`` (:func:`SALib.sample.sobol.sample`): Saltelli's scheme on a scrambled
  Sobol' sequence, ``N`` base samples (a power of two), N (D + 2) points, or
  N (2D + 2) with second-order indices. The base sequence is a prefix of itself, so
  doubling ``N`` keeps the first base samples (and their runs).

Design values are rounded to 12 significant digits, so the runs' ids (a hash of the
perturbation values) do not depend on the last bit of a floating-point computation.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.errors import ScenarioError
from vio_gym.sweep.protocols.common import (
    AnyKeys,
    Checker,
    closest,
    placeholders,
    short,
    stack,
    substitute,
)
from vio_gym.sweep.spec import FrozenDict

#: Protocol kinds that are global designs.
METHODS = ("morris", "sobol")
#: Distributions a factor may take over its range (SALib's name in brackets): ``uniform``
#: (``unif``), ``log-uniform`` over a positive range (``logunif``: the occlusion dynamics
#: d in [0.05, 20], whose levels are spaced by factors), ``triangular`` with a ``peak``
#: (``triang``), ``normal`` with ``mean`` and ``sd``, truncated to the range (``truncnorm``).
DISTRIBUTIONS = ("uniform", "log-uniform", "triangular", "normal")

_DIGITS = 12


def _round(value: float) -> float:
    return float(f"{float(value):.{_DIGITS}g}")


@dataclass(frozen=True)
class Factor:
    """One parameter of a global design (a SALib "variable").

    Args:
        name: the parameter's name in the scenario (a tag of every run).
        template: perturbation template (wrapper dicts) with ``$<placeholder>``.
        placeholder: the template's placeholder this factor fills (``level`` for a
            single-axis table or an inline template, the axis name of a multi-axis table).
        group: factors of one group share one template (the axes of one multi-axis
            table, e.g. occlusion rate and dynamics: one ``Occlusion`` wrapper).
        low, high: the range, in the table's unit and scale (``unit``).
        distribution: one of :data:`DISTRIBUTIONS`.
        shape: ``(peak,)`` of a triangular, ``(mean, sd)`` of a normal, in ``unit``.
        hold: values of the group's other placeholders that are no factor (an axis of a
            multi-axis table held fixed, e.g. ``{"dynamics": 1.0}``).
        unit: the unit of ``low``/``high`` (``x: 10^x × nominal``, ``deg``, ``%``, ...).
        table: the level table it comes from ("" for an inline template).
        label: a human label for plots.
    """

    name: str
    template: tuple[Mapping[str, Any], ...]
    placeholder: str
    group: str
    low: float
    high: float
    distribution: str = "uniform"
    shape: tuple[float, ...] = ()
    hold: Mapping[str, Any] = field(default_factory=FrozenDict)
    unit: str = ""
    table: str = ""
    label: str = ""

    def summary(self) -> dict[str, Any]:
        """JSON description (what a results folder keeps of the factor)."""
        return {
            "name": self.name, "low": self.low, "high": self.high,
            "distribution": self.distribution, "shape": list(self.shape), "hold": dict(self.hold),
            "unit": self.unit, "table": self.table, "label": self.label,
        }


@dataclass(frozen=True)
class Design:
    """SALib's sample over ``factors``: ``X[i]`` is design point i, in the factors' units.

    Args:
        method: ``morris`` or ``sobol``.
        factors: the factors, in column order.
        settings: the sampler's settings (``trajectories``, ``levels``, ``seed`` for
            Morris; ``N``, ``second_order``, ``seed`` for Sobol') and the analysis'
            (``resamples``, ``confidence``).
        X: the design matrix, one tuple per point.
    """

    method: str
    factors: tuple[Factor, ...]
    settings: Mapping[str, Any]
    X: tuple[tuple[float, ...], ...]

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def block(self) -> int:
        """Points per independent unit: a Morris trajectory (D + 1) or one Sobol' base
        sample with its cross-samples (D + 2, or 2D + 2 with second order)."""
        d = len(self.factors)
        if self.method == "morris":
            return d + 1
        return 2 * d + 2 if self.settings.get("second_order") else d + 2

    @property
    def blocks(self) -> int:
        """Number of trajectories (Morris) or base samples (Sobol')."""
        return len(self.X) // self.block

    def problem(self) -> dict[str, Any]:
        """SALib's problem dict (names, bounds, dists)."""
        return salib_problem([f.summary() for f in self.factors])

    def point(self, i: int) -> dict[str, float]:
        """``{factor: value}`` of design point ``i``."""
        return dict(zip(self.names, self.X[i]))

    def stack(self, i: int) -> tuple[Mapping[str, Any], ...]:
        """The perturbation stack of design point ``i``: each group's template with its
        factors' values (and held values) substituted, groups in factor order."""
        values: dict[str, dict[str, Any]] = {}
        templates: dict[str, tuple] = {}
        for f, v in zip(self.factors, self.X[i]):
            if f.group not in values:
                values[f.group] = dict(f.hold)
                templates[f.group] = f.template
            values[f.group][f.placeholder] = v
        out: list[Mapping[str, Any]] = []
        for group, template in templates.items():
            out.extend(substitute(template, values[group]))
        return tuple(out)

    def summary(self) -> dict[str, Any]:
        """JSON description: method, settings, factors and the matrix."""
        return {
            "method": self.method,
            "settings": dict(self.settings),
            "factors": [f.summary() for f in self.factors],
            "X": [list(row) for row in self.X],
            "block": self.block,
            "salib": salib_version(),
        }


def salib_problem(factors: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """SALib's problem dict of factors given as :meth:`Factor.summary` dicts: names,
    ``bounds`` and ``dists`` (``unif [lo, hi]``, ``triang [lo, hi, peak fraction]``,
    ``truncnorm [lo, hi, mean, sd]``)."""
    bounds, dists = [], []
    for f in factors:
        lo, hi, shape = float(f["low"]), float(f["high"]), [float(v) for v in f.get("shape") or ()]
        dist = f.get("distribution", "uniform")
        if dist == "triangular":
            bounds.append([lo, hi, (shape[0] - lo) / (hi - lo)])
            dists.append("triang")
        elif dist == "normal":
            bounds.append([lo, hi, shape[0], shape[1]])
            dists.append("truncnorm")
        elif dist == "log-uniform":
            bounds.append([lo, hi])
            dists.append("logunif")
        else:
            bounds.append([lo, hi])
            dists.append("unif")
    return {"num_vars": len(factors), "names": [str(f["name"]) for f in factors], "bounds": bounds, "dists": dists}


def salib_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("SALib")
    except PackageNotFoundError:  # pragma: no cover - a dependency
        return "missing"


def _salib(file: Any, field: str):
    try:
        import SALib  # noqa: F401
    except ImportError:  # pragma: no cover - a dependency of vio-gym
        raise ScenarioError("global designs need SALib (pip install SALib)", file=file, field=field) from None


def sample_design(
    method: str,
    factors: Sequence[Factor],
    settings: Mapping[str, Any],
    *,
    file: Any = None,
    field: str = "",
) -> Design:
    """SALib's sample of ``method`` over ``factors`` (see the module doc).

    Args:
        method: ``morris`` or ``sobol``.
        factors: validated factors (low < high, shapes inside the range).
        settings: ``trajectories``, ``levels``, ``seed`` (Morris) or ``N``,
            ``second_order``, ``seed`` (Sobol'), already validated.
        file, field: named in an error SALib raises (e.g. a distribution it refuses).
    """
    import warnings

    _salib(file, field)
    factors = tuple(factors)
    problem = salib_problem([f.summary() for f in factors])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if method == "morris":
                from SALib.sample import morris

                X = morris.sample(problem, int(settings["trajectories"]), num_levels=int(settings["levels"]),
                                  seed=int(settings["seed"]))
            elif method == "sobol":
                from SALib.sample import sobol

                X = sobol.sample(problem, int(settings["N"]), calc_second_order=bool(settings["second_order"]),
                                 scramble=True, seed=int(settings["seed"]))
            else:
                raise ScenarioError(f"unknown design method {method!r}", file=file, field=field)
    except ValueError as exc:
        raise ScenarioError(f"SALib refused the design: {exc}", file=file, field=field) from None
    X = np.asarray(X, dtype=np.float64)
    if not np.all(np.isfinite(X)):
        raise ScenarioError("the design has non-finite values (check the distributions)", file=file, field=field)
    rows = tuple(tuple(_round(v) for v in row) for row in X)
    return Design(method=method, factors=factors, settings=FrozenDict(settings), X=rows)


def is_power_of_two(n: int) -> bool:
    return n >= 1 and (n & (n - 1)) == 0


#: The keys of every global design (besides ``kind`` and ``seeds``), with True if required.
COMMON_KEYS = {"parameters": True, "seed": False, "resamples": False, "confidence": False}
#: Their trust kinds (:mod:`vio_gym.trust`): values, naming nothing.
COMMON_TRUST = {k: "value" for k in COMMON_KEYS}


def parse_settings(c: Checker, proto: dict, key: str) -> dict[str, Any]:
    """The settings every design has: ``seed`` (of the sampler), and the analysis'
    ``resamples`` and ``confidence``."""
    settings: dict[str, Any] = {"seed": c.count(proto.get("seed", 0), f"{key}.seed", low=0, high=2**32 - 1)}
    settings["resamples"] = c.count(proto.get("resamples", 1000), f"{key}.resamples", low=10, high=100_000)
    conf = c.number(proto.get("confidence", 0.95), f"{key}.confidence")
    if not 0.0 < conf < 1.0:
        raise c.fail(f"{key}.confidence", f"must be between 0 and 1 (exclusive), got {conf!r}")
    settings["confidence"] = conf
    return settings


def design_points(proto: Any) -> Iterator[tuple[dict[str, Any], tuple[Mapping[str, Any], ...]]]:
    """One point per design row, in row order, tagged with the point as ``axes``."""
    for i in range(len(proto.design.X)):
        yield {"axes": proto.design.point(i)}, proto.design.stack(i)


def design_probes(proto: Any) -> Iterator[tuple[dict[str, Any], tuple[Mapping[str, Any], ...]]]:
    """Each parameter alone at the two ends of its range (the rest of its wrapper at the
    others' lows), tagged with the parameter and the level."""
    for f in proto.design.factors:
        members = [g for g in proto.design.factors if g.group == f.group]
        for level in (f.low, f.high):
            values = {**dict(f.hold), **{g.placeholder: g.low for g in members}, f.placeholder: level}
            yield {"parameter": f.name, "level": level}, substitute(f.template, values)


def design_summary(proto: Any, designs: Mapping[str, Any]) -> dict[str, Any]:
    """A design's part of the scenario summary: its factors, and the design with the run
    behind every point (``designs[name]``)."""
    return {"parameters": [f.summary() for f in proto.design.factors], "axes": [],
            "design": {**proto.design.summary(), "runs": designs[proto.name]}}


def first_blocks(design: Design, blocks: int, settings: Mapping[str, Any]) -> Design:
    """The design's first ``blocks`` blocks (trajectories, base samples) as a design of
    its own, with ``settings`` (the smaller ``trajectories`` or ``N``)."""
    import dataclasses

    return dataclasses.replace(design, X=design.X[: blocks * design.block], settings=FrozenDict(settings))


PARAM_KEYS = ("table", "axis", "range", "distribution", "hold", "perturbation", "unit", "label")


def parse_factors(c: Checker, value: Any, key: str, tables: dict[str, dict]) -> list:
    """The parameters of a global protocol as :class:`Factor`."""
    if not isinstance(value, Mapping) or not value:
        raise c.fail(key, "must be a non-empty mapping of parameter names")
    out: list[Factor] = []
    axes_of: dict[str, tuple[str, ...]] = {}
    for name, entry in value.items():
        k = f"{key}.{name}"
        c.name(name, k)
        entry = c.optional_mapping(entry, k, PARAM_KEYS)
        hold_allowed: tuple[str, ...] = ()
        if "perturbation" in entry:
            for bad in ("table", "axis"):
                if bad in entry:
                    raise c.fail(f"{k}.{bad}", "an inline 'perturbation' takes no level table")
            template = stack(c, entry["perturbation"], f"{k}.perturbation")
            if placeholders(template) != {"level"}:
                raise c.fail(f"{k}.perturbation", "an inline template must use $level, and only $level")
            if "range" not in entry:
                raise c.fail(f"{k}.range", "is required for an inline perturbation")
            levels, unit, placeholder, group, table_name = None, "", "level", str(name), ""
        else:
            table_name = entry.get("table", name)
            if not isinstance(table_name, str):
                raise c.fail(f"{k}.table", f"must be a level table's name, got {short(table_name)}")
            table = tables.get(table_name)
            if table is None:
                why = closest(table_name, tables) if tables else " (the scenario names no level tables: add 'levels: paper')"
                raise c.fail(f"{k}.table" if "table" in entry else k, f"no level table {table_name!r}{why}")
            template = table["perturbation"]
            multi = "axes" in table and len(table["axes"]) >= 2
            if multi:
                axes = dict(table["axes"])
                axis = entry.get("axis", name if name in axes else None)
                if axis is not None and not isinstance(axis, str):
                    raise c.fail(f"{k}.axis", f"must be an axis name, got {short(axis)}")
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
        low, high = parse_range(c, entry.get("range"), levels, f"{k}.range")
        dist, shape = parse_distribution(c, entry.get("distribution"), low, high, f"{k}.distribution")
        hold = {}
        if "hold" in entry:
            given = c.optional_mapping(entry["hold"], f"{k}.hold", AnyKeys())
            for a, v in given.items():
                if a not in hold_allowed:
                    allowed = ", ".join(hold_allowed) or "nothing (no other axis)"
                    raise c.fail(f"{k}.hold.{a}", f"is no other axis of the table; it may hold {allowed}")
                hold[str(a)] = c.number(v, f"{k}.hold.{a}")
        label = c.text(entry.get("label"), f"{k}.label")
        out.append(Factor(name=str(name), template=template, placeholder=placeholder, group=group, low=low,
                          high=high, distribution=dist, shape=shape, hold=FrozenDict(hold), unit=unit,
                          table=table_name, label=label))
    return merge_groups(c, out, axes_of, key)


def merge_groups(c: Checker, factors: list, axes_of: dict[str, tuple[str, ...]], key: str) -> list:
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


def parse_range(c: Checker, value: Any, levels: tuple | None, key: str) -> tuple[float, float]:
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


def parse_distribution(c: Checker, value: Any, low: float, high: float, key: str) -> tuple[str, tuple[float, ...]]:
    """``(name, shape)`` of a parameter's distribution over its range."""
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
