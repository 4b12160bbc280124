"""The sliding-window estimator on a known scene: accuracy, standstill drift, statuses,
diagnostics on degenerate motion, and response to calibration errors."""

from __future__ import annotations

import numpy as np
import sliding_window_scene as scene
from vio_gym_adapters.sliding_window import SlidingWindow, SlidingWindowConfig, hessian_diagnostics

from vio_gym.estimator import Status
from vio_gym.geometry import make_T, so3_exp
from vio_gym.metrics import ate
from vio_gym.trajectory import Trajectory


def _ate(times, estimates, truth, align: str = "se3"):
    ok = np.array([e.status == Status.OK for e in estimates])
    est = Trajectory(times[ok], np.array([e.T_W_B for e in estimates])[ok])
    gt = Trajectory(times, truth)
    return ate(gt, est, align=align).trans.rmse, gt.path_length()


def test_moving_start_tracks_within_half_a_percent_of_path():
    times, out, truth = scene.run(SlidingWindow(), scene.Motion(), 6.0, imu_noise=True)
    statuses = [e.status for e in out]
    assert statuses[0] == Status.NOT_INITIALIZED
    assert Status.LOST not in statuses
    assert statuses[-1] == Status.OK
    rmse, length = _ate(times, out, truth)
    assert rmse < 0.005 * length, (rmse, length)


def test_standstill_ten_seconds_drifts_less_than_2cm():
    times, out, truth = scene.run(SlidingWindow(), scene.Motion(speed=0.0, wobble=0.0), 11.2, imu_noise=True)
    ok = [i for i, e in enumerate(out) if e.status == Status.OK]
    assert times[ok[-1]] - times[ok[0]] >= 10.0
    p = np.array([out[i].T_W_B[:3, 3] for i in ok])
    drift = np.linalg.norm(p - p[0], axis=1).max()
    assert drift < 0.02, drift


def test_reports_lost_when_features_vanish_and_never_a_silent_pose():
    cfg = SlidingWindowConfig(lost_after=0.3)
    times, out, _ = scene.run(SlidingWindow(cfg), scene.Motion(), 5.0, blackout=(2.0, 3.0))
    during = [e.status for t, e in zip(times, out) if 2.35 <= t < 3.0]
    assert during and all(s == Status.LOST for s in during)
    assert all(e.status == Status.OK for t, e in zip(times, out) if 2.0 <= t < 2.25)  # coasting on IMU
    assert out[-1].status == Status.OK  # initialised again when features came back


def _condition(motion, weak: bool, duration: float = 4.0) -> dict:
    cfg = SlidingWindowConfig(
        prior_accel_bias_sigma=1e3 if weak else 0.2,
        prior_gyro_bias_sigma=1e2 if weak else 0.01,
        prior_tilt_sigma=3.0 if weak else 0.1,
    )
    est = SlidingWindow(cfg)
    scene.run(est, motion, duration, imu_noise=True)
    return est.diagnostics()


def test_diagnostics_flag_standstill_with_weak_prior_but_not_nominal_motion():
    still = _condition(scene.Motion(speed=0.0, wobble=0.0), weak=True)
    moving = _condition(scene.Motion(), weak=True)
    for d in (still, moving):
        assert {"info_rank", "info_dim", "jacobian_cond", "hessian_min_eig"} <= set(d)
    degenerate = still["info_rank"] < still["info_dim"] or still["jacobian_cond"] > 1e5
    assert degenerate, still
    assert moving["info_rank"] == moving["info_dim"], moving
    assert moving["jacobian_cond"] < 1e5, moving
    assert still["jacobian_cond"] > 10 * moving["jacobian_cond"]


def test_hessian_diagnostics_of_singular_matrices():
    d = hessian_diagnostics(np.diag([1.0, 2.0, 3.0, 0.0]))
    assert d["info_dim"] == 4 and d["info_rank"] == 3
    assert d["hessian_min_eig"] < 1e-12
    J = np.random.default_rng(0).normal(size=(10, 4)) * [1.0, 1e3, 1.0, 1.0]
    J[:, 3] = 2.0 * J[:, 0]  # two states the data cannot tell apart
    d = hessian_diagnostics(J.T @ J)
    assert d["info_rank"] == 3 and d["jacobian_cond"] > 1e6
    J[:, 3] += np.random.default_rng(1).normal(size=10)
    d = hessian_diagnostics(J.T @ J)
    assert d["info_rank"] == 4 and d["jacobian_cond"] < 100  # scaling removes the 1e3 units


