"""Trajectory metrics: association, alignment, ATE/RPE (evo-identical) and failure metrics.

Public API (contract 2 of the project brief)::

    from vio_gym.metrics import (associate, umeyama, ate, rpe, coverage_ratio,
                                 penalised_rmse, relative_rmse, failure_threshold,
                                 summarize_diagnostics)

Formulas: module docstrings and ``docs/metrics.md``.
"""

from vio_gym.metrics.alignment import (
    ALIGNMENTS,
    Alignment,
    DegenerateAlignment,
    fit_alignment,
    umeyama,
    yaw_alignment,
)
from vio_gym.metrics.association import (
    DEFAULT_MAX_GAP,
    GroundTruthAssociation,
    associate,
    interpolation_pairs,
)
from vio_gym.metrics.ate import AteResult, PosePairs, ate, ate_of_pairs, pair_poses, path_percent
from vio_gym.metrics.diagnostics import summarize_diagnostics
from vio_gym.metrics.failure import (
    PAPER_DRIFT_RATE,
    PenalisedResult,
    Threshold,
    coverage_ratio,
    failure_threshold,
    penalised_errors,
    penalised_rmse,
    relative_rmse,
)
from vio_gym.metrics.rpe import DELTA_UNITS, RpeResult, rpe, window_pairs
from vio_gym.metrics.statistics import ErrorStats

__all__ = [
    "ALIGNMENTS",
    "DEFAULT_MAX_GAP",
    "DELTA_UNITS",
    "Alignment",
    "AteResult",
    "DegenerateAlignment",
    "ErrorStats",
    "GroundTruthAssociation",
    "PAPER_DRIFT_RATE",
    "PenalisedResult",
    "PosePairs",
    "RpeResult",
    "Threshold",
    "associate",
    "ate",
    "ate_of_pairs",
    "coverage_ratio",
    "failure_threshold",
    "fit_alignment",
    "interpolation_pairs",
    "pair_poses",
    "path_percent",
    "penalised_errors",
    "penalised_rmse",
    "relative_rmse",
    "rpe",
    "summarize_diagnostics",
    "umeyama",
    "window_pairs",
    "yaw_alignment",
]
