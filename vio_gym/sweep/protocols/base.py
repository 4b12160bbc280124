"""A protocol kind: the keys it takes, how it parses them, the points it expands to.

The scenario parser (:mod:`vio_gym.sweep.scenario`) looks a protocol's ``kind`` up in
:data:`KINDS`; the kind's module validates its own keys and turns the protocol into
points (tags and a perturbation stack each); the parser crosses the points with the
sequences, estimators and seeds. A new kind is one module that calls :func:`register`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

#: A protocol point: the run's tags (``parameter``/``level``, or ``axes``) and its
#: perturbation stack.
Point = tuple[dict[str, Any], tuple[Mapping[str, Any], ...]]
#: Keys every kind takes besides its own: ``kind`` and the protocol's ``seeds`` (a list or a
#: count, as the scenario's; they replace the scenario's seeds for this protocol's runs).
COMMON_KEYS: dict[str, bool] = {"kind": True, "seeds": False}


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
    """One protocol of a scenario, of a registered kind (:data:`KINDS`): ``oat``
    (parameters one at a time), ``grid`` (cartesian axes), ``list``, or a global design:
    ``morris`` or ``sobol`` (its :class:`~vio_gym.sweep.protocols.design.Design`).

    ``seeds`` are the protocol's own seeds (empty: the scenario's)."""

    name: str
    kind: str
    parameters: tuple[Parameter, ...] = ()
    axes: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    perturbation: tuple[Mapping[str, Any], ...] = ()
    runs: tuple[tuple[str, tuple[Mapping[str, Any], ...]], ...] = ()
    design: Any = None
    seeds: tuple[int, ...] = ()

    @property
    def is_global(self) -> bool:
        return kind_of(self.kind).is_global

    def points(self) -> Iterator[Point]:
        """(tags, perturbation stack) for every point of the protocol (a global design:
        one per design row, in row order, tagged with the point as ``axes``)."""
        return kind_of(self.kind).points(self)


@dataclass(frozen=True)
class ProtocolKind:
    """A protocol kind, as a module registers it.

    Attributes:
        name: the ``kind:`` a scenario writes.
        keys: the kind's own keys, each with True if required (besides :data:`COMMON_KEYS`).
        parse: ``parse(checker, name, entry, key, tables) -> Protocol``: validate the
            protocol's mapping ``entry`` (its keys already checked against ``keys``) at
            ``key`` (``protocols.NAME``) with the scenario's level ``tables``.
        points: ``points(protocol)``: the protocol's points, in a stable order.
        summary: ``summary(protocol, design_runs)``: the kind's part of the protocol's
            entry in the scenario summary (``parameters``, ``axes``, ``design``).
        trust: ``{key: kind}`` of :mod:`vio_gym.trust` for every key in ``keys``
            (``value``: it names no code and no file).
        is_global: a global design (:mod:`vio_gym.sensitivity`): planned after the other
            kinds, and a point whose run another protocol plans is that run.
        probes: ``probes(protocol)``: points never run that validation builds first (a
            global design's parameters alone at the ends of their ranges), or None.
        subset: ``subset(protocol, fraction)``: the protocol cut to about ``fraction``
            of its points, or None (the run filter then thins its runs).
        field: ``field(where, tags) -> (key, detail)``: the key of the scenario file a
            run of the protocol at ``where`` (``protocols.NAME``) comes from, for
            validation's messages, or None (from the tags: ``parameters.P`` and the level,
            or the point of ``axes``).
    """

    name: str
    keys: Mapping[str, bool]
    parse: Callable[..., Protocol]
    points: Callable[[Protocol], Iterator[Point]]
    summary: Callable[[Protocol, Mapping[str, Any]], dict[str, Any]]
    trust: Mapping[str, str] = field(default_factory=dict)
    is_global: bool = False
    probes: Callable[[Protocol], Iterator[Point]] | None = None
    subset: Callable[[Protocol, float], Protocol] | None = None
    field: Callable[[str, Mapping[str, Any]], tuple[str, str]] | None = None

    def all_keys(self) -> dict[str, bool]:
        """Every key a protocol of this kind may have, with True if required."""
        return {**COMMON_KEYS, **self.keys}


#: The registered protocol kinds, by name, in registration order.
KINDS: dict[str, ProtocolKind] = {}


def register(kind: ProtocolKind) -> ProtocolKind:
    """Add ``kind`` to :data:`KINDS` (a name registered twice raises ValueError)."""
    if kind.name in KINDS:
        raise ValueError(f"protocol kind {kind.name!r} is registered twice")
    missing = set(kind.keys) - set(kind.trust)
    if missing:
        raise ValueError(f"protocol kind {kind.name!r} declares no trust kind for {', '.join(sorted(missing))}")
    KINDS[kind.name] = kind
    return kind


#: The entry-point group of protocol kinds other installed packages provide:
#: ``NAME = "package.module:KIND"``, KIND a :class:`ProtocolKind` named NAME (installed
#: code, like an estimator's entry point: a scenario names the kind, never the module).
GROUP = "vio_gym.protocols"


def kind_of(name: str) -> ProtocolKind:
    """The kind ``name``: registered, or loaded from an installed package's entry point
    (KeyError if none)."""
    found = find_kind(name)
    if found is None:
        raise KeyError(name)
    return found


def find_kind(name: str) -> ProtocolKind | None:
    """The kind ``name`` (registered, else from the entry point of that name, which is
    then registered), or None."""
    if name in KINDS:
        return KINDS[name]
    for ep in _entry_points():
        if ep.name == name:
            kind = ep.load()
            if not isinstance(kind, ProtocolKind) or kind.name != name:
                raise TypeError(f"entry point {ep.value!r} of {GROUP} is no ProtocolKind named {name!r}")
            return KINDS.get(name) or register(kind)
    return None


def kind_names() -> list[str]:
    """Every kind a scenario may name: the registered ones, then the installed ones'."""
    return list(dict.fromkeys([*KINDS, *(ep.name for ep in _entry_points())]))


def _entry_points() -> list[Any]:
    from importlib import metadata

    return list(metadata.entry_points(group=GROUP))


def parameters_summary(proto: Protocol, designs: Mapping[str, Any]) -> dict[str, Any]:
    """The summary of a kind without a design: its parameters and axes."""
    return {
        "parameters": [
            {"name": par.name, "levels": list(par.levels), "nominal": par.nominal, "unit": par.unit,
             "label": par.label}
            for par in proto.parameters
        ],
        "axes": [[a, list(v)] for a, v in proto.axes],
    }

