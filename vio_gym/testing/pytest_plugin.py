"""pytest plugin for property tests of estimators: fixtures and a hypothesis profile.

Enable it in your root ``conftest.py`` (or a test module, for the fixtures)::

    pytest_plugins = ["vio_gym.testing.pytest_plugin"]

Hypothesis fixes a test's settings when ``@given`` decorates it, so the profile below
reaches the tests of modules imported after the plugin loads: those of a root
``conftest.py`` plugin, not the module that names it. Decorate such tests with
:func:`vio_gym.testing.estimator_settings` instead (it works with or without the plugin).

It is not registered as an automatic (``pytest11``) plugin: loading it selects a
hypothesis settings profile, which must not happen to every project that merely has
vio_gym installed.

Hypothesis profile: runs of an estimator take seconds, far beyond hypothesis's 200 ms
deadline, and many examples are expensive. The plugin registers

- ``vio_gym``: ``deadline=None``, ``max_examples=20``, the ``too_slow`` and
  ``data_too_large`` health checks off;
- ``vio_gym-ci``: hypothesis's own ``ci`` profile (derandomised, no example database)
  with the same health checks off,

and loads ``vio_gym-ci`` when the ``CI`` environment variable is set (where hypothesis
itself would load ``ci``), ``vio_gym`` otherwise; an explicit ``--hypothesis-profile``
or ``VIO_GYM_HYPOTHESIS_PROFILE=name`` wins.

Fixtures:

- ``vio_run_cache``: the process-wide run cache of :func:`~vio_gym.testing.assert_tracks`
  (identical runs during shrinking are not rerun); cleared at the end of the session.
- ``vio_estimator_factory``: ``make(name_or_class, **config)`` -> an estimator, closed
  after the test.
- ``vio_env_factory``: ``make(env_id, perturbations=None, **sequence_options)`` -> a
  (perturbed) environment, closed after the test.
"""

from __future__ import annotations

import os
from typing import Any

import pytest

from vio_gym.testing.profile import CI_PROFILE, PROFILE, register_profiles


def choose_profile(explicit: str | None = None) -> str | None:
    """The profile to load: None if the user chose one, else by the ``CI`` variable."""
    if explicit:
        return None
    env = os.environ.get("VIO_GYM_HYPOTHESIS_PROFILE")
    if env:
        return env
    return CI_PROFILE if os.environ.get("CI") else PROFILE


def pytest_configure(config: pytest.Config) -> None:
    from hypothesis import settings

    register_profiles()
    try:
        explicit = config.getoption("hypothesis_profile")
    except ValueError:  # hypothesis's own plugin is not active
        explicit = None
    name = choose_profile(explicit)
    if name is not None:
        settings.load_profile(name)


@pytest.fixture(scope="session")
def vio_run_cache():
    """The run cache shared by :func:`~vio_gym.testing.assert_tracks` in this process."""
    from vio_gym.testing.tracking import DEFAULT_CACHE

    yield DEFAULT_CACHE
    DEFAULT_CACHE.clear()


@pytest.fixture
def vio_estimator_factory():
    """``make(name_or_class, **config)``: estimators closed after the test."""
    made: list[Any] = []

    def make(estimator: Any, **config: Any) -> Any:
        if isinstance(estimator, str):
            from vio_gym.sweep.execute import make_run_estimator

            obj = make_run_estimator(estimator, config)
        else:
            obj = estimator(**config)
        made.append(obj)
        return obj

    yield make
    for obj in made:
        try:
            obj.close()
        except Exception:  # noqa: BLE001, S110 - closing twice or after a crash is not the test's failure
            pass


@pytest.fixture
def vio_env_factory():
    """``make(env_id, perturbations=None, **sequence_options)``: environments closed after the test."""
    made: list[Any] = []

    def make(env_id: str, perturbations: Any = None, **sequence_options: Any) -> Any:
        from vio_gym.env.factory import make_env
        from vio_gym.testing.tracking import normalise_stack
        from vio_gym.wrappers import perturb

        env = make_env(env_id, sequence_options=sequence_options or None)
        made.append(env)
        stack = normalise_stack(perturbations)
        return perturb(env, stack) if stack else env

    yield make
    for env in made:
        env.close()
