"""Schedules: when a perturbation acts, and how strongly, over a run.

Every perturbation wrapper may carry a :class:`Schedule`; without one it is constant, as
before, and its output is byte for byte what it was. A schedule is a *factor* ``f(t)``,
the fraction of the wrapper's full level applied at time ``t``; the level applied is
``identity + (level - identity) * f(t)`` (identity 0, or 1 for a scale). Time is seconds
since the mission's first camera frame (``env.unwrapped.frame_times[0]``); times before
it count as 0, and two times within :data:`EPSILON` (1 ns) count as equal, so an onset
at 10 s falls on the frame stamped 10 s however its float rounds.

Forms (the keys of a spec entry; times are seconds or strings such as ``"500 ms"``):

- ``at: T``: a *step* to the full level at ``T`` (lasts to the end of the run);
- ``at: T, for: D``: a *window*, full level from ``T`` to ``T + D``;
- ``ramp: [T0, T1]``: a *ramp* rising linearly from 0 at ``T0`` to 1 at ``T1``, then held;
  ``ramp: {start: T0, end: T1, from: 1, to: 0}`` ramps down (any ``from``/``to`` in [0, 1]);
- ``at: T, pulses: {period: P, width: W, count: N}``: *pulses*, ``N`` windows of ``W``
  every ``P`` from ``T``;
- ``profile: [[T, f], ...]``: a piecewise-linear *profile* through the knots (0 before
  the first, the last value after the last), ``profile: {knots: [...], interpolation:
  hold}`` holds each value to the next knot, and ``steps: [[T, f], ...]`` is the same
  staircase. A knot value is a fraction in [0, 1] of the entry's level, or a level in
  the level's unit (``"0.75 deg"``), divided by the entry's level.

Factors stay within [0, 1]: the applied level always lies between the identity and the
entry's level, so it is in the wrapper's range whenever the entry is.

:class:`LiveSchedule` is set from outside (the Adversary's action) for the frames that
follow; its :meth:`LiveSchedule.to_dict` is the staircase it played, so a record of a
live run rebuilds as an ordinary schedule. :func:`events_of` lists the scheduled events
of a stack as :class:`Event` records.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from decimal import Decimal, InvalidOperation
from typing import Any

import numpy as np

from vio_gym.errors import PerturbationError

#: The keys of a spec entry that make its schedule.
SCHEDULE_KEYS = ("at", "for", "ramp", "steps", "pulses", "profile")
#: Kinds of events.
KINDS = ("step", "window", "ramp", "pulses", "profile")
#: Two times closer than this (s) count as equal.
EPSILON = 1e-9
#: The latest time a schedule may name (s): a year.
MAX_TIME = 366 * 86400.0
MAX_PULSES = 100_000
MAX_KNOTS = 10_000
_TIME_UNITS = {"s": Decimal(1), "sec": Decimal(1), "ms": Decimal("0.001"), "us": Decimal("0.000001"),
               "min": Decimal(60)}
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S.*?)?\s*$")
MEASUREMENT_MODEL, WORLD_MODEL = "measurement", "world"


def _fail(message: str, field: str) -> PerturbationError:
    return PerturbationError(message, field=field)


def parse_time(value: Any, field: str) -> float:
    """Seconds from a number or a string with a unit (``"500 ms"``, ``"10 s"``, ``"2 min"``),
    within [0, :data:`MAX_TIME`]; errors name ``field``."""
    if isinstance(value, str):
        m = _QUANTITY.match(value)
        if m is None:
            raise _fail(f"expected a time such as '10 s' or '500 ms', got {value!r}", field)
        unit = m.group(2) or "s"
        if unit not in _TIME_UNITS:
            raise _fail(f"wrong unit {unit!r}; expected one of {sorted(_TIME_UNITS)}", field)
        try:
            v = float(Decimal(m.group(1)) * _TIME_UNITS[unit])
        except (InvalidOperation, OverflowError):  # pragma: no cover - the pattern admits numbers only
            raise _fail(f"expected a time, got {value!r}", field) from None
    elif isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _fail(f"expected a time such as '10 s' or '500 ms', got {value!r}", field)
    else:
        try:
            v = float(value)
        except OverflowError:
            raise _fail(f"must be finite, got {value!r}", field) from None
    if not math.isfinite(v) or not 0.0 <= v <= MAX_TIME:
        raise _fail(f"must be a time within [0, {MAX_TIME:g}] s, got {value!r}", field)
    return v


def _fraction(value: Any, field: str, to_fraction: Callable[[str, str], float] | None) -> float:
    if isinstance(value, str) and to_fraction is not None:
        value = to_fraction(value, field)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _fail(f"expected a fraction in [0, 1] of the level (or a level with its unit), got {value!r}",
                    field)
    v = float(value)
    if not math.isfinite(v) or not 0.0 <= v <= 1.0 + 1e-12:
        raise _fail(f"a fraction of the level must lie in [0, 1], got {value!r}", field)
    return min(v, 1.0)


def _count(value: Any, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= int(value) <= MAX_PULSES:
        raise _fail(f"expected a whole number of pulses in [1, {MAX_PULSES}], got {value!r}", field)
    return int(value)


@dataclass(frozen=True)
class Event:
    """One scheduled event of one wrapper in a stack.

    Attributes:
        wrapper: class name, e.g. ``"ExtrinsicRotationError"``.
        position: the wrapper's place in the stack (``PerturbationWrapper.position``).
        argument: the level argument scheduled, e.g. ``"angle"``.
        level: its full value (canonical unit).
        kind: ``"step"``, ``"window"``, ``"ramp"``, ``"pulses"`` or ``"profile"``.
        start: onset, s since the mission's first camera frame.
        end: s, end of the event (None: it lasts to the end of the run).
        models: ``"measurement"``, or ``"world"`` for a belief wrapper scheduled mid-run
            (the world changed under the fixed belief).
    """

    wrapper: str
    position: int
    argument: str
    level: float
    kind: str
    start: float
    end: float | None
    models: str

    def label(self) -> str:
        """``"ExtrinsicRotationError angle 1.5 deg at 10 s"``."""
        unit = canonical_unit(self.wrapper, self.argument)
        level = f"{self.level:g}" + (f" {unit}" if unit else "")
        if self.end is None:
            when = f"at {self.start:g} s"
        else:
            when = f"at {self.start:g} s for {self.end - self.start:g} s"
        kind = "" if self.kind in ("step", "window") else f" ({self.kind})"
        return f"{self.wrapper} {self.argument} {level} {when}{kind}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Event:
        """The event of :meth:`to_dict` (extra keys, e.g. metrics added to a record, ignored)."""
        if not isinstance(d, Mapping):
            raise _fail(f"an event is a mapping, got {type(d).__name__}", "event")
        names = ("wrapper", "position", "argument", "level", "kind", "start", "end", "models")
        missing = [n for n in names if n not in d]
        if missing:
            raise _fail(f"missing key {missing[0]!r}", f"event.{missing[0]}")
        if d["kind"] not in KINDS:
            raise _fail(f"expected one of {list(KINDS)}, got {d['kind']!r}", "event.kind")
        end = d["end"]
        return cls(str(d["wrapper"]), int(d["position"]), str(d["argument"]), float(d["level"]),
                   str(d["kind"]), float(d["start"]), None if end is None else float(end), str(d["models"]))


def canonical_unit(wrapper: str, argument: str) -> str:
    """The canonical unit's name of ``wrapper``'s ``argument`` (``"deg"``), or ``""``."""
    from vio_gym.wrappers.spec import _UNITS

    table = _UNITS.get(wrapper, {}).get(argument)
    if not table:
        return ""
    if "accel" in table:  # sensor-dependent (ImuBias.magnitude): both canonical names
        table = table["accel"]
    for name, factor in table.items():
        if factor == 1:
            return "" if name == "fraction" else name
    return ""


class Schedule:
    """The factor ``f(t)`` of a wrapper's level over a run (see the module docstring).

    ``Schedule()`` is the constant 1 of an unscheduled wrapper; :meth:`from_spec` parses
    the schedule keys of a spec entry.
    """

    def __init__(self, kind: str | None = None, **params: Any) -> None:
        self.kind = kind  # None: constant
        self.params = params
        if kind == "profile" or kind == "steps":
            knots = params["knots"]
            self._ts = np.array([k[0] for k in knots], dtype=np.float64)
            self._vs = np.array([k[1] for k in knots], dtype=np.float64)

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_spec(cls, spec: Mapping[str, Any] | None,
                  to_fraction: Callable[[str, str], float] | None = None) -> Schedule:
        """The schedule of an entry's keys ``at``/``for``/``ramp``/``steps``/``pulses``/
        ``profile`` (a mapping holding only those; None or ``{}``: constant).

        ``to_fraction(text, field)`` turns a knot value written as a level with a unit
        into a fraction of the entry's level (the spec parser supplies it). Errors name
        the key (``at``, ``pulses.period``...).
        """
        if spec is None:
            return cls()
        if isinstance(spec, Schedule):
            return spec
        if not isinstance(spec, Mapping):
            raise _fail(f"a schedule is a mapping of {list(SCHEDULE_KEYS)}, got {spec!r}", "schedule")
        unknown = [k for k in spec if k not in SCHEDULE_KEYS]
        if unknown:
            raise _fail(f"unknown schedule key {unknown[0]!r}; a schedule takes {list(SCHEDULE_KEYS)}",
                        str(unknown[0]))
        keys = set(spec)
        if not keys:
            return cls()
        shapes = [k for k in ("ramp", "steps", "pulses", "profile") if k in keys]
        if len(shapes) > 1:
            raise _fail(f"one schedule per entry: {shapes[0]!r} and {shapes[1]!r} both given", shapes[1])
        shape = shapes[0] if shapes else None
        if "for" in keys and shape is not None:
            raise _fail(f"'for' makes a window of 'at'; it does not combine with {shape!r}", "for")
        if "at" in keys and shape in ("ramp", "steps", "profile"):
            raise _fail(f"{shape!r} names its own times; drop 'at'", "at")
        at = parse_time(spec["at"], "at") if "at" in keys else 0.0
        if shape is None:
            if "for" in keys:
                dur = parse_time(spec["for"], "for")
                if dur <= 0.0:
                    raise _fail(f"a window lasts more than 0 s, got {spec['for']!r}", "for")
                return cls("window", at=at, duration=dur)
            return cls("step", at=at)
        value = spec[shape]
        if shape == "ramp":
            return cls._ramp(value, to_fraction)
        if shape == "pulses":
            if not isinstance(value, Mapping):
                raise _fail(f"pulses is a mapping {{period, width, count}}, got {value!r}", "pulses")
            bad = [k for k in value if k not in ("period", "width", "count")]
            if bad:
                raise _fail(f"unknown key {bad[0]!r}; pulses take period, width, count", f"pulses.{bad[0]}")
            for k in ("period", "width", "count"):
                if k not in value:
                    raise _fail("pulses need period, width and count", f"pulses.{k}")
            period = parse_time(value["period"], "pulses.period")
            width = parse_time(value["width"], "pulses.width")
            count = _count(value["count"], "pulses.count")
            if not 0.0 < width < period:
                raise _fail(f"a pulse is shorter than its period and longer than 0 s "
                            f"(width {width:g} s, period {period:g} s)", "pulses.width")
            return cls("pulses", at=at, period=period, width=width, count=count)
        # profile / steps
        interpolation = "hold" if shape == "steps" else "linear"
        knots = value
        if shape == "profile" and isinstance(value, Mapping):
            bad = [k for k in value if k not in ("knots", "interpolation")]
            if bad:
                raise _fail(f"unknown key {bad[0]!r}; a profile takes knots, interpolation",
                            f"profile.{bad[0]}")
            knots = value.get("knots")
            interpolation = value.get("interpolation", "linear")
            if interpolation not in ("linear", "hold"):
                raise _fail(f"expected 'linear' or 'hold', got {interpolation!r}", "profile.interpolation")
        where = shape if not isinstance(value, Mapping) else f"{shape}.knots"
        if not isinstance(knots, (list, tuple)) or not knots:
            raise _fail(f"expected a non-empty list of [time, fraction] knots, got {knots!r}", where)
        if len(knots) > MAX_KNOTS:
            raise _fail(f"at most {MAX_KNOTS} knots, got {len(knots)}", where)
        out = []
        for i, k in enumerate(knots):
            if not isinstance(k, (list, tuple)) or len(k) != 2:
                raise _fail(f"a knot is [time, fraction], got {k!r}", f"{where}[{i}]")
            t = parse_time(k[0], f"{where}[{i}]")
            v = _fraction(k[1], f"{where}[{i}]", to_fraction)
            if out and t <= out[-1][0]:
                raise _fail(f"knot times must increase, got {t:g} s after {out[-1][0]:g} s", f"{where}[{i}]")
            out.append((t, v))
        return cls("profile" if shape == "profile" else "steps", knots=tuple(out), interpolation=interpolation)

    @classmethod
    def _ramp(cls, value: Any, to_fraction) -> Schedule:
        lo, hi = 0.0, 1.0
        if isinstance(value, Mapping):
            bad = [k for k in value if k not in ("start", "end", "from", "to")]
            if bad:
                raise _fail(f"unknown key {bad[0]!r}; a ramp takes start, end, from, to", f"ramp.{bad[0]}")
            for k in ("start", "end"):
                if k not in value:
                    raise _fail("a ramp needs start and end", f"ramp.{k}")
            t0 = parse_time(value["start"], "ramp.start")
            t1 = parse_time(value["end"], "ramp.end")
            lo = _fraction(value.get("from", 0.0), "ramp.from", to_fraction)
            hi = _fraction(value.get("to", 1.0), "ramp.to", to_fraction)
        elif isinstance(value, (list, tuple)) and len(value) == 2:
            t0 = parse_time(value[0], "ramp")
            t1 = parse_time(value[1], "ramp")
        else:
            raise _fail(f"a ramp is [start, end] or {{start, end, from, to}}, got {value!r}", "ramp")
        if t1 <= t0:
            raise _fail(f"a ramp ends after it starts, got [{t0:g} s, {t1:g} s]", "ramp")
        if lo == hi:
            raise _fail(f"a ramp changes the level: from and to are both {lo:g}", "ramp")
        return cls("ramp", start=t0, end=t1, lo=lo, hi=hi)

    # -- evaluation ----------------------------------------------------------------------
    @property
    def constant(self) -> bool:
        """True for the constant 1 of an unscheduled wrapper."""
        return self.kind is None

    def factor(self, t: float) -> float:
        """Fraction of the full level applied at time ``t`` (s since the first frame)."""
        return float(self.factors(np.array([float(t)]))[0])

    def factors(self, t: np.ndarray) -> np.ndarray:
        """:meth:`factor` of every time in ``t`` (float array of the same shape)."""
        t = np.maximum(np.asarray(t, dtype=np.float64), 0.0)
        p = self.params
        kind = self.kind
        if kind is None:
            return np.ones_like(t)
        if kind == "step":
            return (t >= p["at"] - EPSILON).astype(np.float64)
        if kind == "window":
            return ((t >= p["at"] - EPSILON) & (t < p["at"] + p["duration"] - EPSILON)).astype(np.float64)
        if kind == "pulses":
            s = t - p["at"] + EPSILON
            k = np.floor(s / p["period"])
            inside = (s >= 0) & (k < p["count"]) & (s - k * p["period"] < p["width"])
            return inside.astype(np.float64)
        if kind == "ramp":
            t0, t1, lo, hi = p["start"], p["end"], p["lo"], p["hi"]
            x = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
            out = lo + (hi - lo) * x
            out[t <= t0 + EPSILON] = lo
            out[t >= t1 - EPSILON] = hi
            return out
        ts, vs = self._ts, self._vs
        idx = np.searchsorted(ts, t + EPSILON, side="right") - 1
        held = np.where(idx >= 0, vs[np.maximum(idx, 0)], 0.0)
        if p["interpolation"] == "hold" or ts.size == 1:
            return held
        lin = np.interp(t, ts, vs)
        lin = np.where(t < ts[0] - EPSILON, 0.0, lin)
        exact = (idx >= 0) & (np.abs(t - ts[np.maximum(idx, 0)]) <= EPSILON)
        return np.where(exact, held, lin)

    def onset(self) -> float | None:
        """The first time the factor leaves 0 (None: never; 0 for a constant)."""
        ev = self._windows()
        return ev[0][0] if ev else None

    def _windows(self) -> list[tuple[float, float | None, str]]:
        """``(start, end, kind)`` of each event: where the factor is not 0."""
        p = self.params
        kind = self.kind
        if kind is None:
            return [(0.0, None, "step")]
        if kind == "step":
            return [(p["at"], None, "step")]
        if kind == "window":
            return [(p["at"], p["at"] + p["duration"], "window")]
        if kind == "pulses":
            return [(p["at"] + i * p["period"], p["at"] + i * p["period"] + p["width"], "pulses")
                    for i in range(p["count"])]
        if kind == "ramp":
            t0, t1, lo, hi = p["start"], p["end"], p["lo"], p["hi"]
            start = 0.0 if lo > 0 else t0
            end = None if hi > 0 else t1
            return [(start, end, "ramp")]
        return _nonzero_spans(self._ts, self._vs, p["interpolation"], "profile")

    def events(self, wrapper: str, position: int, argument: str, level: float, models: str) -> list[Event]:
        """The :class:`Event` s of this schedule for one wrapper (none for a constant)."""
        if self.kind is None:
            return []
        return [Event(wrapper, int(position), argument, float(level), kind, float(s),
                      None if e is None else float(e), models) for s, e, kind in self._windows()]

    def to_dict(self) -> dict[str, Any]:
        """The schedule keys of a spec entry (``{}`` for a constant); :meth:`from_spec` of it
        is this schedule."""
        p = self.params
        kind = self.kind
        if kind is None:
            return {}
        if kind == "step":
            return {"at": p["at"]}
        if kind == "window":
            return {"at": p["at"], "for": p["duration"]}
        if kind == "pulses":
            return {"at": p["at"], "pulses": {"period": p["period"], "width": p["width"], "count": p["count"]}}
        if kind == "ramp":
            if (p["lo"], p["hi"]) == (0.0, 1.0):
                return {"ramp": [p["start"], p["end"]]}
            return {"ramp": {"start": p["start"], "end": p["end"], "from": p["lo"], "to": p["hi"]}}
        knots = [[t, v] for t, v in p["knots"]]
        if kind == "steps":
            return {"steps": knots}
        if p["interpolation"] == "linear":
            return {"profile": knots}
        return {"profile": {"knots": knots, "interpolation": p["interpolation"]}}

    def __repr__(self) -> str:
        return f"Schedule({self.to_dict() or 'constant'})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Schedule) and type(other) is type(self) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


def _nonzero_spans(ts: np.ndarray, vs: np.ndarray, interpolation: str, kind: str
                   ) -> list[tuple[float, float | None, str]]:
    """Spans where a profile through knots ``(ts, vs)`` is not 0 (0 before the first knot,
    the last value after the last)."""
    spans: list[tuple[float, float | None, str]] = []
    start = None
    for i in range(len(ts)):
        v = float(vs[i])
        if start is None and v > 0:
            # linear: the factor rises from the previous knot (0 before the first)
            start = float(ts[i - 1]) if (interpolation == "linear" and i > 0) else float(ts[i])
        elif start is not None and v == 0:
            spans.append((start, float(ts[i]), kind))
            start = None
    if start is not None:
        spans.append((start, None, kind))
    return spans


#: The schedule of an unscheduled wrapper.
CONSTANT = Schedule()


class LiveSchedule(Schedule):
    """A schedule whose factor is set from outside, for the frames that follow (the
    Adversary's action): :meth:`set` holds a factor from a time on.

    Its history is a staircase (``steps``): :meth:`to_dict` returns it, so a run played
    live rebuilds as an ordinary schedule.
    """

    def __init__(self, initial: float = 0.0) -> None:
        super().__init__("steps", knots=((0.0, _fraction(initial, "initial", None)),), interpolation="hold")
        self._initial = float(initial)

    def reset(self, initial: float | None = None) -> None:
        """Forget the history (a new episode); the factor is ``initial`` (default: as built)."""
        v = self._initial if initial is None else _fraction(initial, "initial", None)
        self._set_knots(((0.0, v),))

    def set(self, factor: float, *, from_time: float) -> None:
        """Apply ``factor`` (in [0, 1]) from ``from_time`` (s since the first frame, not
        before the last time set) on."""
        f = _fraction(factor, "factor", None)
        t = parse_time(max(float(from_time), 0.0), "from_time")
        knots = list(self.params["knots"])
        if t < knots[-1][0] - EPSILON:
            raise _fail(f"a live schedule moves forward: {t:g} s is before {knots[-1][0]:g} s", "from_time")
        if abs(t - knots[-1][0]) <= EPSILON:
            knots[-1] = (knots[-1][0], f)
        elif f != knots[-1][1]:
            knots.append((t, f))
        self._set_knots(tuple(knots))

    def _set_knots(self, knots: tuple) -> None:
        self.params = {"knots": knots, "interpolation": "hold"}
        self._ts = np.array([k[0] for k in knots], dtype=np.float64)
        self._vs = np.array([k[1] for k in knots], dtype=np.float64)

    def events(self, wrapper: str, position: int, argument: str, level: float, models: str) -> list[Event]:
        return [Event(wrapper, int(position), argument, float(level), "profile", float(s),
                      None if e is None else float(e), models)
                for s, e, _ in _nonzero_spans(self._ts, self._vs, "hold", "profile")]


def schedule_of(wrapper: Any) -> Schedule:
    """A wrapper's schedule (:data:`CONSTANT` if it has none)."""
    s = getattr(wrapper, "schedule", None)
    return s if isinstance(s, Schedule) else CONSTANT


def level_of(wrapper: Any) -> tuple[str, float]:
    """``(argument, full value)`` of a wrapper's scheduled level (canonical unit)."""
    name = type(wrapper).__name__
    kwargs = getattr(wrapper, "_saved_kwargs", {})
    if name == "ImuBias":
        return "magnitude", float(wrapper.magnitude)
    if name == "ImuNoise" and kwargs.get("added_density") is None:
        return "x", float(kwargs.get("x", 0.0))
    if name == "Photometric":
        for arg, identity in (("brightness", 0.0), ("contrast", 1.0), ("gamma", 1.0)):
            if float(kwargs.get(arg, identity)) != identity:
                return arg, float(kwargs[arg])
        return "brightness", 0.0
    from vio_gym.wrappers.spec import LEVEL_ARGUMENT

    arg = LEVEL_ARGUMENT.get(name, "")
    value = kwargs.get(arg, getattr(wrapper, arg, 0.0))
    return arg, float(0.0 if value is None else value)


def events_of(env: Any) -> list[Event]:
    """Every scheduled event of a wrapper stack, inner first (then by onset)."""
    from vio_gym.wrappers.base import BELIEF, PerturbationWrapper, stack_of

    out: list[Event] = []
    for w in reversed(stack_of(env)):
        if not isinstance(w, PerturbationWrapper):
            continue
        s = schedule_of(w)
        if s.constant:
            continue
        arg, level = level_of(w)
        models = WORLD_MODEL if w.target == BELIEF else MEASUREMENT_MODEL
        out.extend(s.events(type(w).__name__, w.position, arg, level, models))
    return out


__all__ = ["Event", "Schedule", "LiveSchedule", "CONSTANT", "SCHEDULE_KEYS", "KINDS", "EPSILON",
           "events_of", "schedule_of", "level_of", "parse_time", "canonical_unit"]
