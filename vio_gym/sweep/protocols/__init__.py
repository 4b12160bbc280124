"""Protocol kinds, one module each, registered in :data:`KINDS` for the scenario parser.

Built in: :mod:`~vio_gym.sweep.protocols.oat` (one parameter at a time),
:mod:`~vio_gym.sweep.protocols.grid` (cartesian axes), :mod:`~vio_gym.sweep.protocols.listed`
(explicit stacks), and the global designs :mod:`~vio_gym.sweep.protocols.morris` and
:mod:`~vio_gym.sweep.protocols.sobol` (over :mod:`~vio_gym.sweep.protocols.design`).
A kind's module owns its YAML keys' validation, its expansion into points and its keys'
trust kinds (:class:`ProtocolKind`); :mod:`vio_gym.sweep.scenario` holds only what every
scenario has (sequences, estimators, seeds, the failure rule, level tables) and crosses
the points with them. Every kind also takes ``seeds:`` (the protocol's own seeds). Another
installed package adds a kind through the entry-point group ``vio_gym.protocols``
(:data:`GROUP`), loaded when a scenario first names it.

Example:
    >>> from vio_gym.sweep.protocols import KINDS
    >>> list(KINDS)
    ['oat', 'grid', 'list', 'morris', 'sobol']
    >>> sorted(KINDS["grid"].all_keys())
    ['axes', 'kind', 'perturbation', 'seeds', 'table']
"""

import importlib

from vio_gym.sweep.protocols.base import (
    COMMON_KEYS,
    GROUP,
    KINDS,
    Parameter,
    Point,
    Protocol,
    ProtocolKind,
    find_kind,
    kind_names,
    kind_of,
    register,
)

#: The built-in kinds' modules, in registration order (the order ``kind:`` errors list them).
BUILTIN = ("oat", "grid", "listed", "morris", "sobol")
for _module in BUILTIN:
    importlib.import_module(f"{__name__}.{_module}")

#: Kinds whose points are a global design (:mod:`vio_gym.sensitivity`).
GLOBAL_KINDS = tuple(k for k, v in KINDS.items() if v.is_global)

__all__ = ["BUILTIN", "COMMON_KEYS", "GLOBAL_KINDS", "GROUP", "KINDS", "Parameter", "Point", "Protocol", "ProtocolKind",
           "find_kind", "kind_names", "kind_of", "register"]
