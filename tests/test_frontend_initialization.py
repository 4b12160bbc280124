"""The shared initialiser finds gravity, gyro bias and velocity, static and moving."""

from __future__ import annotations

import numpy as np
import pytest
from test_msckf_filter import Sim
from vio_gym_adapters.frontend import FrameFeatures
from vio_gym_adapters.initialization import Initializer, InitializerConfig

from vio_gym.geometry import GRAVITY_W, inv_T, so3_exp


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


def _run_initializer(sim, init, features=None, imu=None, until=None):
    """Feed the simulation frame by frame; the first state returned (or None)."""
    features = features or sim.features
    t_prev = -1.0
    for k, t in enumerate(sim.t_cam):
        rows = sim.imu_between(t_prev, t) if imu is None else imu[(imu[:, 0] > t_prev + 1e-9) & (imu[:, 0] <= t + 1e-9)]
        init.add_imu(rows)
        t_prev = t
        state = init.add_frame(t, features(k))
        if state is not None or (until is not None and t >= until):
            return state
    return None


def test_moving_initialisation_estimates_a_large_gyro_bias():
    """A gyro bias of 0.08 rad/s (EuRoC's MAV has one that size about z) rotates every
    bearing by ~5 deg over the window: the alignment refines it with velocity and gravity."""
    sim = Sim(duration=2.0, seed=3)
    bias = np.array([-0.002, 0.021, 0.078])
    imu = sim.imu.copy()
    imu[:, 1:4] += bias
    state = _run_initializer(sim, Initializer(sim.calib), imu=imu)
    assert state is not None and not state.static
    R_true, _ = sim.pose(state.t)
    np.testing.assert_allclose(state.bias_gyro, bias + sim.bg[0], atol=3e-3)
    assert _angle_deg(state.R_W_B.T @ GRAVITY_W, R_true.T @ GRAVITY_W) < 1.0
    v_body, v_body_true = state.R_W_B.T @ state.v_W_B, R_true.T @ sim.velocity(state.t)
    assert np.linalg.norm(v_body - v_body_true) < 0.05, (v_body, v_body_true)


