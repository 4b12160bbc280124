"""Search axes: one perturbation argument as a variable, and boxes of them.

An :class:`Axis` is a spec entry with one argument left free: ``ImuBias.magnitude`` with
``sensor: accel``. A :class:`Dimension` is an axis with bounds (and a grid resolution),
the unit of :func:`~vio_gym.search.find_failure` and :func:`~vio_gym.search.worst_case`.

Text form (command line, :func:`parse_dimension`)::

    [label=]Name.argument:low:high[:resolution][,key=value,...]
    b_a=ImuBias.magnitude:0:0.5:0.001,sensor=accel
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from vio_gym.errors import PerturbationError
from vio_gym.search.trials import identity_of

LEVEL = "$level"


@dataclass(frozen=True)
class Axis:
    """Perturbation ``name`` with its argument ``argument`` free, the others ``fixed``.

    Args:
        name: perturbation name (``ExtrinsicRotationError``).
        argument: the free argument (``angle``), in the wrapper's unit.
        fixed: the other arguments.
        label: short name in results (default ``Name.argument``).
    """

    name: str
    argument: str
    fixed: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""

    def __post_init__(self) -> None:
        from vio_gym.wrappers.spec import PERTURBATIONS, _suggest, arguments_of

        if self.name not in PERTURBATIONS:
            raise PerturbationError(
                f"unknown perturbation {self.name!r}{_suggest(self.name, list(PERTURBATIONS))}", field="axis"
            )
        allowed = arguments_of(self.name)
        for arg in (self.argument, *self.fixed):
            if arg not in allowed:
                raise PerturbationError(
                    f"{self.name} has no argument {arg!r}{_suggest(arg, allowed)}; it takes {allowed}",
                    field=f"axis {self.name}.{arg}",
                )
        object.__setattr__(self, "fixed", dict(self.fixed))
        if not self.label:
            object.__setattr__(self, "label", f"{self.name}.{self.argument}")

    @property
    def identity(self) -> float:
        """The level that perturbs nothing (1 for a scale, else 0)."""
        return identity_of(self.name, self.argument)

    def entry(self, level: float) -> dict[str, Any]:
        """The spec entry at ``level``."""
        return {"name": self.name, **self.fixed, self.argument: float(level)}

    @classmethod
    def parse(cls, spec: Any, label: str = "") -> Axis:
        """An axis from ``"Name.argument"``, an Axis, or a template entry
        ``{"name": ..., arg: "$level", ...}``."""
        if isinstance(spec, Axis):
            return spec
        if isinstance(spec, str):
            name, sep, arg = spec.partition(".")
            if not sep:
                from vio_gym.wrappers.spec import LEVEL_ARGUMENT

                arg = LEVEL_ARGUMENT.get(name, "")
            return cls(name, arg, {}, label)
        if isinstance(spec, Mapping) and "name" in spec:
            free = [k for k, v in spec.items() if v == LEVEL]
            if len(free) != 1:
                raise PerturbationError(f"a template entry needs exactly one {LEVEL!r} argument, got {dict(spec)}",
                                        field="axis")
            fixed = {k: v for k, v in spec.items() if k not in ("name", free[0])}
            return cls(str(spec["name"]), free[0], fixed, label)
        raise PerturbationError(f"an axis is 'Name.argument' or a template entry, got {spec!r}", field="axis")


@dataclass(frozen=True)
class Dimension:
    """An axis bounded to ``[low, high]`` (which must contain its identity), on a grid
    of ``resolution`` (default 1/1000 of the interval)."""

    axis: Axis
    low: float
    high: float
    resolution: float | None = None

    def __post_init__(self) -> None:
        from vio_gym.errors import check_number

        low = check_number(self.low, f"dimension {self.label} low", error=PerturbationError)
        high = check_number(self.high, f"dimension {self.label} high", error=PerturbationError)
        if self.resolution is not None:
            check_number(self.resolution, f"dimension {self.label} resolution", error=PerturbationError,
                         low=0.0, low_open=True)
        if not low < high:
            raise PerturbationError(f"bounds [{low:g}, {high:g}] are empty: low must be < high",
                                    field=f"dimension {self.label}")
        if not low <= self.axis.identity <= high:
            raise PerturbationError(
                f"bounds [{low:g}, {high:g}] must contain the identity {self.axis.identity:g}",
                field=f"dimension {self.label}",
            )
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        if self.resolution is None:
            object.__setattr__(self, "resolution", max(high - low, 1e-12) / 1000.0)

    @property
    def label(self) -> str:
        return self.axis.label

    @property
    def identity(self) -> float:
        return self.axis.identity

    def snap(self, value: float) -> float:
        """``value`` clipped to the bounds and rounded to the grid around the identity."""
        k = round((min(max(float(value), self.low), self.high) - self.identity) / self.resolution)
        v = self.identity + k * self.resolution
        return round(min(max(v, self.low), self.high), 12) + 0.0

    def strategy(self):
        """A hypothesis strategy of this dimension's level (identity simplest)."""
        from vio_gym.testing.strategies import level

        return level(self.low, self.high, identity=self.identity, resolution=self.resolution)


