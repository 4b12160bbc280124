"""Estimator adapters shipped with vio_gym (import name ``vio_gym_adapters``).

Each adapter is registered in the ``vio_gym.estimators`` entry-point group of
``pyproject.toml``, exactly as a third-party plug-in registers its own.
"""
