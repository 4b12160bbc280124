"""A user's property test of their estimator: hypothesis fuzzes the perturbations.

"My estimator keeps ATE under 0.3 m and coverage at 100 % for any extrinsic rotation
error under 0.8 deg combined with any accelerometer bias under 0.2 m/s^2." If it does
not, hypothesis shrinks the failure to the smallest perturbation that breaks it, and the
message says what happened and how to reproduce it.

    pytest examples/test_my_estimator.py

Copy this file into your repository and put your estimator's name (or class) in
ESTIMATOR. The settings below can also be given as environment variables (the test
suite runs this file that way on tiny settings):

    VIO_GYM_EXAMPLE_ESTIMATOR   estimator name or module:Class (default msckf)
    VIO_GYM_EXAMPLE_CONFIG      its config, JSON (default {})
    VIO_GYM_EXAMPLE_SEQUENCE    sequence options, JSON (default {"duration": 10})
    VIO_GYM_EXAMPLE_MAX_ANGLE   largest extrinsic rotation error, deg (default 0.8)
    VIO_GYM_EXAMPLE_MAX_BIAS    largest accelerometer bias, m/s^2 (default 0.2)
    VIO_GYM_EXAMPLE_EXAMPLES    hypothesis examples (default 20; each is a run)
"""

import json
import os

from hypothesis import given

from vio_gym.testing import assert_tracks, estimator_settings
from vio_gym.testing import strategies as vst

# the fixtures (vio_run_cache, vio_estimator_factory, vio_env_factory)
pytest_plugins = ["vio_gym.testing.pytest_plugin"]

ESTIMATOR = os.environ.get("VIO_GYM_EXAMPLE_ESTIMATOR", "msckf")
CONFIG = json.loads(os.environ.get("VIO_GYM_EXAMPLE_CONFIG", "{}"))
SEQUENCE = json.loads(os.environ.get("VIO_GYM_EXAMPLE_SEQUENCE", '{"duration": 10}'))
MAX_ANGLE = float(os.environ.get("VIO_GYM_EXAMPLE_MAX_ANGLE", "0.8"))
MAX_BIAS = float(os.environ.get("VIO_GYM_EXAMPLE_MAX_BIAS", "0.2"))


@estimator_settings(max_examples=int(os.environ.get("VIO_GYM_EXAMPLE_EXAMPLES", "20")))
@given(
    stack=vst.perturbations(
        vst.extrinsic_rotation(max_angle=MAX_ANGLE),
        vst.imu_bias("accel", max_magnitude=MAX_BIAS),
    ),
    seed=vst.seeds(2),
)
def test_tracks_under_small_extrinsic_and_bias_errors(stack, seed):
    assert_tracks(ESTIMATOR, "synthetic/tunnel", stack, max_rmse=0.3, min_coverage=1.0, seed=seed,
                  estimator_config=CONFIG, sequence_options=SEQUENCE)


def test_tracks_unperturbed(vio_run_cache):
    trial = assert_tracks(ESTIMATOR, "synthetic/tunnel", [], max_rmse=0.3, estimator_config=CONFIG,
                          sequence_options=SEQUENCE)
    assert trial.coverage == 1.0
