"""Perturbation specs: build a wrapper stack from data, read the data back from a stack.

A spec is a list of entries, applied in order (the first entry wraps the environment
first, innermost). An entry is ``{"name": "Occlusion", "rate": 0.3, ...}``, the one-key
form ``{"Occlusion": {"rate": 0.3}}``, or a bare name for the defaults. A mapping
``{"ImuBias": {...}, "Occlusion": {...}}`` is one entry per key, and a YAML path holds
either form (or a mapping with key ``perturbations``).

Units: every argument has one canonical unit (the wrapper's: degrees, centimetres,
pixels, seconds, fractions). A spec may write a value in another unit, as a string
(``"5 mm"``, ``"30 %"``) or with the entry's ``unit`` key, which applies to the entry's
level argument (``{"name": "ExtrinsicRotationError", "angle": 0.01, "unit": "rad"}``).
An entry may state its ``target`` (``measurement``/``belief``); it must match.

Schedules: an entry's keys ``at``, ``for``, ``ramp``, ``steps``, ``pulses`` and
``profile`` (or a ``schedule`` mapping of them) say when it acts
(:mod:`vio_gym.wrappers.schedule`): ``{"name": "ExtrinsicRotationError", "angle": 1.5,
"at": "10 s"}``, ``{"name": "Occlusion", "rate": "60 %", "at": "8 s", "for": "3 s"}``,
``{"name": "ImuBias", "sensor": "accel", "x": 0.4, "ramp": ["5 s", "20 s"]}``. Without
them the entry is constant, as before.

Any problem, an unknown perturbation or argument (with the closest name suggested), a
unit that does not fit, a level out of range, is one :class:`PerturbationError` that
names the entry (``[index] Name.argument``) and the file.
"""

from __future__ import annotations

import difflib
import inspect
import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation, localcontext
from os import PathLike
from pathlib import Path
from typing import Any

import gymnasium as gym

from vio_gym.errors import PerturbationError
from vio_gym.wrappers.base import BELIEF, MEASUREMENT, PerturbationWrapper, stack_of
from vio_gym.wrappers.calibration import (
    DistortionError,
    ExtrinsicRotationError,
    ExtrinsicTranslationError,
    FocalLengthError,
    PrincipalPointError,
)
from vio_gym.wrappers.image import FrameDrop, ImageNoise, MotionBlur, Photometric
from vio_gym.wrappers.imu import ImuBias, ImuGap, ImuNoise, TimeOffset
from vio_gym.wrappers.occlusion import Occlusion
from vio_gym.wrappers.schedule import SCHEDULE_KEYS, Schedule

#: Every perturbation, by the name a spec uses.
PERTURBATIONS: dict[str, type[PerturbationWrapper]] = {
    cls.__name__: cls
    for cls in (
        ImuBias, ImuNoise, ExtrinsicRotationError, ExtrinsicTranslationError, FocalLengthError,
        PrincipalPointError, DistortionError, Occlusion, TimeOffset, Photometric, ImageNoise,
        MotionBlur, FrameDrop, ImuGap,
    )
}

# Factors to the canonical unit: a Decimal where the factor is an exact decimal (so
# "70 %" is exactly the float 0.7, as ``rate: 0.7`` is), a float where it is irrational.
_D = Decimal
_ANGLE = {"deg": _D(1), "degree": _D(1), "degrees": _D(1), "rad": 180.0 / math.pi, "mrad": 0.18 / math.pi}
_CM = {"cm": _D(1), "m": _D(100), "mm": _D("0.1")}
_PX = {"px": _D(1), "pixel": _D(1), "pixels": _D(1)}
_SECONDS = {"s": _D(1), "ms": _D("0.001"), "us": _D("0.000001")}
_FRACTION = {"fraction": _D(1), "%": _D("0.01"), "percent": _D("0.01")}
_GREY = {"DN": _D(1), "grey": _D(1), "gray": _D(1)}
_METRES = {"m": _D(1), "cm": _D("0.01"), "mm": _D("0.001")}
_ACCEL = {"m/s^2": _D(1), "m/s2": _D(1)}
_GYRO = {"rad/s": _D(1), "deg/s": math.pi / 180.0}
_ACCEL_DENSITY = {"m/s^2/sqrt(Hz)": _D(1), "m/s^2/rtHz": _D(1)}
_GYRO_DENSITY = {"rad/s/sqrt(Hz)": _D(1), "rad/s/rtHz": _D(1), "deg/s/sqrt(Hz)": math.pi / 180.0}
_ACCEL_WALK = {"m/s^3/sqrt(Hz)": _D(1)}
_GYRO_WALK = {"rad/s^2/sqrt(Hz)": _D(1)}

