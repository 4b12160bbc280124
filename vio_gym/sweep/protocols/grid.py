"""``kind: grid``: the cartesian product of axes, one template filled at every point.

::

    occlusion:
      kind: grid
      table: occlusion             # axes and template from a multi-axis level table,
      axes: {dynamics: [0.1, 1, 10]}   # optionally fewer levels on some axes
    my_grid:
      kind: grid
      axes: {p: [10, 50], d: [0.1, 1.0]}      # lists, or names of single-axis tables
      perturbation: {name: Occlusion, rate: "$p*0.01", dynamics: $d}

Each point is tagged with its axes' values (``axes``).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping
from typing import Any

from vio_gym.sweep.protocols.base import Point, Protocol, ProtocolKind, parameters_summary, register
from vio_gym.sweep.protocols.common import (
    Checker,
    closest,
    levels,
    numeric_levels,
    placeholders,
    short,
    stack,
    substitute,
)

KEYS = {"axes": False, "perturbation": False, "table": False}


def parse(c: Checker, name: str, proto: dict, key: str, tables: Mapping[str, dict]) -> Protocol:
    axes, template = _grid(c, proto, key, tables)
    missing = placeholders(template) - {a for a, _ in axes}
    if missing:
        raise c.fail(f"{key}.perturbation", f"uses ${sorted(missing)[0]}, which is not an axis")
    for a, values in axes:
        numeric_levels(c, a, values, template, f"{key}.axes.{a}")
    return Protocol(name, "grid", axes=axes, perturbation=template)


def _grid(c: Checker, proto: dict, key: str, tables: Mapping[str, dict]) -> tuple[tuple, tuple]:
    """Axes and template of a grid: inline, or from a multi-axis level table whose
    axes ``axes`` may restrict to fewer levels."""
    if "table" not in proto:
        for needed in ("axes", "perturbation"):
            if needed not in proto:
                raise c.fail(f"{key}.{needed}", "is required (or give 'table')")
        return parse_axes(c, proto["axes"], f"{key}.axes", tables), stack(
            c, proto["perturbation"], f"{key}.perturbation")
    name = proto["table"]
    if not isinstance(name, str):
        raise c.fail(f"{key}.table", f"must be a level table's name, got {short(name)}")
    table = tables.get(name)
    if table is None or "axes" not in table or len(table["axes"]) < 2:
        raise c.fail(f"{key}.table", f"no multi-axis level table {name!r}{closest(str(name), tables)}")
    axes = dict(table["axes"])
    if "axes" in proto:
        given = dict(parse_axes(c, proto["axes"], f"{key}.axes", tables))
        for a in given:
            if a not in axes:
                raise c.fail(f"{key}.axes.{a}", f"table {name!r} has no axis {a!r}; it has {', '.join(axes)}")
        axes.update(given)
    template = proto.get("perturbation")
    template = table["perturbation"] if template is None else stack(c, template, f"{key}.perturbation")
    return tuple(axes.items()), template


def parse_axes(c: Checker, value: Any, key: str, tables: Mapping[str, dict]) -> tuple:
    """``((axis, levels), ...)`` of a mapping of axis names to level lists or to the
    names of single-axis level tables."""
    if not isinstance(value, Mapping) or not value:
        raise c.fail(key, "must be a non-empty mapping of axis names to levels")
    out = []
    for name, values in value.items():
        k = f"{key}.{name}"
        if isinstance(values, str):
            table = tables.get(values)
            if table is None or "levels" not in table:
                raise c.fail(k, f"no level table {values!r}{closest(values, tables)}")
            values = list(table["levels"])
        out.append((str(name), levels(c, values, k)))
    return tuple(out)


def points(proto: Protocol) -> Iterator[Point]:
    names = [a for a, _ in proto.axes]
    for values in itertools.product(*(v for _, v in proto.axes)):
        point = dict(zip(names, values))
        yield {"axes": point}, substitute(proto.perturbation, point)


KIND = register(ProtocolKind(name="grid", keys=KEYS, parse=parse, points=points, summary=parameters_summary,
                             trust={"axes": "value", "perturbation": "value", "table": "value"}))