class _Occluded:
    """The simulation's features plus an object carried in front of the cameras (2 m,
    fixed in the camera frame) whose texture scrolls 20 px per frame along +u: more
    features than the scene, all moving together (the paper's dynamic occluder)."""

    def __init__(self, sim, n=180, depth=2.0, scroll_px=20.0, life=10):
        self.sim, self.depth, self.scroll, self.life = sim, depth, scroll_px / 350.0, life
        rng = np.random.default_rng(7)
        self.xy = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.35, 0.35, n)])
        self.T_C1_C0 = inv_T(sim.calib.T_C0_C1)

    def __call__(self, k):
        f = self.sim.features(k)
        n = len(self.xy)
        # a feature lives for ``life`` frames, then the texture brings a new one (new id)
        age = k % self.life
        ids = 10**6 + 1000 * (k // self.life) + np.arange(n)
        x0 = self.xy + [self.scroll * age, 0.0]
        P0 = np.column_stack([x0 * self.depth, np.full(n, self.depth)])
        P1 = P0 @ self.T_C1_C0[:3, :3].T + self.T_C1_C0[:3, 3]
        x1 = P1[:, :2] / P1[:, 2:]
        uv0, uv1 = x0 * 350.0 + [360, 270], x1 * 350.0 + [360, 270]
        return FrameFeatures(f.t, np.concatenate([f.ids, ids]), np.vstack([f.xy0, x0]), np.vstack([f.xy1, x1]),
                             np.concatenate([f.stereo, np.ones(n, bool)]), np.vstack([f.uv0, uv0]),
                             np.vstack([f.uv1, uv1]), np.concatenate([f.age, np.full(n, age + 1)]))


def test_moving_initialisation_ignores_an_object_that_outnumbers_the_scene():
    sim = Sim(duration=2.0, seed=3)
    occluded = _Occluded(sim)
    assert len(occluded(10).ids) > 2 * len(sim.features(10).ids)  # the object is the majority
    init = Initializer(sim.calib)
    state = _run_initializer(sim, init, features=occluded)
    assert state is not None and not state.static
    R_true, _ = sim.pose(state.t)
    assert _angle_deg(state.R_W_B.T @ GRAVITY_W, R_true.T @ GRAVITY_W) < 1.0
    v_body, v_body_true = state.R_W_B.T @ state.v_W_B, R_true.T @ sim.velocity(state.t)
    assert np.linalg.norm(v_body - v_body_true) < 0.05, (v_body, v_body_true)
    used, usable = init.last_inliers
    assert used < 0.5 * usable  # the scene was the minority of the usable tracks


def test_a_never_initialising_run_backs_off_to_one_attempt_per_second():
    """Accelerometer bias 10 m/s^2: every window's gravity is wrong, nothing initialises.
    The moving alignment is then tried with an exponential back-off, up to once per
    second of data: at least 15 frames per attempt over 20 s, still trying every second."""
    sim = Sim(duration=20.0, seed=5, n_landmarks=6000)
    imu = sim.imu.copy()
    imu[:, 4:7] += [10.0, 0.0, 0.0]
    init = Initializer(sim.calib)
    assert _run_initializer(sim, init, imu=imu) is None
    assert init.frames == len(sim.t_cam)
    assert init.attempts >= 18  # one per second after the back-off has grown
    assert init.frames / init.attempts >= 15.0, (init.frames, init.attempts)


def test_a_vibrating_rig_at_rest_is_found_static_by_the_image():
    """Rotors idling: the IMU spreads 1 m/s^2 and 0.05 rad/s, the image stays still. The
    standstill is decided by the image; the mean rate is the gyro bias."""
    sim = Sim(duration=1.5, seed=0, speed=0.0)
    R_true = so3_exp([0.1, -0.05, 0.7])
    n = len(sim.t_imu)
    t = sim.t_imu
    bg = np.array([-0.002, 0.021, 0.078])
    vib = np.column_stack([np.sin(2 * np.pi * 97 * t), np.sin(2 * np.pi * 113 * t + 1), np.sin(2 * np.pi * 89 * t + 2)])
    imu = np.column_stack([t, bg + 0.07 * vib, R_true.T @ (-GRAVITY_W) + 1.4 * vib[:, ::-1]])
    feats = FrameFeatures(0.0, np.arange(50), np.zeros((50, 2)), np.zeros((50, 2)), np.ones(50, bool),
                          np.full((50, 2), 100.0), np.full((50, 2), 90.0), np.ones(50, np.int64))
    init = Initializer(sim.calib)
    state = _run_initializer(sim, init, features=lambda k: feats, imu=imu)
    assert state is not None and state.static and state.t <= 1.1
    assert init.attempts == 0
    np.testing.assert_allclose(state.bias_gyro, bg, atol=2e-3)
    assert _angle_deg(state.R_W_B.T @ GRAVITY_W, R_true.T @ GRAVITY_W) < 0.5
    assert n == len(imu)


@pytest.mark.filterwarnings("ignore:.*rows name an image that is not in data")  # the corpus quirk (test_data_euroc_real)
def test_real_euroc_start_initialises_static_with_its_gyro_bias(shared_data):
    """EuRoC V1_01: the MAV stands on the ground with its rotors turning (accelerometer
    spread ~1 m/s^2, more than a still IMU): the image decides, at 1.0 s, and the gyro
    bias is the mean rate of the standstill (~0.08 rad/s about z)."""
    from vio_gym_adapters.frontend import StereoTracker

    from vio_gym.data import open_sequence

    seq = open_sequence(f"euroc:{shared_data / 'euroc_v1_01_micro'}")
    tracker, init = StereoTracker(seq.calibration), Initializer(seq.calibration)
    t0 = seq.frame_times[0]
    state = None
    for i, t in enumerate(seq.frame_times):
        init.add_imu(seq.imu_between(t - 0.05 if i == 0 else seq.frame_times[i - 1], t))
        state = init.add_frame(t, tracker.track(t, *seq.images(i)))
        if state is not None:
            break
    assert state is not None and state.static
    assert state.t - t0 <= 1.05
    whole = seq.imu_between(t0, seq.frame_times[-1])
    np.testing.assert_allclose(state.bias_gyro, whole[:, 1:4].mean(axis=0), atol=2e-3)
    assert abs(state.bias_gyro[2] - 0.078) < 0.005
