"""Global sensitivity of an estimator to its perturbations: Morris and Sobol' (SALib).

A scenario protocol of kind ``morris`` or ``sobol`` is a SALib design over several
parameters of the level tables at once (:mod:`vio_gym.sensitivity.design`); each design
point is an ordinary run of the sweep. :func:`analyse` turns the finished runs of a
results folder into Morris μ*, μ, σ or Sobol' S1, ST with confidence intervals
(:mod:`vio_gym.sensitivity.analysis`), and :func:`compare` puts them beside the
one-at-a-time ranking of the same estimator (:mod:`vio_gym.sensitivity.oat`). See
``docs/sensitivity.md``.

Example:
    >>> from vio_gym.sweep import parse_scenario
    >>> s = parse_scenario({
    ...     "name": "screen", "levels": "paper", "sequences": ["synthetic/tunnel"],
    ...     "estimators": ["msckf"], "baseline": False,
    ...     "protocols": {"global": {"kind": "morris", "trajectories": 3,
    ...                              "parameters": {"b_a": {}, "f": {}}}}}, check_estimators=False)
    >>> design = s.protocols[0].design
    >>> len(design.X), design.block, [(f.low, f.high) for f in design.factors]  # r (D + 1) points
    (9, 3, [(-2.0, 2.0), (0.89, 1.12)])
    >>> [p["name"] for p in s.expand()[0].perturbations]
    ['ImuBias', 'FocalLengthError']
"""

from vio_gym.sensitivity.analysis import FAILURE, GlobalIndices, analyse
from vio_gym.sensitivity.design import Design, Factor, sample_design
from vio_gym.sensitivity.oat import OatEffect, RankComparison, compare, oat_effects

__all__ = [
    "FAILURE",
    "Design",
    "Factor",
    "GlobalIndices",
    "OatEffect",
    "RankComparison",
    "analyse",
    "compare",
    "oat_effects",
    "sample_design",
]
