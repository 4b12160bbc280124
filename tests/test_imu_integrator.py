"""The mean-state IMU integrator (vio_gym.imu) against closed-form motions and the tunnel."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.data import open_sequence
from vio_gym.errors import VioGymError
from vio_gym.geometry import GRAVITY_W, rotation_angle, so3_exp
from vio_gym.imu import ImuState, dead_reckon, integrate, integrate_states


def _rest(t0=0.0):
    return ImuState(t=t0, R=np.eye(3), p=np.zeros(3), v=np.zeros(3))


def _rows(t, w, a):
    t = np.asarray(t, dtype=float)
    return np.column_stack([t, np.broadcast_to(w, (len(t), 3)), np.broadcast_to(a, (len(t), 3))])


@pytest.mark.parametrize("method", ["rk4", "midpoint", "euler"])
def test_standing_still_stays_put(method):
    rows = _rows(np.arange(0, 2.0001, 0.005), [0, 0, 0], -GRAVITY_W)
    s = integrate(_rest(), rows, method=method)
    assert s.t == pytest.approx(2.0)
    assert np.abs(s.p).max() < 1e-12 and np.abs(s.v).max() < 1e-12


def test_free_fall_follows_half_g_t_squared():
    rows = _rows(np.arange(0, 1.0001, 0.01), [0, 0, 0], [0, 0, 0])
    s = integrate(_rest(), rows)
    np.testing.assert_allclose(s.p, 0.5 * GRAVITY_W * 1.0**2, atol=1e-12)
    np.testing.assert_allclose(s.v, GRAVITY_W, atol=1e-12)


def test_constant_rate_rotation_is_exact_on_so3():
    w = np.array([0.3, -0.2, 0.5])
    rows = _rows(np.arange(0, 3.0001, 0.005), w, -GRAVITY_W)
    s = integrate(_rest(), rows)
    assert rotation_angle(s.R.T @ so3_exp(w * 3.0)) < 1e-12
    assert abs(np.linalg.det(s.R) - 1) < 1e-12


def test_uniform_circle_with_yaw_rate():
    # body on a circle of radius r, always facing along the velocity: w = [0,0,om],
    # specific force = centripetal accel toward the centre (body -y... +y for CCW) + g up
    r, om = 2.0, 0.8
    t = np.arange(0, 5.0001, 0.005)
    rows = _rows(t, [0, 0, om], [0.0, r * om * om, 9.81])
    s0 = ImuState(t=0.0, R=np.eye(3), p=np.array([0.0, -r, 0.0]), v=np.array([r * om, 0, 0]))
    s = integrate(s0, rows)
    want = np.array([r * np.sin(om * 5.0), -r * np.cos(om * 5.0), 0.0])
    assert np.linalg.norm(s.p - want) < 1e-6
    s_mid = integrate(s0, rows, method="midpoint")
    assert np.linalg.norm(s_mid.p - want) > np.linalg.norm(s.p - want)


def test_biases_are_removed_before_integration():
    rng = np.random.default_rng(1)
    t = np.arange(0, 2.0001, 0.005)
    w = 0.2 * np.sin(np.outer(t, [1.0, 2.0, 3.0]))
    a = np.column_stack([np.sin(t), np.cos(t), 9.81 + 0 * t])
    bg, ba = rng.normal(0, 0.01, 3), rng.normal(0, 0.1, 3)
    clean = np.column_stack([t, w, a])
    biased = np.column_stack([t, w + bg, a + ba])
    s_clean = integrate(_rest(), clean)
    s_biased = integrate(_rest(), biased, bias_gyro=bg, bias_accel=ba)
    np.testing.assert_allclose(s_biased.p, s_clean.p, atol=1e-12)
    assert rotation_angle(s_biased.R.T @ s_clean.R) < 1e-12


def test_t_end_between_samples_and_split_integration_agree():
    t = np.arange(0, 2.0001, 0.005)
    rows = np.column_stack([t, 0.3 * np.sin(t), 0.2 * np.cos(2 * t), 0.1 + 0 * t,
                            np.sin(3 * t), 0.5 + 0 * t, 9.81 + np.cos(t)])
    whole = integrate(_rest(), rows, t_end=1.2525)
    assert whole.t == pytest.approx(1.2525)
    first = integrate(_rest(), rows, t_end=0.7)
    second = integrate(first, rows, t_end=1.2525)
    assert np.linalg.norm(second.p - whole.p) < 1e-7
    assert rotation_angle(second.R.T @ whole.R) < 1e-8


def test_states_at_every_row():
    rows = _rows(np.arange(0, 1.0001, 0.1), [0, 0, 0], [1.0, 0, 9.81])
    t, R, p, v = integrate_states(_rest(), rows)
    assert t.shape == (11,) and R.shape == (11, 3, 3)
    np.testing.assert_allclose(p[:, 0], 0.5 * t**2, atol=1e-12)
    np.testing.assert_allclose(v[:, 0], t, atol=1e-12)


@pytest.mark.parametrize(
    "rows",
    [np.zeros((3, 6)), np.array([[0, 0, 0, 0, 0, 0, np.nan], [1, 0, 0, 0, 0, 0, 0]]),
     np.array([[1.0, 0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0, 0]])],
    ids=["shape", "nan", "backwards"],
)
def test_bad_rows_raise(rows):
    with pytest.raises(VioGymError):
        integrate(_rest(), rows)


def test_unknown_method_raises():
    with pytest.raises(VioGymError, match="method"):
        integrate(_rest(), _rows([0.0, 1.0], [0, 0, 0], [0, 0, 0]), method="rk45")


def test_noise_free_tunnel_imu_reproduces_ground_truth_over_10s():
    """Physics is consistent: < 1 mm and < 0.01 deg after 10 s of dead reckoning."""
    seq = open_sequence("synthetic/tunnel", seed=0, duration=10.0, imu_noise=False, imu_bias=False)
    gt = seq.ground_truth
    traj = dead_reckon(seq.state(0.0), seq.imu)
    assert np.array_equal(traj.t, gt.t)
    pos_err = np.linalg.norm(traj.positions - gt.positions, axis=1)
    rot_err = np.rad2deg((traj.rotations.inv() * gt.rotations).magnitude())
    assert traj.t[-1] == pytest.approx(10.0)
    assert pos_err.max() < 1e-3, pos_err.max()
    assert rot_err.max() < 0.01, rot_err.max()
    # the motion is not trivial: it walked several metres with a gait
    assert gt.path_length() > 5.0


def test_noisy_imu_drifts_but_bias_corrected_integration_helps():
    seq = open_sequence("synthetic/tunnel", seed=0, duration=5.0, imu_noise=False)
    gt = seq.ground_truth
    biased = dead_reckon(seq.state(0.0), seq.imu)
    fixed = dead_reckon(seq.state(0.0), seq.imu, bias_gyro=seq.gyro_bias[0], bias_accel=seq.accel_bias[0])
    err_b = np.linalg.norm(biased.positions[-1] - gt.positions[-1])
    err_f = np.linalg.norm(fixed.positions[-1] - gt.positions[-1])
    assert err_b > 0.05 and err_f < 1e-3
