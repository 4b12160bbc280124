"""The MSCKF core on a feature-level simulation: exact motion, IMU with the believed noise,
landmarks seen by a stereo rig with 1 px noise. Accuracy, consistency (NEES), standstill,
and the unit pieces (propagation Jacobian, triangulation, nullspace projection)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2
from vio_gym_adapters.frontend import FrameFeatures
from vio_gym_adapters.initialization import InitialState
from vio_gym_adapters.msckf import Msckf, MsckfConfig
from vio_gym_adapters.msckf.propagator import Propagator
from vio_gym_adapters.msckf.state import State
from vio_gym_adapters.msckf.triangulation import triangulate

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.geometry import GRAVITY_W, inv_T, make_T, so3_exp, so3_log
from vio_gym.imu import ImuState, integrate

W, H, F = 720, 540, 350.0
IMU_RATE, CAM_RATE = 200.0, 20.0
PIXEL_SIGMA = 1.0


def rig() -> Calibration:
    # camera looking along body +x (OpenCV: z forward, x right, y down)
    R_B_C = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T_B_C0 = make_T(R_B_C, [0.05, 0.055, 0.0])
    T_B_C1 = make_T(R_B_C, [0.05, -0.055, 0.0])
    K = (F, F, W / 2, H / 2)
    cams = (CameraCalibration(W, H, K, T_B_C=T_B_C0, name="cam0"),
            CameraCalibration(W, H, K, T_B_C=T_B_C1, name="cam1"))
    imu = ImuCalibration(IMU_RATE, 1.7e-4, 1.9e-5, 2.0e-3, 3.0e-3)
    return Calibration(cameras=cams, imu=imu)


def _rotvec(t):
    return np.stack([0.03 * np.sin(2 * np.pi * 2.0 * t), 0.02 * np.sin(2 * np.pi * 2.0 * t + 1),
                     0.25 * np.sin(0.2 * t) + 0.05 * np.sin(1.3 * t)], axis=-1)


def _position(t, speed):
    return np.stack([speed * t + 0.02 * np.sin(3 * t), 0.6 * np.sin(0.2 * t) + 0.012 * np.sin(2 * np.pi * 2 * t),
                     0.01 * np.sin(2 * np.pi * 4.0 * t)], axis=-1)


class Sim:
    """Smooth walking-like motion through a field of landmarks, sensors from it."""

    def __init__(self, duration: float, seed: int, speed: float = 0.8, n_landmarks: int = 4000):
        self.rng = np.random.default_rng(seed)
        self.calib = rig()
        self.speed = speed
        self.duration = duration
        # landmarks on a tunnel wall of radius ~2.5 m around the path
        s = self.rng.uniform(-5.0, speed * duration + 15.0, n_landmarks)
        ang = self.rng.uniform(0, 2 * np.pi, n_landmarks)
        r = self.rng.uniform(2.0, 3.0, n_landmarks)
        centre = _position(np.clip(s / max(speed, 1e-6), 0, None), speed) if speed > 0 else np.zeros((n_landmarks, 3))
        self.landmarks = np.column_stack([s, centre[:, 1] + r * np.cos(ang), r * np.sin(ang)])
        self.t_imu = np.arange(0.0, duration + 1e-9, 1.0 / IMU_RATE)
        self.t_cam = np.arange(0.0, duration + 1e-9, 1.0 / CAM_RATE)
        self.imu = self._imu()

    def pose(self, t):
        return so3_exp(_rotvec(t)), _position(t, self.speed)

    def velocity(self, t, h=1e-4):
        return (_position(t + h, self.speed) - _position(t - h, self.speed)) / (2 * h)

    def _imu(self):
        t, h = self.t_imu, 1e-4
        R = so3_exp(_rotvec(t))
        Rm, Rp = so3_exp(_rotvec(t - h)), so3_exp(_rotvec(t + h))
        w = so3_log(np.swapaxes(Rm, 1, 2) @ Rp) / (2 * h)
        acc_w = (_position(t + h, self.speed) - 2 * _position(t, self.speed) + _position(t - h, self.speed)) / h**2
        f = np.einsum("nji,nj->ni", R, acc_w - GRAVITY_W)
        imu = self.calib.imu
        dt = 1.0 / IMU_RATE
        n = len(t)
        self.bg = 0.002 * self.rng.standard_normal(3) + np.cumsum(
            imu.gyro_random_walk * np.sqrt(dt) * self.rng.standard_normal((n, 3)), axis=0)
        self.ba = 0.03 * self.rng.standard_normal(3) + np.cumsum(
            imu.accel_random_walk * np.sqrt(dt) * self.rng.standard_normal((n, 3)), axis=0)
        wn = w + self.bg + imu.gyro_noise_density / np.sqrt(dt) * self.rng.standard_normal((n, 3))
        fn = f + self.ba + imu.accel_noise_density / np.sqrt(dt) * self.rng.standard_normal((n, 3))
        return np.column_stack([t, wn, fn])

    def features(self, k: int) -> FrameFeatures:
        t = self.t_cam[k]
        R, p = self.pose(t)
        T_W_B = make_T(R, p)
        xys, vis = [], []
        for cam in self.calib.cameras:
            T_C_W = inv_T(T_W_B @ cam.T_B_C)
            P = self.landmarks @ T_C_W[:3, :3].T + T_C_W[:3, 3]
            uv, ok = cam.project(P)
            ok &= (P[:, 2] > 0.3) & (P[:, 2] < 15.0)
            xy = P[:, :2] / np.where(P[:, 2:3] > 1e-3, P[:, 2:3], 1.0)
            xy = xy + PIXEL_SIGMA / F * self.rng.standard_normal(xy.shape)
            xys.append(xy)
            vis.append(ok)
        ids = np.flatnonzero(vis[0])
        # keep the front-end's budget: the 150 lowest ids visible (tracks live on)
        ids = ids[:150]
        stereo = vis[1][ids]
        xy1 = np.where(stereo[:, None], xys[1][ids], np.nan)
        uv0 = xys[0][ids] * F + [W / 2, H / 2]
        uv1 = xy1 * F + [W / 2, H / 2]
        return FrameFeatures(float(t), ids.astype(np.int64), xys[0][ids], xy1, stereo, uv0, uv1,
                             np.ones(len(ids), np.int64))

    def imu_between(self, t0, t1):
        m = (self.imu[:, 0] > t0 + 1e-9) & (self.imu[:, 0] <= t1 + 1e-9)
        return self.imu[m]

    def true_initial_state(self) -> InitialState:
        R, p = self.pose(0.0)
        return InitialState(0.0, R, p, self.velocity(0.0), self.bg[0], self.ba[0], static=False)


def run_sim(sim: Sim, config: MsckfConfig | None = None):
    # the simulation's measurement noise is white with PIXEL_SIGMA: believe exactly that
    est = Msckf(config or MsckfConfig(pixel_noise=PIXEL_SIGMA))
    est.reset(sim.calib)
    est.initialize(sim.true_initial_state())
    errs, nees, pos_est, pos_true = [], [], [], []
    t_prev = -1.0
    for k, t in enumerate(sim.t_cam):
        e = est.step_features(t, sim.imu_between(t_prev, t), sim.features(k))
        t_prev = t
        assert e.status == 0, f"frame {k}: status {e.status}"
        s = est.state
        R_true, p_true = sim.pose(t)
        d = np.concatenate([so3_log(s.R.T @ R_true), p_true - s.p])
        errs.append(d)
        nees.append(float(d @ np.linalg.solve(s.pose_covariance(), d)))
        pos_est.append(s.p.copy())
        pos_true.append(p_true)
    return np.array(errs), np.array(nees), np.array(pos_est), np.array(pos_true), est


@pytest.fixture(scope="module")
def moving_run():
    return run_sim(Sim(duration=15.0, seed=1))


def test_msckf_tracks_the_simulated_walk_within_half_a_percent(moving_run):
    errs, _, pe, pt, _ = moving_run
    path = np.sum(np.linalg.norm(np.diff(pt, axis=0), axis=1))
    rmse = np.sqrt(np.mean(np.sum((pe - pt) ** 2, axis=1)))  # no alignment: started at truth
    assert path > 11.0
    assert rmse < 0.005 * path, f"RMSE {rmse:.3f} m over {path:.1f} m"


def test_msckf_nees_stays_within_its_95_percent_bounds(moving_run):
    """Pose NEES (6 dof) per frame ~ chi2(6) if consistent: two-sided 95 % interval
    [1.24, 14.45]; 'most of the run' = at least 80 % of frames inside, and the average
    below the upper bound."""
    _, nees, *_ = moving_run
    lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
    inside = np.mean((nees[20:] >= lo) & (nees[20:] <= hi))
    assert inside >= 0.8, f"{inside:.0%} inside [{lo:.2f}, {hi:.2f}], mean NEES {nees.mean():.1f}"
    assert nees[20:].mean() < hi


def test_msckf_diagnostics_report_the_update_information(moving_run):
    *_, est = moving_run
    d = est.diagnostics()
    n_clones = len(est.state.clones) + 1  # the update ran before the oldest was marginalised
    assert d["info_dim"] == 15 + 6 * n_clones
    # global position and yaw are unobservable: at most 6 n - 4 directions informed
    assert 6 * n_clones - 10 <= d["info_rank"] <= 6 * n_clones - 4
    assert d["hessian_min_eig"] > 0
    assert np.isfinite(d["jacobian_cond"]) and d["jacobian_cond"] > 1


def test_standstill_ten_seconds_drifts_less_than_two_centimetres():
    sim = Sim(duration=10.0, seed=2, speed=0.0)
    sim_pose = sim.pose

    def still(t):
        R, p = sim_pose(0.0)
        return R, p

    # a rig standing still: rebuild the IMU for a constant pose
    sim.pose = still
    R0, p0 = still(0.0)
    n = len(sim.t_imu)
    f = R0.T @ (-GRAVITY_W)
    imu = sim.calib.imu
    dt = 1.0 / IMU_RATE
    rng = np.random.default_rng(3)
    sim.bg = np.tile(0.002 * rng.standard_normal(3), (n, 1))
    sim.ba = np.tile(0.03 * rng.standard_normal(3), (n, 1))
    sim.imu = np.column_stack([
        sim.t_imu,
        sim.bg + imu.gyro_noise_density / np.sqrt(dt) * rng.standard_normal((n, 3)),
        f + sim.ba + imu.accel_noise_density / np.sqrt(dt) * rng.standard_normal((n, 3)),
    ])
    sim.velocity = lambda t: np.zeros(3)
    errs, nees, pe, pt, _ = run_sim(sim)
    drift = np.linalg.norm(pe[-1] - pt[-1])
    assert np.max(np.linalg.norm(pe - pt, axis=1)) < 0.02, f"final drift {drift:.4f} m"


# -- unit pieces ----------------------------------------------------------------------------
def test_propagation_jacobian_matches_finite_differences():
    """Phi of the error state equals the numerical derivative of the integrated mean."""
    sim = Sim(duration=1.0, seed=4)
    prop = Propagator(sim.calib.imu)
    rows = sim.imu[:21]
    R0, p0 = sim.pose(0.0)
    v0, bg, ba = sim.velocity(0.0), np.array([0.01, -0.02, 0.005]), np.array([0.05, 0.0, -0.03])

    def run(dx):
        R = R0 @ so3_exp(dx[0:3])
        s = integrate(ImuState(0.0, R, p0 + dx[3:6], v0 + dx[6:9]), rows, t_end=rows[-1, 0],
                      bias_gyro=bg + dx[9:12], bias_accel=ba + dx[12:15])
        return s

    ref = run(np.zeros(15))
    from vio_gym.imu import integrate_states

    _, Rs, _, _ = integrate_states(ImuState(0.0, R0, p0, v0), rows, bias_gyro=bg, bias_accel=ba)
    Phi, Q = prop.transition(rows, Rs, bg, ba)
    num = np.zeros((9, 15))
    eps = 1e-6
    for j in range(15):
        d = np.zeros(15)
        d[j] = eps
        s = run(d)
        num[:, j] = np.concatenate([so3_log(ref.R.T @ s.R), s.p - ref.p, s.v - ref.v]) / eps
    np.testing.assert_allclose(Phi[:9], num, atol=2e-3 * np.abs(num).max())
    assert np.all(np.linalg.eigvalsh(Q) > -1e-15)


def _views(pts, rng, noise):
    R_CW, t_CW, z, starts = [], [], [], []
    for p in pts:
        starts.append(len(z))
        for k in range(4):
            R = so3_exp(0.05 * rng.standard_normal(3))
            t = np.array([0.1 * k, 0.0, 0.05 * k])
            for b in (0.0, -0.11):
                P = R @ p + t + [b, 0, 0]
                R_CW.append(R)
                t_CW.append(t + [b, 0, 0])
                z.append(P[:2] / P[2] + noise * rng.standard_normal(2) / F)
    return np.array(R_CW), np.array(t_CW), np.array(z), np.array(starts)


def test_triangulation_recovers_points_from_stereo_views():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-2, -1, 3], [2, 1, 8], (50, 3))
    exact = triangulate(*_views(pts, rng, 0.0), max_rms=3 / F)
    assert exact.valid.all()
    np.testing.assert_allclose(exact.p_W, pts, atol=1e-8)
    noisy = triangulate(*_views(pts, rng, 1.0), max_rms=3 / F)
    assert noisy.valid.all()
    # 1 px over a 0.3 m x 0.11 m baseline at 3-8 m: a few percent of depth
    assert np.median(np.linalg.norm(noisy.p_W - pts, axis=1) / pts[:, 2]) < 0.06


def test_nullspace_projection_removes_the_feature_from_the_residual():
    """A feature's error does not change the projected residual: N^T H_f = 0."""
    rng = np.random.default_rng(1)
    H_f = rng.standard_normal((12, 3))
    Q, _ = np.linalg.qr(H_f, mode="complete")
    N = Q[:, 3:]
    np.testing.assert_allclose(N.T @ H_f, 0, atol=1e-12)
    np.testing.assert_allclose(N.T @ N, np.eye(9), atol=1e-12)


