"""Register vio_gym's Gymnasium ids the moment Gymnasium is imported, not before.

``import vio_gym`` must leave ``gymnasium.make("vio_gym/SyntheticTunnel-v0")`` working
(Gymnasium 1.x loads no plug-in entry points), but importing Gymnasium costs its own
import and numpy's (most of a ``vio-gym --version``). So ``import vio_gym``:

- registers at once when Gymnasium is already imported (``import gymnasium as gym`` then
  ``import vio_gym``, the README's order);
- otherwise puts a finder in front of ``sys.meta_path`` that wraps Gymnasium's loader:
  right after Gymnasium's ``__init__`` has run -- before the ``import gymnasium`` (or
  ``import gymnasium.envs.registration``...) that loaded it returns -- the ids are
  registered and the finder removes itself. Nothing else is touched: every other name
  is left to the finders behind it, and the module gets back its own loader.

A registry cannot be read without importing Gymnasium, so no one can see the difference.
"""

from __future__ import annotations

import sys
from types import ModuleType

TARGET = "gymnasium"
REGISTRATION = "vio_gym.env.registration"


def _register() -> None:
    import importlib

    importlib.import_module(REGISTRATION)


class _RegisteringLoader:
    """Gymnasium's own loader, then vio_gym's registration (duck-typed: ``importlib.abc``
    alone costs more to import than all of ``vio-gym --version``)."""

    def __init__(self, inner, finder: _WhenImported) -> None:
        self._inner = inner
        self._finder = finder

    def __getattr__(self, name: str):  # get_resource_reader, is_package, ...: the real one's
        return getattr(self._inner, name)

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._inner.exec_module(module)  # a failing import raises as it would without us
        module.__loader__ = self._inner
        if module.__spec__ is not None:
            module.__spec__.loader = self._inner
        self._finder.remove()
        try:
            _register()
        except Exception as exc:  # never turn vio_gym's problem into gymnasium's ImportError
            import warnings

            warnings.warn(f"vio_gym could not register its gymnasium ids: {exc!r}",
                          RuntimeWarning, stacklevel=2)


class _WhenImported:
    """Finds nothing itself: wraps the loader of the spec the next finders give Gymnasium."""

    def find_spec(self, fullname: str, path=None, target=None):
        if fullname != TARGET:
            return None
        for finder in list(sys.meta_path):
            find = getattr(finder, "find_spec", None)
            if finder is self or isinstance(finder, _WhenImported) or find is None:
                continue
            spec = find(fullname, path, target)
            if spec is not None:
                break
        else:
            return None  # not installed: ``import gymnasium`` fails as it always did
        if spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        spec.loader = _RegisteringLoader(spec.loader, self)
        return spec

    def remove(self) -> None:
        sys.meta_path[:] = [f for f in sys.meta_path if f is not self]


def register_when_gymnasium_imported() -> None:
    """Register the ids now if Gymnasium is imported, else as soon as it is (once)."""
    if TARGET in sys.modules:
        _register()
    elif not any(isinstance(f, _WhenImported) for f in sys.meta_path):
        sys.meta_path.insert(0, _WhenImported())
