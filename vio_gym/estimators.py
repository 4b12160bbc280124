"""The estimator registry: adapters found through the entry-point group ``vio_gym.estimators``.

A package adds an estimator the way a third-party plug-in does, in its ``pyproject.toml``::

    [project.entry-points."vio_gym.estimators"]
    my_vio = "my_package.adapter:MyVio"

The entry point names a factory (usually a class) called with the estimator's config as
keyword arguments. A factory may define ``available() -> (bool, why)`` (a static or class
method) to say whether it can run here (a missing binary, a missing vocabulary), and
should declare what its config keys take, ``config_keys = {"model": "read", "rate":
"value"}`` (the kinds of :mod:`vio_gym.trust`): a config from a scenario or the command
line is judged by it before the factory is called (an undeclared key is judged by its
value: a ``module:attr`` string or a path to a code file is refused without
``--allow-import``).

Example:
    >>> from vio_gym.estimators import estimator_names, make_estimator
    >>> "gt_replay" in estimator_names()
    True
    >>> type(make_estimator("gt_replay", position_noise=0.01)).__name__
    'GroundTruthReplay'
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable
from importlib import metadata
from typing import Any

from vio_gym.errors import EstimatorError, VioGymError

GROUP = "vio_gym.estimators"

#: Factories registered in-process with :func:`register_estimator` (they shadow entry points).
_REGISTERED: dict[str, Callable[..., Any]] = {}


def register_estimator(name: str, factory: Callable[..., Any]) -> None:
    """Register a factory under ``name`` for this process (tests, notebooks, scripts).

    Processes started by a sweep do not see it: ship an entry point for that.
    """
    if not callable(factory):
        raise EstimatorError(f"factory for {name!r} is not callable", field="estimator")
    _REGISTERED[name] = factory


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=GROUP)}


def estimator_names() -> list[str]:
    """Names of all registered estimators (available or not)."""
    return sorted(set(_entry_points()) | set(_REGISTERED))


def _unknown(name: str) -> EstimatorError:
    names = estimator_names()
    close = difflib.get_close_matches(str(name), names, n=3, cutoff=0.4)
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    return EstimatorError(
        f"unknown estimator {name!r}{hint} (known: {', '.join(names) or 'none'})", field="estimator"
    )


def load_estimator(name: str) -> Callable[..., Any]:
    """The factory registered under ``name``.

    Raises:
        EstimatorError: unknown name (with the closest names), or the adapter's module
            cannot be imported (a missing optional dependency).
    """
    if name in _REGISTERED:
        return _REGISTERED[name]
    eps = _entry_points()
    if name not in eps:
        raise _unknown(name)
    try:
        return eps[name].load()
    except Exception as exc:  # ImportError, missing attribute, error at import time
        raise EstimatorError(
            f"estimator {name!r} is unavailable: {_load_failure(eps[name], exc)}", field="estimator"
        ) from exc


def _load_failure(ep: metadata.EntryPoint, exc: Exception) -> str:
    return f"{ep.value} failed to load ({type(exc).__name__}: {exc})"


def make_estimator(name: str, **config: Any) -> Any:
    """Build the estimator ``name`` with its config (keyword arguments of its factory).

    Raises:
        EstimatorError: unknown or unavailable estimator, a config key the factory does not
            take, or the factory failing.
    """
    factory = load_estimator(name)
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        sig = None
    if sig is not None:
        try:
            sig.bind(**config)
        except TypeError as exc:
            accepted = [
                p.name for p in sig.parameters.values()
                if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
            ]
            raise EstimatorError(
                f"bad config for estimator {name!r}: {exc} (accepted keys: {', '.join(accepted) or 'none'})",
                field="estimator_config",
            ) from None
    try:
        return factory(**config)
    except VioGymError:
        raise
    except Exception as exc:
        raise EstimatorError(
            f"estimator {name!r} could not be built: {type(exc).__name__}: {exc}", field="estimator"
        ) from exc


def estimator_status() -> dict[str, tuple[bool, str]]:
    """``{name: (available, why)}`` for every registered estimator; never raises."""
    out: dict[str, tuple[bool, str]] = {}
    for name in estimator_names():
        try:
            factory = load_estimator(name)
        except EstimatorError as exc:
            cause = exc.__cause__
            ep = _entry_points().get(name)
            why = _load_failure(ep, cause) if ep is not None and isinstance(cause, Exception) else exc.message
            out[name] = (False, why)
            continue
        check = getattr(factory, "available", None)
        if check is None:
            out[name] = (True, "")
            continue
        try:
            res = check()
        except Exception as exc:
            out[name] = (False, f"available() raised {type(exc).__name__}: {exc}")
            continue
        if isinstance(res, tuple):
            ok, why = bool(res[0]), str(res[1]) if len(res) > 1 else ""
        else:
            ok, why = bool(res), ""
        out[name] = (ok, why)
    return out
