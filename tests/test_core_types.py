"""Core types: Calibration, Trajectory, errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.errors import CalibrationError, TrajectoryError
from vio_gym.geometry import inv_T, make_T
from vio_gym.trajectory import Trajectory


def _cam(**kw):
    base = dict(
        width=720, height=540, intrinsics=(348.13, 348.13, 353.86, 264.06),
        distortion_model="radtan", distortion=(-0.02, 0.003, 0.0, 0.0), name="cam0",
    )
    base.update(kw)
    return CameraCalibration(**base)


def test_negative_focal_length_is_an_error_naming_the_field():
    with pytest.raises(CalibrationError, match=r"cam0\.intrinsics\.fx"):
        _cam(intrinsics=(-1.0, 300.0, 360.0, 270.0))


def test_wrong_length_distortion_names_the_field():
    with pytest.raises(CalibrationError, match=r"cam0\.distortion.*needs 4"):
        _cam(distortion=(0.1, 0.2, 0.3))


def test_non_rotation_extrinsic_is_rejected():
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(CalibrationError, match="T_B_C.*rigid"):
        _cam(T_B_C=T)


def test_calibration_is_frozen_and_round_trips_through_yaml(tmp_path):
    T = make_T(Rotation.from_euler("xyz", [0.1, -0.2, 0.3]), [0.05, -0.01, 0.02])
    c0 = _cam(T_B_C=T)
    c1 = _cam(name="cam1", T_B_C=T @ make_T(np.eye(3), [0.11, 0, 0]))
    cal = Calibration(cameras=(c0, c1), imu=ImuCalibration(rate=200.0))
    with pytest.raises(ValueError):
        cal.cameras[0].T_B_C[0, 0] = 5.0
    assert abs(cal.baseline - 0.11) < 1e-12
    path = tmp_path / "cal.yaml"
    cal.to_yaml(path)
    assert Calibration.from_yaml(path) == cal


def test_malformed_calibration_yaml_names_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("cameras: [\n  {width: 3\n")
    with pytest.raises(CalibrationError, match="bad.yaml"):
        Calibration.from_yaml(path)
    path.write_text("cameras:\n  - {width: 720, height: 540}\n")
    with pytest.raises(CalibrationError, match=r"bad\.yaml: cam0\.intrinsics: missing"):
        Calibration.from_yaml(path)


def test_projection_matches_opencv():
    import cv2

    cam = _cam()
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(2, 8, 50)])
    uv, valid = cam.project(P)
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.K, np.array(cam.distortion))
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    xy = cam.undistort_points(uv[valid])
    assert np.allclose(xy, P[valid, :2] / P[valid, 2:], atol=1e-7)


def test_equidistant_projection_matches_opencv_fisheye():
    import cv2

    cam = _cam(distortion_model="equidistant", distortion=(-0.01, 0.002, -0.001, 0.0002))
    rng = np.random.default_rng(1)
    P = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(2, 8, 50)])
    uv, _ = cam.project(P)
    ref, _ = cv2.fisheye.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, np.array(cam.distortion))
    assert np.allclose(uv, ref.reshape(-1, 2), atol=1e-9)


def _traj(n=100):
    t = np.linspace(0, 9.9, n)
    p = np.column_stack([t, np.sin(t), 0.1 * t])
    q = Rotation.from_euler("z", (t * 0.1)[:, None]).as_quat()
    return Trajectory.from_pq(t, p, q)


def test_trajectory_tum_round_trip_and_slicing(tmp_path):
    tr = _traj()
    path = tmp_path / "t.txt"
    tr.to_tum(path)
    back = Trajectory.from_tum(path)
    assert np.allclose(back.T, tr.T, atol=1e-8) and np.allclose(back.t, tr.t)
    s = tr.slice(2.0, 5.0)
    assert s.t[0] >= 2.0 and s.t[-1] <= 5.0
    # straight segment of known length
    line = Trajectory.from_pq([0, 1, 2], [[0, 0, 0], [3, 4, 0], [3, 4, 12]], np.tile([0, 0, 0, 1.0], (3, 1)))
    assert line.path_length() == pytest.approx(17.0)
    assert line.path_length(t_end=0.5) == pytest.approx(2.5)


def test_trajectory_interpolation_hits_samples():
    tr = _traj()
    mid = tr.interpolate(tr.t[10:20])
    assert np.allclose(mid.T, tr.T[10:20], atol=1e-9)
    # transform is a change of frame
    T = make_T(Rotation.from_euler("x", 0.3), [1, 2, 3])
    assert np.allclose(tr.transform(left=T).transform(left=inv_T(T)).T, tr.T)


def test_bad_tum_file_names_file_and_line(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryError, match=r"bad\.txt:2: .*8 columns"):
        Trajectory.from_tum(path)
    path.write_text("1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryError, match=r"bad\.txt:2: .*does not increase"):
        Trajectory.from_tum(path)
    path.write_text("0 nan 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryError, match=r"bad\.txt:1: NaN"):
        Trajectory.from_tum(path)
