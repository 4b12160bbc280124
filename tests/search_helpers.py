"""Shared setup of the search and testing tests: the scripted estimator on a short,
noise-free synthetic tunnel, whose failure boundary is known by construction."""

from __future__ import annotations

from vio_gym.search import Evaluator

SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"
#: lose track when |dtheta_RIC| > 0.7 deg or |b_a| > 0.25 m/s^2
BOUNDS = {"max_rotation_deg": 0.7, "max_accel_bias": 0.25}
#: 2 s of tunnel with an exact IMU: the scripted estimator measures the injected bias exactly
SEQUENCE = {"duration": 2.0, "imu_noise": False, "imu_bias": False}


def scripted_evaluator(**kw) -> Evaluator:
    return Evaluator(SCRIPTED, "synthetic/tunnel", estimator_config=BOUNDS, sequence_options=SEQUENCE, **kw)
