"""YAML a user wrote: files and ``KEY=VALUE`` options, parsed in one place.

A malformed document raises the caller's typed error (a
:class:`~vio_gym.errors.VioGymError` subclass) naming the file and the line PyYAML
points at, so every YAML input fails the same way and the command line prints one line.
"""

from __future__ import annotations

from collections.abc import Iterable
from os import PathLike
from typing import Any

from vio_gym.errors import VioGymError


def load_yaml(
    text: str,
    *,
    error: type[VioGymError] = VioGymError,
    file: str | PathLike[str] | None = None,
    field: str | None = None,
) -> Any:
    """``yaml.safe_load(text)``; malformed YAML raises ``error`` naming ``file`` and the line."""
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise yaml_error(exc, error, file=file, field=field) from None


def yaml_error(
    exc: Exception,
    error: type[VioGymError] = VioGymError,
    *,
    file: str | PathLike[str] | None = None,
    field: str | None = None,
) -> VioGymError:
    """The typed error for a ``yaml.YAMLError`` (for callers that also compose the node tree)."""
    mark = getattr(exc, "problem_mark", None)
    return error(
        f"malformed YAML ({getattr(exc, 'problem', None) or exc})",
        file=file, field=field, line=None if mark is None else mark.line + 1,
    )


def parse_key_values(
    items: Iterable[str], *, field: str, error: type[VioGymError] = VioGymError
) -> dict[str, Any]:
    """``["seed=3", "noise_free=true"]`` -> ``{"seed": 3, "noise_free": True}`` (YAML values).

    Args:
        items: the ``KEY=VALUE`` strings of a repeatable command-line option.
        field: the option's name for error messages (``"--option"``).
        error: the error type raised for a missing ``=``, an empty key or a bad value.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise error(f"expected KEY=VALUE, got {item!r}", field=field)
        out[key] = load_yaml(value, error=error, field=f"{field} {key}")
    return out
