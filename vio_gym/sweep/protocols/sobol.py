"""``kind: sobol``: Sobol' indices (S1, ST; S2 with ``second_order``), a SALib design.

::

    variance:
      kind: sobol
      N: 64                        # base samples, a power of two; second_order: false
      parameters: {b_a: {}, f: {}}

Saltelli's scheme on a scrambled Sobol' sequence: N (D + 2) points, N (2D + 2) with
second order (:mod:`vio_gym.sweep.protocols.design`). The base sequence is a prefix of
itself, so the run filter's fraction keeps the first base samples (a power of two).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from vio_gym.sweep.protocols import design as D
from vio_gym.sweep.protocols.base import Protocol, ProtocolKind, register
from vio_gym.sweep.protocols.common import Checker

KEYS = {**D.COMMON_KEYS, "N": True, "second_order": False}


def parse(c: Checker, name: str, proto: dict, key: str, tables: Mapping[str, dict]) -> Protocol:
    settings = D.parse_settings(c, proto, key)
    n = c.count(proto["N"], f"{key}.N", low=2, high=2**20)
    if not D.is_power_of_two(n):
        lo = 1 << (n.bit_length() - 1)
        raise c.fail(f"{key}.N", f"must be a power of two (Sobol' sequence balance), got {n}; "
                                 f"try {lo} or {lo * 2}")
    settings["N"] = n
    second = proto.get("second_order", False)
    if not isinstance(second, bool):
        raise c.fail(f"{key}.second_order", f"must be true or false, got {second!r}")
    settings["second_order"] = second
    factors = D.parse_factors(c, proto["parameters"], f"{key}.parameters", tables)
    return Protocol(name, "sobol", design=D.sample_design("sobol", factors, settings, file=c.file, field=key))


def subset(proto: Protocol, fraction: float) -> Protocol:
    """The first N' base samples, N' the power of two at or above ``fraction N`` (at least 2)."""
    import dataclasses

    n = proto.design.blocks
    keep = 2
    while keep < min(n, math.ceil(fraction * n)):
        keep *= 2
    keep = min(n, keep)
    settings = {**dict(proto.design.settings), "N": keep}
    return dataclasses.replace(proto, design=D.first_blocks(proto.design, keep, settings))


KIND = register(ProtocolKind(name="sobol", keys=KEYS, parse=parse, points=D.design_points,
                             summary=D.design_summary, is_global=True, probes=D.design_probes, subset=subset,
                             trust={**D.COMMON_TRUST, "N": "value", "second_order": "value"}))
