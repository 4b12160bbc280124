"""Global designs: the parameters of a ``morris`` or ``sobol`` protocol and SALib's sample.

The designs are protocol kinds of the sweep (:mod:`vio_gym.sweep.protocols.morris`,
:mod:`vio_gym.sweep.protocols.sobol`, sharing :mod:`vio_gym.sweep.protocols.design`,
where :class:`Factor`, :class:`Design` and :func:`sample_design` live); this module
names them for the analysis. :mod:`vio_gym.sensitivity` imports :mod:`vio_gym.sweep`,
never the other way round.
"""

from vio_gym.sweep.protocols.design import (
    DISTRIBUTIONS,
    METHODS,
    Design,
    Factor,
    is_power_of_two,
    salib_problem,
    salib_version,
    sample_design,
)

__all__ = ["DISTRIBUTIONS", "METHODS", "Design", "Factor", "is_power_of_two", "salib_problem", "salib_version",
           "sample_design"]