# argument -> accepted units (factor to the canonical unit); by sensor where it matters
_UNITS: dict[str, dict[str, Any]] = {
    "ImuBias": {"magnitude": {"accel": _ACCEL, "gyro": _GYRO}, "nominal": {"accel": _ACCEL, "gyro": _GYRO}},
    "ImuNoise": {
        "nominal": {"accel": _ACCEL_DENSITY, "gyro": _GYRO_DENSITY},
        "added_density": {"accel": _ACCEL_DENSITY, "gyro": _GYRO_DENSITY},
        "random_walk": {"accel": _ACCEL_WALK, "gyro": _GYRO_WALK},
    },
    "ExtrinsicRotationError": {"angle": _ANGLE},
    "ExtrinsicTranslationError": {"offset": _CM},
    "PrincipalPointError": {"offset": _PX},
    "Occlusion": {"rate": _FRACTION, "depth": _METRES, "speed": _PX},
    "TimeOffset": {"offset": _SECONDS},
    "ImuGap": {"duration": _SECONDS, "start": _SECONDS},
    "FrameDrop": {"rate": _FRACTION},
    "Photometric": {"brightness": _GREY},
    "ImageNoise": {"sigma": _GREY},
    "MotionBlur": {"length": _PX, "angle": _ANGLE},
}
#: The argument an entry's ``unit`` key applies to.
LEVEL_ARGUMENT = {
    "ImuBias": "magnitude", "ImuNoise": "added_density", "ExtrinsicRotationError": "angle",
    "ExtrinsicTranslationError": "offset", "PrincipalPointError": "offset", "Occlusion": "rate",
    "TimeOffset": "offset", "ImuGap": "duration", "FrameDrop": "rate", "ImageNoise": "sigma",
    "MotionBlur": "length", "FocalLengthError": "scale", "DistortionError": "scale",
    "Photometric": "brightness",
}
_DIMENSIONLESS = ("", "1", "x", "factor", "scale")
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S.*?)?\s*$")


def arguments_of(name: str) -> list[str]:
    """Constructor arguments of perturbation ``name`` (without ``env``)."""
    params = inspect.signature(PERTURBATIONS[name].__init__).parameters
    return [p for p in params if p not in ("self", "env")]


def _suggest(word: Any, choices: list[str]) -> str:
    word = str(word)
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.5)
    if not close:
        lowered = {c.lower(): c for c in choices}
        close = difflib.get_close_matches(word.lower(), list(lowered), n=1, cutoff=0.5)
        close = [lowered[c] for c in close]
    return f" (did you mean {close[0]!r}?)" if close else ""


def _units_for(name: str, arg: str, kwargs: Mapping[str, Any], where: str) -> dict[str, Any] | None:
    table = _UNITS.get(name, {}).get(arg)
    if table is None:
        return None
    if "accel" in table or "gyro" in table:
        sensor = kwargs.get("sensor", "accel")
        if not isinstance(sensor, str) or sensor not in table:
            # the unit depends on the sensor: a bad sensor is reported as such
            raise PerturbationError(f"expected one of {sorted(table)}, got {sensor!r}",
                                    field=f"{where.rsplit('.', 1)[0]}.sensor")
        return table[sensor]
    return table


def _scaled(value: Decimal | float | int, factor: Decimal | float) -> float:
    """``value * factor`` as a float; exact-decimal factors multiply in decimal, so the
    result is the float nearest the decimal product ("70 %" -> 0.7, "5 mm" -> 0.5 cm)."""
    if isinstance(factor, Decimal):
        d = value if isinstance(value, Decimal) else Decimal(repr(float(value)))
        with localcontext() as ctx:
            ctx.prec = 60
            return float(d * factor)
    return float(value) * factor


