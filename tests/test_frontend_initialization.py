"""The shared initialiser finds gravity, gyro bias and velocity, static and moving."""

from __future__ import annotations

import numpy as np
from test_msckf_filter import Sim
from vio_gym_adapters.frontend import FrameFeatures
from vio_gym_adapters.initialization import Initializer, InitializerConfig

from vio_gym.geometry import GRAVITY_W, so3_exp


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_static_initialisation_levels_the_body_and_finds_the_gyro_bias():
    sim = Sim(duration=1.5, seed=0, speed=0.0)
    R_true = so3_exp([0.1, -0.05, 0.7])
    rng = np.random.default_rng(0)
    n = len(sim.t_imu)
    bg = np.array([0.003, -0.002, 0.001])
    f = R_true.T @ (-GRAVITY_W)
    imu = np.column_stack([sim.t_imu, bg + 0.002 * rng.standard_normal((n, 3)),
                           f + 0.02 * rng.standard_normal((n, 3))])
    feats = FrameFeatures(0.0, np.arange(50), np.zeros((50, 2)), np.zeros((50, 2)), np.ones(50, bool),
                          np.full((50, 2), 100.0), np.full((50, 2), 90.0), np.ones(50, np.int64))
    init = Initializer(sim.calib)
    state = None
    t_prev = -1.0
    for t in sim.t_cam:
        init.add_imu(imu[(imu[:, 0] > t_prev) & (imu[:, 0] <= t)])
        t_prev = t
        state = init.add_frame(t, feats)
        if state is not None:
            break
    assert state is not None and state.static
    assert 0.95 <= state.t <= 1.1
    # gravity seen in the body agrees with the truth to < 0.1 deg; yaw is free
    assert _angle_deg(state.R_W_B.T @ GRAVITY_W, R_true.T @ GRAVITY_W) < 0.1
    np.testing.assert_allclose(state.bias_gyro, bg, atol=5e-4)
    np.testing.assert_allclose(state.v_W_B, 0.0)


def test_moving_stereo_initialisation_finds_gravity_and_velocity():
    sim = Sim(duration=2.0, seed=3)
    init = Initializer(sim.calib, InitializerConfig(window=1.0))
    state = None
    t_prev = -1.0
    for k, t in enumerate(sim.t_cam):
        init.add_imu(sim.imu_between(t_prev, t))
        t_prev = t
        state = init.add_frame(t, sim.features(k))
        if state is not None:
            break
    assert state is not None and not state.static
    R_true, _ = sim.pose(state.t)
    v_true = sim.velocity(state.t)
    assert _angle_deg(state.R_W_B.T @ GRAVITY_W, R_true.T @ GRAVITY_W) < 1.0
    # velocity in the body frame does not depend on the unobservable yaw
    v_body, v_body_true = state.R_W_B.T @ state.v_W_B, R_true.T @ v_true
    assert np.linalg.norm(v_body - v_body_true) < 0.05, (v_body, v_body_true)


def test_moving_rig_is_not_taken_for_a_standstill():
    sim = Sim(duration=1.5, seed=4)
    init = Initializer(sim.calib, InitializerConfig(moving=False))
    t_prev = -1.0
    for k, t in enumerate(sim.t_cam):
        init.add_imu(sim.imu_between(t_prev, t))
        t_prev = t
        assert init.add_frame(t, sim.features(k)) is None
