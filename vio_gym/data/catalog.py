"""Finding sequences by id.

Two kinds of names open a sequence through :func:`open_sequence`:

- a catalogued id ``dataset/name`` (``synthetic/tunnel``, ``cerberus/seq3``): the
  dataset's module lists its names and opens them;
- a path with a scheme, ``bag:PATH`` or ``euroc:PATH``: the scheme's module opens it.

Datasets and schemes are registered by module path, so nothing is imported until used.
A dataset module exposes ``open_sequence(name, **options)`` and ``sequence_names()``;
a scheme module exposes ``open_sequence(path, **options)``.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from typing import Any

from vio_gym.data.sequence import Sequence
from vio_gym.errors import SequenceError

_DATASETS: dict[str, str] = {
    "synthetic": "vio_gym.data.synthetic",
    "cerberus": "vio_gym.data.cerberus",
}
_SCHEMES: dict[str, str] = {
    "bag": "vio_gym.data.rosbag",
    "euroc": "vio_gym.data.euroc",
}


def check_options(factory: Callable[..., Any], options: dict[str, Any], *, what: str) -> None:
    """Raise :class:`SequenceError` naming an option ``factory`` does not take, and the known ones.

    For sources that pass ``**options`` on to a class: a typo (``durration=``) is then a
    clear error instead of a ``TypeError`` from deep inside.
    """
    import inspect

    params = inspect.signature(factory).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    known = [n for n, p in params.items()  # not the required positional ones (the path)
             if p.kind is p.KEYWORD_ONLY or (p.kind is p.POSITIONAL_OR_KEYWORD and p.default is not p.empty)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        close = difflib.get_close_matches(unknown[0], known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SequenceError(f"unknown option(s) {unknown} for {what}{hint}; known: {', '.join(known)}",
                            field="sequence_options")


def register_dataset(name: str, module: str) -> None:
    """Register a dataset module (imported lazily) under ``name``."""
    _DATASETS[name] = module


def register_scheme(name: str, module: str) -> None:
    """Register a path scheme (``name:PATH``) handled by ``module``."""
    _SCHEMES[name] = module


def _module(path: str):
    try:
        return importlib.import_module(path)
    except ModuleNotFoundError as exc:
        raise SequenceError(f"source module {path!r} is not available ({exc})") from None


def _fn(module: str, attr: str) -> Callable[..., Any]:
    fn = getattr(_module(module), attr, None)
    if fn is None:
        raise SequenceError(f"source module {module!r} has no {attr}()")
    return fn


def open_sequence(spec: str, **options: Any) -> Sequence:
    """Open a sequence by id (``synthetic/tunnel``) or scheme path (``bag:/data/x.bag``).

    Unknown ids raise :class:`SequenceError` with the closest known names.
    """
    if not isinstance(spec, str) or not spec:
        raise SequenceError(f"sequence id must be a non-empty string, got {spec!r}", field="sequence")
    scheme, sep, rest = spec.partition(":")
    if sep and scheme in _SCHEMES:
        return _fn(_SCHEMES[scheme], "open_sequence")(rest, **options)
    dataset, sep, name = spec.partition("/")
    if not sep or dataset not in _DATASETS:
        known = list_sequences()
        close = difflib.get_close_matches(spec, known, n=3, cutoff=0.4)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise SequenceError(
            f"unknown sequence {spec!r} (ids look like 'dataset/name' or "
            f"'{'|'.join(sorted(_SCHEMES))}:PATH'){hint}",
            field="sequence",
        )
    names = list(_fn(_DATASETS[dataset], "sequence_names")())
    if name not in names:
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.3)
        hint = f"; closest: {', '.join(f'{dataset}/{c}' for c in close)}" if close else ""
        raise SequenceError(f"unknown sequence {spec!r}{hint}", field="sequence")
    return _fn(_DATASETS[dataset], "open_sequence")(name, **options)


def list_sequences() -> list[str]:
    """All catalogued ids whose dataset module is importable."""
    out: list[str] = []
    for dataset, module in sorted(_DATASETS.items()):
        try:
            names = _fn(module, "sequence_names")()
        except SequenceError:
            continue
        out.extend(f"{dataset}/{n}" for n in names)
    return out