def dimension(spec: Any, low: float, high: float, resolution: float | None = None, /, *, label: str = "",
              **fixed: Any) -> Dimension:
    """A :class:`Dimension` of ``spec`` (``"Name.argument"``, template, or Axis) with ``fixed``
    arguments (``axis="seed"`` is the perturbation's own ``axis`` argument)."""
    ax = Axis.parse(spec, label)
    if fixed:
        ax = Axis(ax.name, ax.argument, {**ax.fixed, **fixed}, ax.label)
    return Dimension(ax, low, high, resolution)


def parse_dimension(text: str) -> Dimension:
    """A dimension from its text form (see the module docstring)."""
    head, *rest = [p.strip() for p in text.split(",")]
    label, sep, body = head.partition("=")
    if not sep:
        label, body = "", head
    parts = body.split(":")
    if len(parts) not in (3, 4):
        raise PerturbationError(
            f"expected [label=]Name.argument:low:high[:resolution][,key=value...], got {text!r}", field="--dim"
        )
    try:
        numbers = [float(p) for p in parts[1:]]
    except ValueError:
        raise PerturbationError(f"bounds must be numbers, got {text!r}", field="--dim") from None
    from vio_gym.yaml_input import parse_key_values

    for item in rest:
        if "=" not in item:
            raise PerturbationError(f"expected key=value, got {item!r} in {text!r}", field="--dim")
    fixed = parse_key_values(rest, field="--dim", error=PerturbationError)
    from vio_gym.sweep.scenario import is_safe_name

    if label.strip() and not is_safe_name(label.strip()):  # it names the parameter in results and reports
        raise PerturbationError(f"a label is a letter or digit, then letters, digits, '.', '_' or '-', "
                                f"got {label.strip()!r}", field="--dim")
    return dimension(parts[0], numbers[0], numbers[1], numbers[2] if len(numbers) == 3 else None,
                     label=label.strip(), **fixed)


def as_dimensions(space: Any) -> list[Dimension]:
    """Dimensions from a list of Dimensions / text forms, or ``{label: (axis, low, high[, res])}``."""
    if isinstance(space, Mapping):
        out = []
        for label, v in space.items():
            if isinstance(v, Dimension):
                out.append(v)
            else:
                axis, *bounds = v
                out.append(dimension(axis, *bounds, label=str(label)))
        return out
    return [d if isinstance(d, Dimension) else parse_dimension(d) for d in space]


def stack_of(dims: list[Dimension], values: Any) -> tuple[dict[str, Any], ...]:
    """The perturbation stack of ``values`` on ``dims`` (identity levels left out),
    ``TimeOffset`` innermost (it re-reads the IMU and must sit below other IMU wrappers)."""
    entries = [d.axis.entry(v) for d, v in zip(dims, values) if v != d.identity]
    return tuple(sorted(entries, key=lambda e: 0 if e["name"] == "TimeOffset" else 1))
