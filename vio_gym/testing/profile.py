"""Hypothesis settings for tests that run estimators (no pytest needed).

Runs of an estimator take seconds: far beyond hypothesis's 200 ms deadline, and every
example is expensive. See :mod:`vio_gym.testing.pytest_plugin` for the profiles' use.
"""

from __future__ import annotations

from typing import Any

PROFILE = "vio_gym"
CI_PROFILE = "vio_gym-ci"


def quick_phases() -> tuple:
    """Every phase but ``explain``."""
    from hypothesis import Phase

    return (Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink)


def _relaxed() -> list:
    from hypothesis import HealthCheck

    return [HealthCheck.too_slow, HealthCheck.data_too_large]


def register_profiles() -> None:
    """Register the ``vio_gym`` and ``vio_gym-ci`` hypothesis profiles."""
    from hypothesis import settings

    settings.register_profile(PROFILE, deadline=None, max_examples=20, suppress_health_check=_relaxed(),
                              phases=quick_phases())
    settings.register_profile(CI_PROFILE, parent=settings.get_profile("ci"), deadline=None,
                              suppress_health_check=_relaxed(), phases=quick_phases())


def estimator_settings(**overrides: Any):
    """Hypothesis settings for tests that run estimators, usable as a decorator.

    The profile in force (hypothesis's ``ci`` profile under ``CI``, the one chosen with
    ``--hypothesis-profile``, or the default) with ``deadline=None`` and the ``too_slow``
    / ``data_too_large`` health checks off, without the ``explain`` phase (it reruns the
    failing example many times to comment on it: expensive when each run is an episode),
    then ``overrides`` (``max_examples=...``).
    """
    from hypothesis import settings

    overrides.setdefault("phases", quick_phases())
    return settings(settings.default, deadline=None, suppress_health_check=_relaxed(), **overrides)


