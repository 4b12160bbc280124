"""Typed errors of vio_gym.

Every error a user can cause (a bad file, a bad field, a bad option) is a subclass of
:class:`VioGymError`. Its message names the file, the line and the field where they are
known, so the command line can print it as one line and exit with code 2.
"""

from __future__ import annotations

import math
from os import PathLike
from typing import Any


class VioGymError(Exception):
    """Base of all user-facing errors.

    Every error pickles with its message, file, field and line (so it crosses process
    boundaries: ``AsyncVectorEnv`` workers, process pools, Dask and Ray), and
    ``type(err)(err)`` -- how ``AsyncVectorEnv`` re-raises a worker's error -- is an
    equal copy.

    Args:
        message: what is wrong, in one sentence (or a :class:`VioGymError` to copy).
        file: the file that holds the bad input, if any.
        field: the key, column, topic or argument that is wrong, if any.
        line: 1-based line number in ``file``, if known.
    """

    def __init__(
        self,
        message: str | BaseException,
        *,
        file: str | PathLike[str] | None = None,
        field: str | None = None,
        line: int | None = None,
    ) -> None:
        if isinstance(message, VioGymError):
            file = message.file if file is None else file
            field = message.field if field is None else field
            line = message.line if line is None else line
            message = message.message
        self.message = str(message)
        self.file = None if file is None else str(file)
        self.field = None if field is None else str(field)
        self.line = None if line is None else int(line)
        super().__init__(str(self))

    def __str__(self) -> str:
        where = ""
        if self.file is not None:
            where = self.file if self.line is None else f"{self.file}:{self.line}"
        parts = [p for p in (where, self.field) if p]
        prefix = ": ".join(parts)
        return f"{prefix}: {self.message}" if prefix else self.message

    def __reduce__(self):  # keep file/field/line across process boundaries
        return (_rebuild, (type(self), self.message, self.file, self.field, self.line))


def _rebuild(cls, message, file, field, line):
    return cls(message, file=file, field=field, line=line)


class DataWarning(UserWarning):
    """Something in real input was accepted but is worth one line (repeated stamps, rows
    without a file, a format assumption). The command line prints it as
    ``vio-gym: warning: FILE: FIELD: message``."""


def warn_data(message: str, *, file: str | PathLike[str] | None = None, field: str | None = None,
              line: int | None = None, stacklevel: int = 2) -> None:
    """Issue a :class:`DataWarning` whose text names the file and field like an error does."""
    import warnings

    text = str(VioGymError(message, file=file, field=field, line=line))
    warnings.warn(DataWarning(text), stacklevel=stacklevel + 1)


class CalibrationError(VioGymError):
    """A calibration value or calibration file is invalid."""


class TrajectoryError(VioGymError):
    """A trajectory is malformed: wrong columns, time going backwards, NaN, no overlap."""


class SequenceError(VioGymError):
    """A sequence source cannot be opened or read (unknown id, bad folder, bad bag)."""


class BagError(SequenceError):
    """A ROS bag is truncated, foreign, lacks a topic, or holds an unsupported encoding."""


class PerturbationError(VioGymError):
    """A perturbation spec is unknown, has a wrong unit or a level out of range."""


class ScenarioError(VioGymError):
    """A scenario (sweep) file is malformed."""


class EstimatorError(VioGymError):
    """An estimator is unknown, unavailable, misconfigured or broke its contract."""


class BuildError(VioGymError):
    """Building a system from source failed: a missing package or tool, a bad source, a compile error."""


class ActionError(VioGymError):
    """An action handed to the environment is wrong-shaped or non-finite."""


class StoreError(VioGymError):
    """A results folder is corrupt or belongs to another scenario."""


def check_number(
    value: Any,
    field: str,
    *,
    error: type[VioGymError] = VioGymError,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    optional: bool = False,
) -> float | None:
    """``value`` as a finite float within ``[low, high]`` (``(low, high]`` with ``low_open``).

    Anything else -- a string, a bool, NaN, inf, out of range -- raises ``error`` naming
    ``field``. With ``optional``, None passes through (an argument computed later).
    """
    if optional and value is None:
        return None
    if isinstance(value, bool):
        raise error(f"expected a number, got {value!r}", field=field)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"expected a number, got {value!r}", field=field) from None
    except OverflowError:  # an integer beyond the float range
        raise error(f"must be finite, got {value!r}", field=field) from None
    if not math.isfinite(v):
        raise error(f"must be finite, got {v}", field=field)
    if low is not None and (v < low or (low_open and v == low)):
        op = ">" if low_open else ">="
        raise error(f"must be {op} {low:g}, got {v:g}", field=field)
    if high is not None and v > high:
        raise error(f"must be <= {high:g}, got {v:g}", field=field)
    return v


def find_non_finite(value: Any, key: str = "") -> tuple[str, float] | None:
    """``(key, value)`` of the first NaN or infinity inside a JSON-like ``value`` (its
    key path, ``a.b[2]``), or None when every number is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        return key, value
    if isinstance(value, dict) or hasattr(value, "items"):
        for k, v in value.items():
            found = find_non_finite(v, f"{key}.{k}" if key else str(k))
            if found:
                return found
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            found = find_non_finite(v, f"{key}[{i}]")
            if found:
                return found
    return None