def _convert(name: str, arg: str, value: Any, unit: str | None, kwargs: Mapping[str, Any], where: str) -> Any:
    """``value`` in the argument's canonical unit (strings like ``"5 mm"`` parsed exactly)."""
    if isinstance(value, str) and unit is None:
        m = _QUANTITY.match(value)
        if m is None:
            return value  # a word (axis "seed", style "black"): the wrapper validates it
        try:
            number = Decimal(m.group(1))
        except InvalidOperation:  # pragma: no cover - the pattern admits decimal numbers only
            raise PerturbationError(f"expected a number, got {value!r}", field=where) from None
        unit = m.group(2)
        if unit is None:
            return float(number)
        value = number
    if unit is None:
        return value
    units = _units_for(name, arg, kwargs, where)
    if units is None:
        if unit in _DIMENSIONLESS:
            return float(value) if isinstance(value, Decimal) else value
        raise PerturbationError(f"is dimensionless, got unit {unit!r}", field=where)
    if unit not in units:
        raise PerturbationError(
            f"wrong unit {unit!r}; expected one of {sorted(units)}{_suggest(unit, list(units))}",
            field=where,
        )
    if isinstance(value, bool) or not isinstance(value, (int, float, Decimal)):
        raise PerturbationError(f"expected a number, got {value!r}", field=where)
    try:
        return _scaled(value, units[unit])
    except OverflowError:  # an int beyond float range
        raise PerturbationError(f"must be finite, got {value!r}", field=where) from None


#: The identity of each level argument (a scale's is 1).
IDENTITY = {"FocalLengthError": 1.0, "DistortionError": 1.0}


def _knot_fraction(name: str, level: str | None, kwargs: Mapping[str, Any], text: str, where: str) -> float:
    """A profile knot written as a level (``"0.75 deg"``) as a fraction of the entry's level."""
    if level is None or kwargs.get(level) is None:
        raise PerturbationError(f"a knot written as a level needs the entry's {level or 'level'!r}",
                                field=where)
    value = _convert(name, level, text, None, kwargs, where)
    if not isinstance(value, float):
        raise PerturbationError(f"expected a fraction or a level with its unit, got {text!r}", field=where)
    identity = IDENTITY.get(name, 0.0)
    full = float(kwargs[level]) - identity
    if full == 0.0:
        raise PerturbationError(f"the entry's {level} is the identity: no level to take a fraction of",
                                field=where)
    return (value - identity) / full


@dataclass(frozen=True)
class Entry:
    """One validated spec entry: a perturbation name and its canonical arguments."""

    name: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    line: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.kwargs}


def parse_entry(raw: Any, index: int, *, file: str | None = None, line: int | None = None) -> Entry:
    """Validate one entry's name, arguments, units and target (not yet its ranges)."""
    tag = f"[{index}]"

    def fail(message: str, where: str) -> PerturbationError:
        return PerturbationError(message, file=file, field=where, line=line)

    if isinstance(raw, str):
        name, args = raw, {}
    elif isinstance(raw, Mapping) and "name" in raw:
        args = dict(raw)
        name = args.pop("name")
    elif isinstance(raw, Mapping) and len(raw) == 1:
        name, args = next(iter(raw.items()))
        args = {} if args is None else args
        if not isinstance(args, Mapping):
            raise fail(f"arguments must be a mapping, got {args!r}", f"{tag} {name}")
        args = dict(args)
    else:
        raise fail(
            "an entry is a perturbation name, {name: ..., args} or {Name: {args}}, "
            f"got {raw!r}", tag,
        )
    if not isinstance(name, str) or name not in PERTURBATIONS:
        raise fail(
            f"unknown perturbation {name!r}{_suggest(str(name), list(PERTURBATIONS))}", f"{tag} name"
        )
    cls = PERTURBATIONS[name]
    allowed = arguments_of(name)
    unit = args.pop("unit", None)
    if unit is not None and not isinstance(unit, str):
        raise fail(f"a unit is a name such as 'deg', 'cm' or '%', got {unit!r}", f"{tag} {name}.unit")
    if "target" in args and "target" not in allowed:
        target = args.pop("target")
        if target != cls.target:
            raise fail(
                f"{name} changes the {cls.target}, not the {target!r} "
                f"(targets: {MEASUREMENT}, {BELIEF})",
                f"{tag} {name}.target",
            )
    timing = {k: args.pop(k) for k in SCHEDULE_KEYS if k in args}
    if timing and "schedule" in args:
        raise fail(f"give the schedule once: 'schedule' or {sorted(timing)[0]!r}", f"{tag} {name}.schedule")
    if "schedule" in args:
        timing = args.pop("schedule")
        if timing is not None and not isinstance(timing, Mapping):
            raise fail(f"a schedule is a mapping of {list(SCHEDULE_KEYS)}, got {timing!r}",
                       f"{tag} {name}.schedule")
        timing = dict(timing or {})
    unknown = [a for a in args if a not in allowed]
    if unknown:
        raise fail(
            f"unknown argument {unknown[0]!r}{_suggest(unknown[0], allowed)}; "
            f"{name} takes {allowed}", f"{tag} {name}.{unknown[0]}",
        )
    out = {}
    level = LEVEL_ARGUMENT.get(name)
    if unit is not None and level not in args:
        raise fail(f"'unit' applies to {level!r}, which the entry does not set", f"{tag} {name}.unit")
    for arg, value in args.items():
        try:
            out[arg] = _convert(name, arg, value, unit if arg == level else None, args, f"{tag} {name}.{arg}")
        except PerturbationError as exc:
            raise fail(exc.message, exc.field) from None
    if timing:
        def to_fraction(text: str, where: str) -> float:
            return _knot_fraction(name, level, out, text, f"{tag} {name}.{where}")

        try:
            schedule = Schedule.from_spec(timing, to_fraction=to_fraction)
        except PerturbationError as exc:
            where = exc.field if (exc.field or "").startswith("[") else f"{tag} {name}.{exc.field}"
            raise fail(exc.message, where) from None
        out["schedule"] = schedule.to_dict()
    from vio_gym.trust import check_perturbation

    check_perturbation(name, out, file=file, field=f"{tag} {name}")  # an undeclared path or module: refused
    return Entry(name, out, line)


