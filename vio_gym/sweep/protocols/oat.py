"""``kind: oat``: one parameter at a time, each at its levels, the others unperturbed.

::

    oat:
      kind: oat
      parameters:
        b_a: {}                    # everything from the level table 'b_a'
        f: {levels: [0.95, 1.0, 1.05]}     # the table's perturbation, other levels
        my_bias:                   # or fully inline
          perturbation: {name: ImuBias, accel_scale: $level}
          levels: [0.1, 1.0, 10.0]
          nominal: 1.0

A parameter's template uses ``$level``, and only it; each point is tagged with the
parameter and the level.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

from vio_gym.sweep.protocols.base import (
    Parameter,
    Point,
    Protocol,
    ProtocolKind,
    parameters_summary,
    register,
)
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

KEYS = {"parameters": True}
#: The keys of one parameter's entry.
PARAM_KEYS = ("perturbation", "levels", "nominal", "unit", "label", "table")


def parse(c: Checker, name: str, proto: dict, key: str, tables: Mapping[str, dict]) -> Protocol:
    return Protocol(name, "oat", parameters=parse_parameters(c, proto["parameters"], key, tables))


def parse_parameters(c: Checker, value: Any, key: str, tables: Mapping[str, dict]) -> tuple[Parameter, ...]:
    """The parameters of an ``oat`` protocol at ``key``, each from its level table
    (``table``, default its own name) with the entry's keys over the table's."""
    key = f"{key}.parameters"
    if not isinstance(value, Mapping) or not value:
        raise c.fail(key, "must be a non-empty mapping of parameter names")
    out = []
    for name, entry in value.items():
        k = f"{key}.{name}"
        c.name(name, k)
        entry = c.optional_mapping(entry, k, PARAM_KEYS)
        table_name = entry.get("table", name)
        if not isinstance(table_name, str):
            raise c.fail(f"{k}.table", f"must be a level table's name, got {short(table_name)}")
        table = tables.get(table_name)
        if "table" in entry and table is None:
            raise c.fail(f"{k}.table", f"no level table {table_name!r}{closest(table_name, tables)}")
        merged = {**(table or {}), **{kk: vv for kk, vv in entry.items() if kk != "table"}}
        for needed in ("perturbation", "levels"):
            if needed not in merged:
                why = (
                    f"no level table {table_name!r}{closest(str(table_name), tables)}"
                    if table is None
                    else f"level table {table_name!r} has none"
                )
                raise c.fail(f"{k}.{needed}", f"is required ({why})")
        values = levels(c, merged["levels"], f"{k}.levels")
        template = stack(c, merged["perturbation"], f"{k}.perturbation")
        missing = placeholders(template) - {"level"}
        if missing:
            raise c.fail(f"{k}.perturbation", f"uses ${sorted(missing)[0]}; an oat template may use only $level")
        if "level" not in placeholders(template):
            raise c.fail(f"{k}.perturbation", "does not use $level, so every level would be the same run")
        numeric_levels(c, "level", values, template, f"{k}.levels")
        out.append(
            Parameter(
                name=str(name),
                perturbation=template,
                levels=values,
                nominal=merged.get("nominal"),
                unit=c.text(merged.get("unit"), f"{k}.unit"),
                label=c.text(merged.get("label"), f"{k}.label"),
            )
        )
    return tuple(out)


def points(proto: Protocol) -> Iterator[Point]:
    for par in proto.parameters:
        for level in par.levels:
            yield {"parameter": par.name, "level": level}, substitute(par.perturbation, {"level": level})


KIND = register(ProtocolKind(name="oat", keys=KEYS, parse=parse, points=points, summary=parameters_summary,
                             trust={"parameters": "value"}))
