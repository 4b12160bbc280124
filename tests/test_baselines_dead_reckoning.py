"""dead_reckoning: the honest IMU-only floor calibrates its biases on a standstill start;
dead_reckoning_raw integrates the samples as they come."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.env import VioEnv
from vio_gym.estimators import make_estimator
from vio_gym.geometry import inv_T
from vio_gym.run.episode import run_episode


def _position_errors(env, res) -> np.ndarray:
    """Position error (m) of every OK estimate against the truth, in the truth's world
    (``init="truth"`` starts there: no alignment)."""
    seq = env.unwrapped.sequence
    on = res.online
    truth = seq.ground_truth.interpolate(on.t).T @ inv_T(seq.calibration.T_B_G)
    return np.linalg.norm(on.T[:, :3, 3] - truth[:, :3, 3], axis=1)


@pytest.mark.filterwarnings("ignore:.*rows name an image that is not in data")  # the corpus quirk (test_data_euroc_real)
def test_real_euroc_standstill_calibration_keeps_dead_reckoning_within_half_a_metre(shared_data):
    """EuRoC V1_01's first 4.75 s: the MAV stands with rotors turning. Uncorrected, its
    gyro bias (~0.08 rad/s about z) and accelerometer bias make the IMU drift 13 m; with
    the biases and gravity taken from the first second of standstill the floor stays
    within 0.5 m for the rest of the recording."""
    path = f"euroc:{shared_data / 'euroc_v1_01_micro'}"
    env = VioEnv(path)
    est = make_estimator("dead_reckoning")
    res = run_episode(env, est, seed=0)
    err = _position_errors(env, res)
    assert est.standstill is not None
    assert res.online.t[-1] - res.online.t[0] > 3.5
    assert err.max() < 0.5, err.max()
    assert abs(est.standstill["bias_gyro"][2] - 0.079) < 0.003
    raw_env = VioEnv(path, silent_divergence_fails=False)  # its whole drift, not ended at 1 m
    raw = run_episode(raw_env, make_estimator("dead_reckoning_raw"), seed=0)
    assert _position_errors(raw_env, raw).max() > 5.0  # the uncorrected one is kept as it was


def test_standstill_calibration_finds_the_synthetic_biases():
    """A tunnel run that stands 2 s before walking: the gyro bias and the accelerometer bias
    along gravity come out of the standstill as drawn by the generator."""
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 1, "duration": 3.0, "standstill": 2.0})
    seq = env.unwrapped.sequence
    est = make_estimator("dead_reckoning")
    res = run_episode(env, est, seed=1)
    assert not res.failed
    s = est.standstill
    assert s is not None and s["t"] == pytest.approx(1.0)
    n = int(1.0 * seq.params.imu_rate)
    bg_true = seq.gyro_bias[:n].mean(axis=0)
    ba_true = seq.accel_bias[:n].mean(axis=0)
    np.testing.assert_allclose(s["bias_gyro"], bg_true, atol=3e-4)
    up = -np.asarray(s["gravity_B"]) / np.linalg.norm(s["gravity_B"])
    assert abs(np.dot(s["bias_accel"], up) - np.dot(ba_true, up)) < 0.01
    assert np.linalg.norm(np.cross(s["bias_accel"], up)) < 1e-9  # only the part along gravity


def test_a_moving_start_is_not_calibrated():
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": 2.0})
    est = make_estimator("dead_reckoning")
    res = run_episode(env, est, seed=0)
    assert est.standstill is None
    assert res.record.status[0] == 0  # OK from the first frame, from the truth
    raw = run_episode(env, make_estimator("dead_reckoning_raw"), seed=0)
    np.testing.assert_allclose(res.online.T, raw.online.T)

