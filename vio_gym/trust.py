"""The trust model: scenario and spec files are data; code comes from installed packages.

A scenario file (or a search or run on the command line) names its estimators by their
registered names, the entry points of installed packages (``vio-gym list estimators``).
Anything that would make vio_gym import or execute code a file names -- an estimator
given as ``module:Class``, or an external-process spec that is not one shipped with
vio_gym (its ``command`` is run) -- needs the user's explicit permission:
``--allow-import`` on the command line, ``allow_import=True`` in the API. Without it the
input is refused with one line saying why, before anything runs or is written.

A factory says that a config of its would run such code by defining
``untrusted_code(config) -> str | None`` (a classmethod or staticmethod): a description
of that code, or None when the config runs only installed code.
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from typing import Any

from vio_gym.errors import EstimatorError, VioGymError

PERMISSION = "--allow-import (allow_import=True in the API)"


def is_import_path(name: str) -> bool:
    """True for ``module:Class`` estimator names (imported, not looked up in the registry)."""
    return ":" in name


def untrusted_code(name: str, config: Mapping[str, Any]) -> str | None:
    """What code beyond the installed packages estimator ``name`` with ``config`` would
    run, or None. An unknown or unloadable name is not judged here (None): the registry
    reports it."""
    if is_import_path(name):
        return f"estimator {name!r} is an import path: it imports module {name.partition(':')[0]!r} and runs its code"
    from vio_gym.estimators import load_estimator

    try:
        factory = load_estimator(name)
    except VioGymError:
        return None
    check = getattr(factory, "untrusted_code", None)
    if check is None:
        return None
    return check(dict(config))


def check_trusted(
    name: str,
    config: Mapping[str, Any],
    *,
    allow_import: bool,
    file: str | PathLike[str] | None = None,
    field: str = "estimator",
) -> None:
    """Refuse (EstimatorError naming ``file`` and ``field``) an estimator that would run
    code a file names, unless ``allow_import``."""
    if allow_import:
        return
    what = untrusted_code(name, config)
    if what is not None:
        raise EstimatorError(
            f"{what}; scenario and spec files are data, so this needs {PERMISSION}",
            file=file, field=field,
        )
