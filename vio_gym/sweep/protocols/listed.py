"""``kind: list``: explicit perturbation stacks, each with a label (the module is ``listed``:
a module ``list`` would hide the builtin in this package).

::

    extra:
      kind: list
      runs:
        - {label: blur_and_noise, perturbations: [{name: MotionBlur, length: 5}, ...]}
        - {label: clean, perturbations: []}

Each point is tagged with its label as the ``parameter``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

from vio_gym.sweep.protocols.base import Point, Protocol, ProtocolKind, parameters_summary, register
from vio_gym.sweep.protocols.common import NAME_RULE, Checker, is_safe_name, short, stack

KEYS = {"runs": True}


def parse(c: Checker, name: str, proto: dict, key: str, tables: Mapping[str, dict]) -> Protocol:
    return Protocol(name, "list", runs=parse_runs(c, proto["runs"], f"{key}.runs"))


def parse_runs(c: Checker, value: Any, key: str) -> tuple:
    """``((label, stack), ...)`` of a list of ``{label, perturbations}``."""
    out = []
    labels = set()
    for i, entry in enumerate(c.nonempty_list(value, key)):
        k = f"{key}[{i}]"
        entry = c.mapping(entry, k, {"label": True, "perturbations": True})
        label = entry["label"]
        if not is_safe_name(label) or label in labels:
            raise c.fail(f"{k}.label", f"must be a unique safe name ({NAME_RULE}), got {label!r}")
        labels.add(label)
        perturbations = entry["perturbations"]
        if not isinstance(perturbations, (Mapping, list, tuple)):
            raise c.fail(f"{k}.perturbations",
                         f"must be a list of perturbations ([] for none), got {short(perturbations)}")
        perturbations = stack(c, perturbations, f"{k}.perturbations") if perturbations else ()
        out.append((label, perturbations))
    return tuple(out)


def points(proto: Protocol) -> Iterator[Point]:
    for label, perturbations in proto.runs:
        yield {"parameter": label}, perturbations


def field(where: str, tags: Mapping[str, Any]) -> tuple[str, str]:
    """A run's key in the scenario file: the protocol's ``runs``, and its label."""
    label = tags.get("parameter")
    return (f"{where}.runs", f"run {label!r}") if label is not None else (where, "")


KIND = register(ProtocolKind(name="list", keys=KEYS, parse=parse, points=points, summary=parameters_summary,
                             trust={"runs": "value"}, field=field))
