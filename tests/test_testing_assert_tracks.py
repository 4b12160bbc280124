"""assert_tracks and a hypothesis test of the scripted estimator, written like examples/test_my_estimator.py."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from search_helpers import BOUNDS, SCRIPTED, SEQUENCE
from vio_gym_adapters.baselines import GroundTruthReplay

from vio_gym.env import VioEnv
from vio_gym.testing import DEFAULT_CACHE, TrackingError, assert_tracks, estimator_settings
from vio_gym.testing import strategies as vst


def test_a_tracking_run_passes_and_returns_its_trial():
    trial = assert_tracks("gt_replay", "synthetic/tunnel", {"name": "FocalLengthError", "scale": 1.05},
                          max_rmse=0.01, sequence_options={"duration": 2.0})
    assert trial.passed and trial.coverage == 1.0 and trial.rmse < 1e-9
    assert trial.perturbations == ({"name": "FocalLengthError", "scale": 1.05},)


def test_the_failure_message_says_what_happened_and_how_to_reproduce_it():
    stack = [{"name": "ExtrinsicRotationError", "angle": "0.8 deg", "axis": "seed"}]
    with pytest.raises(TrackingError) as info:
        assert_tracks(SCRIPTED, "synthetic/tunnel", stack, max_rmse=0.3, seed=1,
                      estimator_config=BOUNDS, sequence_options=SEQUENCE)
    msg = str(info.value)
    assert "did not track under 1 perturbation (seed 1)" in msg
    assert "failure at 1.500 s: lost" in msg and "coverage 0.765 < min_coverage 1" in msg
    assert "ATE RMSE" in msg and "penalised RMSE" in msg
    line = next(ln for ln in msg.splitlines() if ln.strip().startswith("perturbations = "))
    spec = json.loads(line.split("=", 1)[1])
    assert spec == [{"name": "ExtrinsicRotationError", "angle": 0.8, "axis": "seed"}]  # canonical units
    hits = DEFAULT_CACHE.hits
    with pytest.raises(TrackingError) as again:  # the printed spec reproduces it (from the cache)
        assert_tracks(SCRIPTED, "synthetic/tunnel", spec, max_rmse=0.3, seed=1,
                      estimator_config=BOUNDS, sequence_options=SEQUENCE)
    assert again.value.trial == info.value.trial and DEFAULT_CACHE.hits == hits + 1


def test_an_ate_bound_is_checked_on_a_run_that_does_not_fail():
    with pytest.raises(TrackingError, match=r"ate_rmse 0\.0\d+ m > max_rmse 0\.001 m"):
        assert_tracks("gt_replay", "synthetic/tunnel", [], max_rmse=0.001, seed=0,
                      estimator_config={"position_noise": 0.05}, sequence_options={"duration": 2.0})


def test_estimator_classes_and_environment_factories_work_too():
    trial = assert_tracks(GroundTruthReplay, lambda: VioEnv("synthetic/tunnel", sequence_options={"duration": 2.0}),
                          [{"name": "ImuBias", "magnitude": 0.3}], max_rmse=1e-6)
    assert trial.passed and trial.run_id is None


def _property(max_angle: float, max_bias: float):
    """A user's test, as in examples/test_my_estimator.py."""
    @estimator_settings(max_examples=20, database=None, derandomize=True)
    @given(stack=vst.perturbations(vst.extrinsic_rotation(max_angle=max_angle),
                                   vst.imu_bias("accel", max_magnitude=max_bias)),
           seed=vst.seeds(2))
    def test_tracks(stack, seed):
        assert_tracks(SCRIPTED, "synthetic/tunnel", stack, max_rmse=0.3, min_coverage=1.0, seed=seed,
                      estimator_config=BOUNDS, sequence_options=SEQUENCE)

    return test_tracks


def test_hypothesis_shrinks_a_failure_of_the_scripted_estimator_to_the_boundary():
    with pytest.raises(TrackingError) as info:
        _property(max_angle=0.8, max_bias=0.2)()
    (entry,) = info.value.trial.perturbations
    assert entry["name"] == "ExtrinsicRotationError"
    assert 0.7 <= abs(entry["angle"]) <= 0.71 + 1e-9  # the smallest failing grid point
    assert info.value.trial.seed == 0


def test_hypothesis_shrinks_a_bias_failure_to_the_boundary():
    with pytest.raises(TrackingError) as info:
        _property(max_angle=0.6, max_bias=0.3)()
    (entry,) = info.value.trial.perturbations
    assert entry["name"] == "ImuBias" and 0.249 <= entry["magnitude"] <= 0.251


def test_the_same_property_passes_inside_the_bounds():
    _property(max_angle=0.6, max_bias=0.2)()