def _load(spec: Any) -> tuple[list[Any], str | None, list[int | None]]:
    file = None
    lines: list[int | None] = []
    if isinstance(spec, (str, PathLike)):
        from vio_gym.yaml_input import compose_yaml, load_yaml

        file = str(spec)
        try:
            text = Path(spec).read_text(encoding="utf-8")
        except (OSError, ValueError) as exc:  # ValueError: a NUL in the path, bad encoding
            reason = getattr(exc, "strerror", None) or str(exc)
            raise PerturbationError(f"cannot read spec ({reason})", file=file) from None
        # strict: a key written twice or nesting deeper than 32 is an error naming the line
        spec = load_yaml(text, error=PerturbationError, file=file, strict=True)
        node = compose_yaml(text, error=PerturbationError, file=file)
        if isinstance(spec, Mapping) and "perturbations" in spec:
            spec = spec["perturbations"]
            node = next((v for k, v in node.value if k.value == "perturbations"), None)
        if node is not None and isinstance(node.value, list):
            lines = [(item[0] if isinstance(item, tuple) else item).start_mark.line + 1 for item in node.value]
    if spec is None:
        entries: list[Any] = []
    elif isinstance(spec, Mapping):
        entries = [spec] if "name" in spec else [{k: v} for k, v in spec.items()]
    elif isinstance(spec, (list, tuple)):
        entries = list(spec)
    else:
        raise PerturbationError(f"a spec is a list, a mapping or a YAML path, got {type(spec).__name__}", file=file)
    lines = lines if len(lines) == len(entries) else [None] * len(entries)
    return entries, file, lines


def parse_spec(spec: Any) -> list[Entry]:
    """Validated entries of a spec (list, mapping or YAML path); nothing is built."""
    entries, file, lines = _load(spec)
    return [parse_entry(raw, i, file=file, line=ln) for i, (raw, ln) in enumerate(zip(entries, lines))]


def perturb(env: gym.Env, spec: Any) -> gym.Env:
    """Wrap ``env`` in the perturbations of ``spec`` (list, mapping or YAML path), in order.

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = perturb(tiny_env(), [{"name": "ImuBias", "sensor": "gyro", "x": 0.4},
        ...                            {"Occlusion": {"rate": "30 %", "dynamics": 2}}])
        >>> [e["name"] for e in perturbation_spec(env)]
        ['ImuBias', 'Occlusion']
    """
    entries, file, lines = _load(spec)
    parsed = [parse_entry(raw, i, file=file, line=ln) for i, (raw, ln) in enumerate(zip(entries, lines))]
    for i, entry in enumerate(parsed):
        try:
            env = PERTURBATIONS[entry.name](env, **entry.kwargs)
        except PerturbationError as exc:
            arg = exc.field if exc.field and exc.field not in PERTURBATIONS else None
            where = f"[{i}] {entry.name}" + (f".{arg.split('.')[-1]}" if arg else "")
            raise PerturbationError(exc.message, file=file, field=where, line=entry.line) from None
    return env


