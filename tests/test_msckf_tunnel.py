"""The MSCKF end to end on the synthetic tunnel, through VioEnv and run_episode.

The issue's accuracy bar: online ATE RMSE <= 0.5 % of the path length at nominal
calibration (seeds 0, 1, 2). Full 60 s numbers are in bench/RESULTS.md.
"""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.msckf import Msckf

from vio_gym.env import VioEnv
from vio_gym.estimator import Status
from vio_gym.geometry import make_T, so3_exp
from vio_gym.run.episode import run_episode


def _episode(duration: float, seed: int, calibration_change=None, sequence="synthetic/tunnel",
             **sequence_options):
    env = VioEnv(sequence, sequence_options={"seed": seed, "duration": duration, **sequence_options})
    est = Msckf()
    if calibration_change is not None:
        # a belief perturbation: the estimator is handed a wrong calibration, the data is true
        reset = est.reset
        est.reset = lambda calibration, seed=None: reset(calibration_change(calibration), seed)
    res = run_episode(env, est, seed=seed)
    seq = env.unwrapped.sequence
    path = seq.ground_truth.path_length()
    env.close()
    return res, path, seq


def test_msckf_initialises_then_tracks_a_short_tunnel_run():
    res, path, _ = _episode(6.0, seed=0)
    assert res.exception is None, res.exception
    status = np.asarray(res.record.status)
    assert status[0] == Status.NOT_INITIALIZED  # it needs its ~1 s window first
    first_ok = int(np.argmax(status == Status.OK))
    assert 5 <= first_ok <= 40
    assert np.all(status[first_ok:] == Status.OK)
    assert not res.failed
    assert res.metrics["ate_rmse"] <= 0.005 * path, (res.metrics["ate_rmse"], path)
    # diagnostics every step; after an update the information spans all but the gauge
    diags = [d for d in res.record.diagnostics if d and np.isfinite(d["info_rank"])]
    assert len(diags) > 0.8 * (len(status) - first_ok)
    d = diags[-1]
    assert d["info_rank"] <= d["info_dim"] - 15 - 4  # images inform clones only, less 4 gauge dof
    assert d["hessian_min_eig"] > 0 and np.isfinite(d["jacobian_cond"])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_msckf_ate_within_half_a_percent_of_path_on_the_tunnel(seed):
    res, path, _ = _episode(25.0, seed=seed)
    assert not res.failed, res.failure
    assert res.metrics["coverage"] > 0.99
    assert res.metrics["ate_rmse"] <= 0.005 * path, (res.metrics["ate_rmse"], path)


@pytest.mark.slow
def test_msckf_standing_still_ten_seconds_drifts_less_than_two_centimetres():
    """The tunnel with a 12 s standstill (the body only sways in pitch/roll): from the
    static initialisation to 11 s the estimated position moves < 2 cm."""
    res, _, _ = _episode(11.0, seed=0, standstill=12.0)
    assert not res.failed, res.failure
    p = res.online.positions
    assert res.online.t[0] <= 1.2
    assert np.max(np.linalg.norm(p - p[0], axis=1)) < 0.02


def _focal(scale):
    def change(calib):
        cams = [c.replace(intrinsics=(c.intrinsics[0] * scale, c.intrinsics[1] * scale, *c.intrinsics[2:]))
                for c in calib.cameras]
        return calib.replace(cameras=tuple(cams))
    return change


def _r_ic(deg):
    def change(calib):
        # the whole rig pitched about the body y axis (= the cameras' x axis) in the belief:
        # R_IC of both cameras, stereo intact. The believed optical axis tilts by `deg`, so
        # the estimate climbs (or sinks) along the path, which alignment cannot undo once
        # the path bends.
        dR = make_T(so3_exp([0.0, np.deg2rad(deg), 0.0]), np.zeros(3))
        cams = [c.replace(T_B_C=dR @ c.T_B_C) for c in calib.cameras]
        return calib.replace(cameras=tuple(cams))
    return change


def _posyaw_ate(res, seq) -> float:
    """ATE after a position + yaw alignment: the gauge of VIO (roll and pitch are observable
    through gravity), so a path tilted against gravity counts as error."""
    from vio_gym.metrics import ate

    return ate(seq.ground_truth, res.online, align="posyaw", T_B_G=seq.calibration.T_B_G).trans.rmse


@pytest.mark.slow
def test_focal_and_extrinsic_rotation_errors_increase_the_error():
    """Physics: a 5 % focal error scales the geometry (error grows with the path, any
    alignment); a 2 deg pitch error of R_IC tilts the believed optical axis, so the estimate
    climbs at ~2 deg relative to gravity: hidden by an SE(3) alignment on a near-straight
    path (a rigid rotation), visible with the VIO gauge alignment (position + yaw)."""
    runs = {}
    for name, change in (("nominal", None), ("focal", _focal(1.05)), ("ric", _r_ic(2.0))):
        res, path, seq = _episode(20.0, seed=1, calibration_change=change)
        assert not res.failed, (name, res.failure)
        runs[name] = (res.metrics["ate_rmse"], _posyaw_ate(res, seq), path)
    se3_0, yaw_0, _ = runs["nominal"]
    assert runs["focal"][0] > 3 * se3_0, runs
    # measured (20 s, seed 1): position+yaw ATE 0.047 m nominal -> 0.109 m with R_IC 2 deg
    assert runs["ric"][1] > 1.5 * yaw_0, runs


def test_msckf_reports_lost_when_the_cameras_go_dark_and_never_a_silent_pose():
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", seed=0, duration=3.0)
    est = Msckf()
    est.reset(seq.calibration, 0)
    statuses = []
    t_prev = -1.0
    for i, t in enumerate(seq.frame_times):
        cam0, cam1 = seq.images(i)
        if t >= 2.0:  # lens caps on
            cam0, cam1 = np.zeros_like(cam0), np.zeros_like(cam1)
        e = est.step({"cam0": cam0, "cam1": cam1, "imu": seq.imu_between(t_prev, t), "t": np.array(t)})
        t_prev = t
        statuses.append(e.status)
    statuses = np.array(statuses)
    t = seq.frame_times
    assert np.all(statuses[(t > 1.2) & (t < 2.0)] == Status.OK)
    dark = statuses[t >= 2.0]
    # LOST within lost_after_frames of the blackout, and it stays LOST (no re-init blind)
    k = est.config.lost_after_frames
    assert np.all(dark[k:] == Status.LOST), dark