def test_clone_augmentation_copies_the_pose_covariance():
    P = np.diag(np.arange(1.0, 16.0))
    s = State(0.0, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), P)
    s.augment(0)
    assert s.P.shape == (21, 21)
    np.testing.assert_allclose(s.P[15:, 15:], np.diag(np.arange(1.0, 7.0)))
    np.testing.assert_allclose(s.P[15:, :6], np.diag(np.arange(1.0, 7.0)))
    s.augment(1)
    s.marginalize(0)
    assert s.P.shape == (21, 21) and [c.frame for c in s.clones] == [1]


def _unobservable(R, p, v):
    """The four directions a VIO cannot observe, in the IMU error state (15, 4): global
    position (3) and yaw about gravity, for the local attitude error R = R_hat Exp(dtheta)."""
    g = np.array([0.0, 0.0, 1.0])
    N = np.zeros((15, 4))
    N[3:6, :3] = np.eye(3)
    N[0:3, 3] = R.T @ g
    N[3:6, 3] = -np.cross(p, g)
    N[6:9, 3] = -np.cross(v, g)
    return N


def test_first_estimate_propagation_keeps_position_and_yaw_unobservable():
    """FEJ: the transition maps the unobservable directions at the first estimate onto
    those at the propagated state exactly (Phi N_k = N_k+1), although an update has moved
    the estimate since; the plain sampled Jacobian at the updated estimate does not."""
    sim = Sim(duration=1.0, seed=2)
    init = sim.true_initial_state()
    results = {}
    for fej in (True, False):
        state = State(t=0.0, R=init.R_W_B.copy(), p=init.p_W_B.copy(), v=init.v_W_B.copy(),
                      bg=init.bias_gyro.copy(), ba=init.bias_accel.copy(), P=np.eye(15) * 1e-4)
        # an update after propagation moved the estimate off its first estimate
        state.R = state.R @ so3_exp([0.01, -0.02, 0.015])
        state.p = state.p + [0.03, -0.01, 0.02]
        state.v = state.v + [0.05, 0.02, -0.04]
        N_k = _unobservable(state.R_fej, state.p_fej, state.v_fej)
        (R, p, v), Phi, _ = Propagator(sim.calib.imu, fej=fej).frame_transition(
            state, sim.imu_between(-1.0, 0.1), 0.05)
        results[fej] = np.abs(Phi @ N_k - _unobservable(R, p, v)).max()
    assert results[True] < 1e-9, results
    assert results[False] > 1e-3, results


def test_first_estimate_jacobians_keep_the_filter_consistent_over_30_s():
    """Pose NEES over 30 s of the simulated walk (1 px white noise, believed exactly):
    with FEJ it averages chi2(6)'s mean and stays inside the 95 % bounds."""
    sim = Sim(duration=30.0, seed=1, n_landmarks=9000)
    _, nees, *_ = run_sim(sim, MsckfConfig(pixel_noise=PIXEL_SIGMA, fej=True))
    lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
    inside = np.mean((nees[20:] >= lo) & (nees[20:] <= hi))
    assert inside >= 0.95, inside
    assert 4.0 < nees[20:].mean() < 8.0, nees[20:].mean()
