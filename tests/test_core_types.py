"""Core types: Calibration, Trajectory, errors."""

from __future__ import annotations

import numpy as np
import pytest
from _geometry_reference import is_rigid_numpy, quaternion_scipy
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


def _hard_poses(rng):
    """Rotations of every kind the fast paths branch on, and broken matrices."""
    poses = [np.eye(4), make_T(np.diag([1.0, -1.0, -1.0]), [1, 2, 3])]  # identity, pi about x
    for axis in np.eye(3):  # near pi about each axis: the diagonal branches
        poses.append(make_T(Rotation.from_rotvec((np.pi - 1e-9) * axis).as_matrix(), [0, 0, 1]))
    poses += list(make_T(Rotation.random(300, random_state=1).as_matrix(), rng.normal(size=(300, 3))))
    for eps in (1e-13, 1e-11, 1e-9, 5e-5, 2e-4, 1e-2):  # slightly non-orthonormal
        T = make_T(Rotation.random(random_state=2).as_matrix(), [1, 0, 0])
        T[:3, :3] += eps * rng.normal(size=(3, 3))
        poses.append(T)
    bad_last = np.eye(4)
    bad_last[3, 0] = 5e-5
    nan = np.eye(4)
    nan[1, 2] = np.nan
    poses += [bad_last, nan, make_T(np.diag([1.0, 1.0, -1.0]), [0, 0, 0]), 1.00001 * np.eye(4)]
    return poses


def test_is_rigid_fast_path_agrees_with_the_numpy_formulation():
    from vio_gym.geometry import is_rigid

    rng = np.random.default_rng(0)
    for T in _hard_poses(rng):
        for tol in (1e-6, 1e-4):
            assert is_rigid(T, tol=tol) == is_rigid_numpy(T, tol), (T, tol)
    assert not is_rigid(np.eye(3)) and not is_rigid(np.zeros((2, 4, 4)))


def test_pq_from_T_fast_path_equals_scipy():
    from vio_gym.geometry import pq_from_T

    rng = np.random.default_rng(0)
    for T in _hard_poses(rng):
        if not np.all(np.isfinite(T)) or np.linalg.det(T[:3, :3]) <= 0:
            continue  # scipy's own error / NaN handling, unchanged
        q_ref = quaternion_scipy(T)
        p, q = pq_from_T(T)
        np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(p, T[:3, 3])
        assert q[3] >= 0
    batch = make_T(Rotation.random(5, random_state=3).as_matrix(), np.zeros((5, 3)))
    np.testing.assert_allclose(pq_from_T(batch)[1], np.stack([pq_from_T(T)[1] for T in batch]), atol=1e-14)


def test_estimate_action_round_trip_keeps_the_pose():
    from vio_gym.estimator import Estimate, Status

    for T in make_T(Rotation.random(50, random_state=4).as_matrix(), np.arange(150.0).reshape(50, 3)):
        a = Estimate(T).to_action()
        assert a["pose"].dtype == np.float64 and a["pose"].shape == (7,) and a["status"] == 0
        np.testing.assert_allclose(Estimate.from_action(a).T_W_B, T, atol=1e-12)
    bent = np.eye(4)
    bent[0, 1] = 1e-3
    with pytest.raises(Exception, match="rigid"):
        Estimate(bent)
    assert Estimate(bent, Status.LOST).to_action()["status"] == 2


def test_yaml_input_errors_name_file_line_and_option():
    from vio_gym.errors import PerturbationError, VioGymError
    from vio_gym.yaml_input import load_yaml, parse_key_values

    assert load_yaml("a: [1, 2]") == {"a": [1, 2]}
    with pytest.raises(PerturbationError) as exc:
        load_yaml("a: 1\nb: [2\nc: 3\n", error=PerturbationError, file="spec.yaml")
    assert exc.value.file == "spec.yaml" and exc.value.line is not None
    assert str(exc.value).startswith(f"spec.yaml:{exc.value.line}: malformed YAML")
    assert parse_key_values(["seed=3", " noise_free =true", "name=x=y"], field="--option") == {
        "seed": 3, "noise_free": True, "name": "x=y"}
    for bad in ("seed", "=3"):
        with pytest.raises(VioGymError, match="KEY=VALUE"):
            parse_key_values([bad], field="--option")
    with pytest.raises(VioGymError, match="--option seed: malformed YAML"):
        parse_key_values(["seed=[1"], field="--option")


@pytest.mark.parametrize("imu", [None, [1.0, 2.0], "fast"])
def test_imu_section_that_is_not_a_mapping_names_file_and_field(tmp_path, imu):
    path = tmp_path / "rig.yaml"
    d = Calibration(cameras=(_cam(),)).to_dict()
    d["imu"] = imu
    path.write_text(__import__("yaml").safe_dump(d))
    with pytest.raises(CalibrationError) as exc:
        Calibration.from_yaml(path)
    assert exc.value.file == str(path) and exc.value.field == "imu" and "mapping" in exc.value.message


def test_tum_reader_names_a_folder_or_binary_file(tmp_path):
    binary = tmp_path / "traj.tum"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    for path in (tmp_path, binary):
        with pytest.raises(TrajectoryError) as exc:
            Trajectory.from_tum(path)
        assert exc.value.file == str(path) and "not a text trajectory file" in exc.value.message


def test_atomic_write_gives_the_permissions_of_a_plain_open(tmp_path):
    import os
    import stat

    from vio_gym.atomic import atomic_write

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    out = atomic_write(tmp_path / "atomic.txt", "x")
    assert stat.S_IMODE(os.stat(out).st_mode) == stat.S_IMODE(os.stat(plain).st_mode)
    os.chmod(out, 0o640)
    atomic_write(out, "y")  # a replaced file keeps its mode
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o640 and out.read_text() == "y"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atomic.txt", "plain.txt"]


@pytest.mark.parametrize("value, message", [
    ("fast", "expected a number"), (True, "expected a number"), (float("nan"), "must be finite"),
    (float("inf"), "must be finite"), (0.0, "must be > 0"),
])
def test_calibration_numbers_share_the_number_check(value, message):
    with pytest.raises(CalibrationError) as exc:
        ImuCalibration(rate=value)
    assert exc.value.field == "imu.rate" and message in exc.value.message
    with pytest.raises(CalibrationError, match="must be >= 0"):
        ImuCalibration(gyro_noise_density=-1e-3)
    assert ImuCalibration(gyro_noise_density=0).gyro_noise_density == 0.0


@pytest.mark.parametrize("status", [3, -1, "ok", None])
def test_estimate_with_an_unknown_status_is_an_action_error(status):
    from vio_gym.errors import ActionError
    from vio_gym.estimator import Estimate

    with pytest.raises(ActionError, match="status must be 0") as exc:
        Estimate(np.eye(4), status)
    assert exc.value.field == "status"


def test_nearest_rotation_restores_a_rounded_rotation_and_never_reflects():
    from vio_gym.geometry import is_rigid, nearest_rotation

    R = Rotation.random(20, random_state=5).as_matrix()
    rounded = np.round(R, 4)
    out = nearest_rotation(rounded)
    assert out.shape == (20, 3, 3) and np.abs(out - R).max() < 1e-4
    assert all(is_rigid(make_T(r, np.zeros(3)), tol=1e-12) for r in out)
    np.testing.assert_allclose(nearest_rotation(R[0]), R[0], atol=1e-14)
    reflected = R[0] @ np.diag([1.0, 1.0, -1.0])
    assert np.linalg.det(nearest_rotation(reflected)) == pytest.approx(1.0)