def perturbation_spec(env: gym.Env) -> list[dict[str, Any]]:
    """The spec of ``env``'s perturbations, innermost first: ``perturb(base, spec)`` rebuilds it."""
    out = []
    for w in reversed(stack_of(env)):
        if isinstance(w, PerturbationWrapper):
            kwargs = {k: v for k, v in w._saved_kwargs.items() if k not in ("env", "schedule")}
            out.append({"name": type(w).__name__, **kwargs, **w.schedule.to_dict()})
    return out


# -- level tables (scenarios/levels/*.yaml) ----------------------------------------


@dataclass(frozen=True)
class LevelTable:
    """One parameter's levels: a perturbation, fixed arguments and level axes.

    ``axes`` maps an argument to its levels in the canonical unit; several axes form a
    grid (occlusion rate x dynamics).
    """

    parameter: str
    perturbation: str
    fixed: dict[str, Any]
    axes: dict[str, tuple[float, ...]]

    def entries(self) -> list[dict[str, Any]]:
        """One spec entry per level (grid point), in table order."""
        names = list(self.axes)
        return [
            {"name": self.perturbation, **self.fixed, **dict(zip(names, values))}
            for values in itertools.product(*(self.axes[n] for n in names))
        ]


def load_levels(path: str | PathLike[str]) -> tuple[dict[str, LevelTable], tuple[int, ...]]:
    """Read a level-table file (e.g. ``scenarios/levels/paper.yaml``): ``(tables, seeds)``.

    Every level is parsed as a spec entry (names, arguments, units), so a bad table fails
    here; ranges are checked when the wrappers are built.
    """
    from vio_gym.yaml_input import load_yaml

    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise PerturbationError(f"cannot read level tables ({exc.strerror})", file=file) from None
    doc = load_yaml(text, error=PerturbationError, file=file, strict=True)
    if not isinstance(doc, Mapping) or not isinstance(doc.get("tables"), Mapping):
        raise PerturbationError("expected a mapping with key 'tables'", file=file, field="tables")
    seeds = doc.get("seeds", [0])
    if not isinstance(seeds, list) or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**63
                                              for x in seeds):
        raise PerturbationError(f"seeds must be a list of integers, got {seeds!r}", file=file, field="seeds")
    seeds = tuple(seeds)
    tables = {}
    for key, t in doc["tables"].items():
        where = f"tables.{key}"
        if not isinstance(t, Mapping) or "perturbation" not in t or not isinstance(t.get("levels"), Mapping):
            raise PerturbationError("needs 'perturbation' and a 'levels' mapping", file=file, field=where)
        if not isinstance(t["perturbation"], str):
            raise PerturbationError(f"must name a wrapper, got {t['perturbation']!r}", file=file,
                                    field=f"{where}.perturbation")
        fixed = {} if t.get("fixed") is None else t["fixed"]
        if not isinstance(fixed, Mapping):
            raise PerturbationError(f"fixed must be a mapping, got {fixed!r}", file=file, field=f"{where}.fixed")
        fixed = dict(fixed)
        axes = {}
        for arg, spec in t["levels"].items():
            unit, values = (spec.get("unit"), spec.get("values")) if isinstance(spec, Mapping) else (None, spec)
            if not isinstance(values, list) or not values:
                raise PerturbationError("levels must be a non-empty list", file=file, field=f"{where}.levels.{arg}")
            converted = []
            for v in values:
                entry = {"name": t["perturbation"], **fixed, arg: v}
                if unit is not None:
                    entry["unit"] = unit if arg == LEVEL_ARGUMENT.get(t["perturbation"]) else None
                    entry = {k: val for k, val in entry.items() if val is not None}
                    if "unit" not in entry:
                        entry[arg] = f"{v} {unit}"
                try:
                    converted.append(parse_entry(entry, 0, file=file).kwargs[arg])
                except PerturbationError as exc:
                    raise PerturbationError(exc.message, file=file, field=f"{where}: {exc.field}") from None
            axes[arg] = tuple(converted)
        table = LevelTable(str(key), t["perturbation"], fixed, axes)
        tables[str(key)] = table
    return tables, seeds
