"""Testing estimators: property tests with hypothesis, and a scripted reference estimator.

- :func:`assert_tracks`: run an estimator under a perturbation stack and assert that it
  tracks (ATE bound, coverage bound, no failure); the failure message gives the numbers
  and the spec that reproduces it.
- :mod:`vio_gym.testing.strategies`: a hypothesis strategy per perturbation, identity
  the simplest value, levels on a grid so shrinking stops at the boundary.
- :mod:`vio_gym.testing.pytest_plugin`: fixtures and a hypothesis settings profile
  (``deadline=None``); enable it in a test file or ``conftest.py`` with
  ``pytest_plugins = ["vio_gym.testing.pytest_plugin"]``.
- :class:`~vio_gym.testing.scripted.ScriptedReplay`: an estimator whose failure
  boundary is known by construction (import it from :mod:`vio_gym.testing.scripted`).
- :func:`check_estimator`: to adapters what ``check_env`` is to environments.
"""

from vio_gym.testing.check_estimator import CheckReport, EstimatorCheckError, check_estimator
from vio_gym.testing.profile import estimator_settings
from vio_gym.testing.tracking import DEFAULT_CACHE, TrackingError, assert_tracks, normalise_stack

__all__ = ["check_estimator", "CheckReport", "EstimatorCheckError"]
__all__ += ["DEFAULT_CACHE", "TrackingError", "assert_tracks", "estimator_settings", "normalise_stack"]
