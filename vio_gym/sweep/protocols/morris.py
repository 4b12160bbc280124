"""``kind: morris``: Morris' elementary effects, a SALib design over several parameters.

::

    screen:
      kind: morris
      trajectories: 10             # r; levels: 4 (even); seed: 0; resamples, confidence
      parameters:                  # range default: the table's extreme levels, in its unit
        b_a: {}
        f: {range: [0.95, 1.05], distribution: {name: normal, mean: 1.0, sd: 0.02}}
        occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}

r (D + 1) points for D parameters (:mod:`vio_gym.sweep.protocols.design`;
``docs/sensitivity.md``). Path k is drawn from the same stream whatever r is, so the
run filter's fraction keeps the first trajectories: a smaller Morris design of its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from vio_gym.sweep.protocols import design as D
from vio_gym.sweep.protocols.base import Protocol, ProtocolKind, register
from vio_gym.sweep.protocols.common import Checker

KEYS = {**D.COMMON_KEYS, "trajectories": False, "levels": False}


def parse(c: Checker, name: str, proto: dict, key: str, tables: Mapping[str, dict]) -> Protocol:
    settings = D.parse_settings(c, proto, key)
    settings["trajectories"] = c.count(proto.get("trajectories", 10), f"{key}.trajectories", low=2, high=10_000)
    levels = c.count(proto.get("levels", 4), f"{key}.levels", low=2, high=1000)
    if levels % 2:
        raise c.fail(f"{key}.levels", f"must be even (Morris' grid with the step p / (2 (p - 1))), got {levels}")
    settings["levels"] = levels
    factors = D.parse_factors(c, proto["parameters"], f"{key}.parameters", tables)
    return Protocol(name, "morris", design=D.sample_design("morris", factors, settings, file=c.file, field=key))


def subset(proto: Protocol, fraction: float) -> Protocol:
    """The first ``ceil(fraction r)`` trajectories (at least 2: Morris' analysis needs two)."""
    import dataclasses

    r = proto.design.blocks
    keep = min(r, max(2, math.ceil(fraction * r)))
    settings = {**dict(proto.design.settings), "trajectories": keep}
    return dataclasses.replace(proto, design=D.first_blocks(proto.design, keep, settings))


KIND = register(ProtocolKind(name="morris", keys=KEYS, parse=parse, points=D.design_points,
                             summary=D.design_summary, is_global=True, probes=D.design_probes, subset=subset,
                             trust={**D.COMMON_TRUST, "trajectories": "value", "levels": "value"}))
