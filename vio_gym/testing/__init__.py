"""Testing tools for estimators and perturbations (``check_estimator``; strategies and the
pytest plugin live beside it)."""

from vio_gym.testing.check_estimator import CheckReport, EstimatorCheckError, check_estimator

__all__ = ["check_estimator", "CheckReport", "EstimatorCheckError"]
