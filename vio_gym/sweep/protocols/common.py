"""What every protocol kind's module validates with: the checker that names the file and
the key, level lists, perturbation templates and their ``$name`` placeholders.

A template is a perturbation stack (wrapper dicts) where a string ``$name`` is replaced
by the value of axis ``name`` (``$level`` in an ``oat`` protocol); ``$name*K`` and
``$name/K`` by the value times or over K, and ``10^$name`` by ten to the value
(:func:`substitute`).
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from vio_gym.errors import ScenarioError, find_non_finite
from vio_gym.sweep.spec import FrozenDict, freeze

#: Integers of a scenario are SQLite integers in the results store: 64-bit signed.
INT_MIN, INT_MAX = -(2**63), 2**63 - 1
#: A safe file name: never empty, '.', '..', hidden, a path or a line break.
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
NAME_RULE = "a letter or digit, then letters, digits, '.', '_' or '-' (at most 100)"
_PLACEHOLDER = re.compile(r"^(?:(10\^)?\$([A-Za-z_]\w*))(?:([*/])(-?[0-9.eE+-]+))?$")


def is_safe_name(name: Any) -> bool:
    """True if ``name`` may be a file or folder name of a results folder (see the module doc)."""
    return isinstance(name, str) and _NAME_RE.fullmatch(name) is not None and ".." not in name


class AnyKeys(tuple):
    """Allowed-keys marker for mappings whose keys are free (options, configs)."""

    def __contains__(self, item: object) -> bool:
        return True


class Checker:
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
            raise self.fail(key, f"must be a number, got {short(value)}")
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
            raise self.fail(key, f"must be an integer, got {short(value)}")
        if not low <= value <= high:
            raise self.fail(key, f"must be an integer in [{low}, {high}], got {short(value)}")
        return int(value)

    def count(self, value: Any, key: str, *, low: int, high: int = INT_MAX) -> int:
        """An int (not a bool) of at least ``low`` and at most ``high``."""
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise self.fail(key, f"must be an integer >= {low}, got {short(value)}")
        if value > high:
            raise self.fail(key, f"must be an integer <= {high}, got {short(value)}")
        return int(value)

    def text(self, value: Any, key: str, default: str = "") -> str:
        """Text, or ``default`` for null; a number, a list or a mapping is an error."""
        if value is None:
            return default
        if not isinstance(value, str):
            raise self.fail(key, f"must be text, got {short(value)}")
        return value

    def json_value(self, value: Any, key: str) -> Any:
        """``value`` frozen; a non-JSON value, a non-finite number or an integer beyond 64
        bits raises, naming its key."""
        bad = find_non_finite(value, key)
        if bad is not None:
            raise self.fail(bad[0], f"must be finite, got {bad[1]!r}")
        big = find_big_int(value, key)
        if big is not None:
            raise self.fail(big[0], f"an integer must fit in 64 bits ([-2**63, 2**63)), got {short(big[1])}")
        try:
            return freeze(value)
        except TypeError as exc:
            raise self.fail(key, str(exc)) from None

    def name(self, value: Any, key: str) -> str:
        if not is_safe_name(value):
            raise self.fail(key, f"must be a safe name ({NAME_RULE}), got {value!r}")
        return value


def short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (a deep or long value stays one line)."""
    try:
        text = repr(value)
    except (RecursionError, ValueError):  # ValueError: an integer too long for repr
        text = f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def closest(name: str, names: Mapping[str, Any]) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``names``, or ""."""
    close = difflib.get_close_matches(str(name), list(names), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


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


def placeholders(template: Any) -> set[str]:
    """The names of the ``$name`` placeholders in ``template``."""
    if isinstance(template, Mapping):
        return set().union(*(placeholders(v) for v in template.values())) if template else set()
    if isinstance(template, (list, tuple)):
        return set().union(*(placeholders(v) for v in template)) if template else set()
    if isinstance(template, str):
        m = _PLACEHOLDER.match(template.strip())
        return {m.group(2)} if m else set()
    return set()


def levels(c: Checker, value: Any, key: str) -> tuple[Any, ...]:
    """A non-empty list of distinct levels: all finite numbers (64-bit integers) or all names."""
    out = c.nonempty_list(value, key)
    for i, v in enumerate(out):
        if isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise c.fail(f"{key}[{i}]", f"a level must be a number or a name, got {short(v)}")
        if isinstance(v, float) and not math.isfinite(v):
            raise c.fail(f"{key}[{i}]", f"a level must be finite, got {v!r}")
        if isinstance(v, int) and not INT_MIN <= v <= INT_MAX:
            raise c.fail(f"{key}[{i}]", f"an integer level must fit in 64 bits, got {short(v)}")
        if isinstance(v, str) and _is_number_text(v):
            raise c.fail(f"{key}[{i}]", f"the level {v!r} is a number written as text: write it without quotes")
    names = [isinstance(v, str) for v in out]
    if any(names) and not all(names):
        i = names.index(not names[0])
        raise c.fail(f"{key}[{i}]", f"mixes numbers and names: the levels must be all numbers or all names, "
                                    f"got {out[i]!r} after {out[0]!r}")
    if len(set(map(repr, out))) != len(out):
        raise c.fail(key, "holds a level twice")
    return tuple(out)


def _is_number_text(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def stack(c: Checker, value: Any, key: str) -> tuple[Mapping[str, Any], ...]:
    """A perturbation template (one wrapper dict or a list of them), frozen."""
    seq = isinstance(value, (list, tuple))
    items = value if seq else [value]
    out = []
    for i, p in enumerate(items):
        k = f"{key}[{i}]" if seq else key
        if not isinstance(p, Mapping) or not isinstance(p.get("name"), str):
            raise c.fail(k, f"a perturbation must be a mapping with a 'name', got {short(p)}")
        frozen = c.json_value(p, k)
        _check_placeholders(c, frozen, k)
        out.append(frozen)
    return tuple(out)


def _check_placeholders(c: Checker, template: Any, key: str) -> None:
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


def numeric_levels(c: Checker, name: str, values: tuple, template: Any, key: str) -> None:
    """A placeholder the template scales takes only numbers (a name would crash the product)."""
    if name in _scaled(template):
        for i, v in enumerate(values):
            if isinstance(v, str):
                raise c.fail(f"{key}[{i}]", f"the template scales ${name}, so its levels must be numbers, got {v!r}")