def _perturbed_error(belief, align: str = "se3") -> float:
    times, out, truth = scene.run(SlidingWindow(), scene.Motion(), 5.0, belief=belief, imu_noise=True)
    return _ate(times, out, truth, align)[0]


def test_calibration_errors_in_the_belief_increase_the_error():
    """A 5 % focal error rescales the geometry (seen under any alignment). A 2 deg pitch of
    R_IC tilts the believed optical axis against gravity: the estimate climbs, which on a
    short, nearly straight path is close to a rigid rotation that an SE(3) alignment
    removes; the VIO gauge alignment (position + yaw) keeps roll and pitch and shows it
    (measured: 7.0 -> 36.6 mm, 5.2x; SE(3): 7.0 -> 9.0 mm)."""
    calib = scene.calibration()
    nominal = _perturbed_error(calib)
    fx, fy, cx, cy = calib.cameras[0].intrinsics
    focal = calib
    for i in (0, 1):
        cam = calib.cameras[i]
        focal = focal.with_camera(i, cam.replace(intrinsics=(fx * 1.05, fy * 1.05, cx, cy)))
    dR = make_T(so3_exp(np.radians(2.0) * np.array([0.0, 1.0, 0.0])), np.zeros(3))
    rot = calib
    for i in (0, 1):
        cam = calib.cameras[i]
        rot = rot.with_camera(i, cam.replace(T_B_C=dR @ cam.T_B_C))
    assert _perturbed_error(focal) > 1.5 * nominal
    assert _perturbed_error(rot, "posyaw") > 1.5 * _perturbed_error(calib, "posyaw")


def test_corrupt_imu_is_ignored_and_divergence_reports_lost_then_initialises_again():
    est = SlidingWindow()
    calib = scene.calibration()
    est.reset(calib, seed=0)
    motion = scene.Motion()
    P = scene.landmarks(length=30.0)
    imu = motion.imu(0.0, 4.0)
    statuses = []
    t_prev = -1.0
    for t in np.arange(0.0, 3.5, 0.05):
        rows = imu[(imu[:, 0] > t_prev) & (imu[:, 0] <= t + 1e-9)].copy()
        if abs(t - 1.5) < 1e-9:
            rows[:, 4:7] = 1e5  # a burst no body survives: the state diverges
        if abs(t - 1.2) < 1e-9:
            rows[:, 1:4] = np.nan  # corrupt samples: dropped
        feats = scene.frame_features(float(t), calib, make_T(motion.R(t), motion.p(t)), P)
        statuses.append((t, est.process(float(t), rows, feats).status))
        t_prev = t
    at = dict((round(t, 2), s) for t, s in statuses)
    assert at[1.2] == Status.OK and at[1.4] == Status.OK
    assert at[1.5] == Status.LOST
    assert at[1.55] == Status.LOST  # until initialised again
    assert statuses[-1][1] == Status.OK


def test_nested_settings_from_a_scenario_change_only_the_keys_they_name():
    from vio_gym.errors import EstimatorError
    from vio_gym.estimators import make_estimator

    est = make_estimator("sliding_window", tracker={"max_features": 100}, window_solver={"max_iterations": 4})
    defaults = SlidingWindowConfig()
    assert est.config.tracker.max_features == 100
    assert est.config.tracker.klt_window == defaults.tracker.klt_window  # its own default kept
    assert est.config.window_solver.max_iterations == 4
    assert est.config.window_solver.huber == defaults.window_solver.huber
    try:
        make_estimator("sliding_window", tracker={"bogus": 1})
    except EstimatorError as exc:
        assert "bogus" in str(exc)
    else:
        raise AssertionError("an unknown tracker key was accepted")


def test_an_imu_believed_far_too_precise_does_not_lose_the_left_only_tracking():
    # believed accelerometer noise 100x too small (the demo's OAT level sigma_a = -2): a
    # motion-only solve on the left camera alone stayed at the IMU's wrong prediction and
    # lost tracking at 8.9 s; with too few left inliers the frame is matched into cam1 and
    # solved again with both cameras, and the run holds
    from vio_gym.env import VioEnv
    from vio_gym.run.episode import run_episode
    from vio_gym.wrappers import ImuNoise

    env = ImuNoise(VioEnv("synthetic/tunnel", sequence_options={"duration": 12.0, "seed": 0}),
                   sensor="accel", x=-2.0, target="belief")
    res = run_episode(env, SlidingWindow(), seed=0)
    assert not res.metrics["failed"], res.metrics["failure_reason"]
    assert res.metrics["coverage"] > 0.95
