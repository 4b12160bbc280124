"""Calibration files: Kalibr camchain + imu, Sevensense layout (k1/k2 numbering), dialect detection."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from data_helpers import calibration
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration, ImuCalibration
from vio_gym.data.calibration_files import load_calibration
from vio_gym.data.kalibr import read_camchain, read_imu, write_kalibr
from vio_gym.data.sevensense import (
    OPENCV_COEFFICIENTS,
    SEVENSENSE_COEFFICIENTS,
    read_sevensense,
    sevensense_dict,
    write_sevensense,
)
from vio_gym.errors import CalibrationError
from vio_gym.geometry import make_T

KALIBR_CAMCHAIN = """
cam0:
  T_cam_imu:
  - [0.0, -1.0, 0.0, 0.02]
  - [0.0, 0.0, -1.0, 0.01]
  - [1.0, 0.0, 0.0, -0.05]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.28, 0.07, 0.0002, 1.8e-05]
  distortion_model: radtan
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
  timeshift_cam_imu: 0.0025
cam1:
  T_cam_imu:
  - [0.0, -1.0, 0.0, 0.02]
  - [0.0, 0.0, -1.0, 0.01]
  - [1.0, 0.0, 0.0, -0.16]
  - [0.0, 0.0, 0.0, 1.0]
  T_cn_cnm1:
  - [1.0, 0.0, 0.0, -0.11]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  camera_model: pinhole
  distortion_coeffs: [-0.28, 0.07, 0.0002, 1.8e-05]
  distortion_model: radtan
  intrinsics: [457.587, 456.134, 379.999, 255.238]
  resolution: [752, 480]
  rostopic: /cam1/image_raw
"""

KALIBR_IMU = """
imu0:
  accelerometer_noise_density: 0.002
  accelerometer_random_walk: 0.003
  gyroscope_noise_density: 0.00016968
  gyroscope_random_walk: 1.9393e-05
  rostopic: /imu0
  update_rate: 200.0
"""

# The Alphasense factory layout: equidistant, coefficients stored as Sevensense's k2..k5.
SEVENSENSE = """
ncameras:
  label: alphasense
  cameras:
  - camera:
      label: cam0
      image_height: 540
      image_width: 720
      type: pinhole
      intrinsics: {cols: 1, rows: 4, data: [350.1, 350.2, 360.3, 270.4]}
      distortion:
        type: equidistant
        parameters: {cols: 1, rows: 4, data: [-0.0391, 0.0046, -0.0041, 0.0012]}
    T_B_C:
      cols: 4
      rows: 4
      data: [0.0, 0.0, 1.0, 0.05, -1.0, 0.0, 0.0, 0.05, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
  - camera:
      label: cam1
      image_height: 540
      image_width: 720
      type: pinhole
      intrinsics: {cols: 1, rows: 4, data: [349.9, 350.0, 359.8, 269.9]}
      distortion:
        type: equidistant
        parameters: {cols: 1, rows: 4, data: [-0.0388, 0.0044, -0.0040, 0.0011]}
    T_B_C:
      cols: 4
      rows: 4
      data: [0.0, 0.0, 1.0, 0.05, -1.0, 0.0, 0.0, -0.0494, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
imu:
  sigmas:
    acc_noise_density: 0.0015
    acc_bias_random_walk_noise_density: 0.0002
    gyro_noise_density: 0.00019
    gyro_bias_random_walk_noise_density: 0.00001
"""


def test_kalibr_camchain_and_imu(tmp_path):
    (tmp_path / "camchain.yaml").write_text(KALIBR_CAMCHAIN)
    (tmp_path / "imu.yaml").write_text(KALIBR_IMU)
    cams, shift, topics = read_camchain(tmp_path / "camchain.yaml")
    assert shift == 0.0025 and topics == {"cam0": "/cam0/image_raw", "cam1": "/cam1/image_raw"}
    cal = load_calibration(tmp_path / "camchain.yaml", imu=tmp_path / "imu.yaml")
    assert cal.cameras[0].intrinsics == (458.654, 457.296, 367.215, 248.375)
    assert cal.cameras[0].distortion_model == "radtan" and cal.cameras[0].resolution == (752, 480)
    # T_B_C is the inverse of Kalibr's T_cam_imu: the camera centre sits at +0.05 m along IMU x
    np.testing.assert_allclose(cal.cameras[0].T_B_C[:3, 3], [0.05, 0.02, 0.01], atol=1e-12)
    assert cal.baseline == pytest.approx(0.11)
    assert cal.imu.gyro_noise_density == 0.00016968 and cal.imu.rate == 200.0
    assert read_imu(tmp_path / "imu.yaml")[1] == "/imu0"


def test_kalibr_writer_round_trips(tmp_path):
    cal = calibration()
    write_kalibr(cal, tmp_path)
    back = load_calibration(tmp_path / "camchain-imucam.yaml", imu=tmp_path / "imu.yaml")
    for a, b in zip(cal.cameras, back.cameras):
        assert a.intrinsics == b.intrinsics and a.distortion == b.distortion
        np.testing.assert_allclose(a.T_B_C, b.T_B_C, atol=1e-15)
    assert back.imu == cal.imu


def test_sevensense_layout_and_coefficient_numbering(tmp_path):
    (tmp_path / "alphasense.yaml").write_text(SEVENSENSE)
    cal = load_calibration(tmp_path / "alphasense.yaml")
    c0 = cal.cameras[0]
    assert c0.distortion_model == "equidistant" and c0.resolution == (720, 540)
    assert c0.intrinsics == (350.1, 350.2, 360.3, 270.4)
    # Sevensense's first stored coefficient is *their* k2 and OpenCV's k1: vio_gym's distortion[0]
    assert SEVENSENSE_COEFFICIENTS[0] == "k2" and OPENCV_COEFFICIENTS[0] == "k1"
    assert c0.distortion[0] == -0.0391
    np.testing.assert_allclose(c0.T_B_C[:3, 3], [0.05, 0.05, 0.0])
    assert cal.baseline == pytest.approx(0.0994)
    assert cal.imu.accel_noise_density == 0.0015 and cal.imu.gyro_random_walk == 0.00001
    # the k1 perturbation (x2 of distortion[0]) acts on the first stored Sevensense value,
    # and OpenCV's fisheye model with that coefficient is what CameraCalibration projects
    import cv2

    k1x2 = c0.replace(distortion=(2 * c0.distortion[0], *c0.distortion[1:]))
    P = np.array([[0.3, -0.2, 1.0]])
    ref, _ = cv2.fisheye.projectPoints(P.reshape(1, 1, 3), np.zeros(3), np.zeros(3), k1x2.K, np.array(k1x2.distortion))
    np.testing.assert_allclose(k1x2.project(P)[0], ref.reshape(1, 2), atol=1e-9)


def test_sevensense_writer_round_trips(tmp_path):
    cal = calibration()
    write_sevensense(cal, tmp_path / "s.yaml")
    back = read_sevensense(tmp_path / "s.yaml")
    assert [c.to_dict() for c in back.cameras] == [c.to_dict() for c in cal.cameras]
    assert back.imu == cal.imu


def test_vio_gym_yaml_and_objects_pass_through(tmp_path):
    cal = calibration()
    cal.to_yaml(tmp_path / "own.yaml")
    assert load_calibration(tmp_path / "own.yaml") == cal
    assert load_calibration(cal) is cal
    assert load_calibration(cal.to_dict()) == cal
    assert isinstance(load_calibration(tmp_path / "own.yaml"), Calibration)


def test_unknown_dialect_and_bad_values_are_named(tmp_path):
    (tmp_path / "x.yaml").write_text(yaml.safe_dump({"hello": 1}))
    with pytest.raises(CalibrationError, match="x.yaml"):
        load_calibration(tmp_path / "x.yaml")
    bad = KALIBR_CAMCHAIN.replace("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [-1, 457.296, 367.215, 248.375]")
    (tmp_path / "bad.yaml").write_text(bad)
    with pytest.raises(CalibrationError) as exc:
        load_calibration(tmp_path / "bad.yaml")
    assert "bad.yaml" in str(exc.value) and "cam0.intrinsics.fx" in str(exc.value)
    (tmp_path / "broken.yaml").write_text("cam0: [1, 2\n")
    with pytest.raises(CalibrationError, match="broken.yaml"):
        load_calibration(tmp_path / "broken.yaml")


def test_kalibr_timeshift_that_is_not_a_number_is_named(tmp_path):
    assert "timeshift_cam_imu: 0.0025" in KALIBR_CAMCHAIN
    (tmp_path / "camchain.yaml").write_text(KALIBR_CAMCHAIN.replace("timeshift_cam_imu: 0.0025", "timeshift_cam_imu: soon"))
    with pytest.raises(CalibrationError) as exc:
        read_camchain(tmp_path / "camchain.yaml")
    assert exc.value.file == str(tmp_path / "camchain.yaml") and exc.value.field == "cam0.timeshift_cam_imu"


@pytest.mark.parametrize("bad, field", [
    ("image_width: 720", "image_width: wide"),
    ("image_width: 720", "image_width: [720]"),
])
def test_sevensense_bad_image_size_is_named(tmp_path, bad, field):
    assert bad in SEVENSENSE
    (tmp_path / "alphasense.yaml").write_text(SEVENSENSE.replace(bad, field, 1))
    with pytest.raises(CalibrationError) as exc:
        read_sevensense(tmp_path / "alphasense.yaml")
    assert exc.value.file == str(tmp_path / "alphasense.yaml") and exc.value.field == "cameras[0].camera"


def test_sevensense_imu_rate_that_is_not_a_number_is_named(tmp_path):
    d = sevensense_dict(calibration(), layout="mapping")
    d["imu"]["rate"] = "fast"
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError) as exc:
        read_sevensense(tmp_path / "s.yaml")
    assert exc.value.file == str(tmp_path / "s.yaml") and exc.value.field == "imu"


def test_one_matrix_reader_for_lists_and_rows_cols_data_blocks(tmp_path):
    from vio_gym.data.kalibr import matrix4

    T = np.arange(16.0).reshape(4, 4)
    block = {"rows": 4, "cols": 4, "data": T.reshape(-1).tolist()}
    for value in (T.tolist(), T.reshape(-1).tolist(), block):
        np.testing.assert_array_equal(matrix4(value, "T_BS", tmp_path / "s.yaml"), T)
    for value, field, message in ((T[:3].tolist(), "T_BS", "expected 16 values, got 12"),
                                  ({"rows": 4}, "T_BS.data", "missing key"),
                                  ({"data": ["a"] * 16}, "T_BS.data", "not a list of numbers")):
        with pytest.raises(CalibrationError) as exc:
            matrix4(value, "T_BS", tmp_path / "s.yaml")
        assert exc.value.field == field and message in exc.value.message and exc.value.file == str(tmp_path / "s.yaml")


def test_a_folder_or_binary_file_as_calibration_is_named(tmp_path):
    binary = tmp_path / "rig.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    for path in (tmp_path, binary):
        for read in (load_calibration, Calibration.from_yaml):
            with pytest.raises(CalibrationError, match="not a YAML text file") as exc:
                read(path)
            assert exc.value.file == str(path)


# -- the Alphasense Core's own file (../shared/data/calibration) ------------------------------
ALPHASENSE_T_B_C1 = [0.0125928289, 0.006979524, 0.9998963481, 0.0518868177,
                     0.9999006789, 0.0062411982, -0.0126364486, -0.0649104681,
                     -0.0063287477, 0.9999561659, -0.0069002365, -0.0118702141,
                     0.0, 0.0, 0.0, 1.0]


def test_alphasense_vendor_file_loads_every_camera_and_its_imu_noise(shared_data):
    from vio_gym.errors import DataWarning

    path = shared_data / "calibration" / "alphasense_7s_sensors_example.yaml"
    with pytest.warns(DataWarning, match="no IMU rate in the file: 200 Hz assumed"):
        cal = load_calibration(path)
    assert [c.name for c in cal.cameras] == [f"/alphasense_driver_ros/cam{i}" for i in range(5)]
    assert all(c.resolution == (1440, 1080) and c.distortion_model == "equidistant" for c in cal.cameras)
    c0, c1 = cal.cameras[:2]
    assert c0.intrinsics == (701.4165958679, 701.480279171, 668.2392112416, 517.9783218077)
    assert c1.distortion == (-0.0401505666, -0.0043543854, 0.0037690653, -0.0016622367)
    # the second camera of the pair, rolled ~180 deg about its optical axis, exactly as stored
    np.testing.assert_array_equal(c1.T_B_C.reshape(-1), ALPHASENSE_T_B_C1)
    roll = np.degrees(np.arccos(np.clip(c0.T_B_C[:3, 0] @ c1.T_B_C[:3, 0], -1, 1)))
    assert roll > 179.0 and c0.T_B_C[:3, 2] @ c1.T_B_C[:3, 2] > 0.999  # same optical axis, upside down
    assert cal.baseline == pytest.approx(0.1138, abs=1e-3)
    imu = cal.imu
    assert (imu.accel_noise_density, imu.accel_random_walk, imu.gyro_noise_density, imu.gyro_random_walk) == (
        0.019, 0.0043, 0.019, 0.000266)
    assert imu.rate == 200.0
    assert np.array_equal(cal.T_B_G, np.eye(4))  # the file places no ground-truth frame


def test_vendor_file_without_imu_noise_is_an_error_or_a_reported_default(tmp_path):
    from vio_gym.errors import DataWarning

    d = sevensense_dict(calibration())
    del d["sensors"]
    (tmp_path / "7s.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError, match="no IMU noise figures") as exc:
        load_calibration(tmp_path / "7s.yaml")
    assert exc.value.file == str(tmp_path / "7s.yaml") and exc.value.field == "sensors"
    with pytest.warns(DataWarning, match="defaults used as asked"):
        cal = load_calibration(tmp_path / "7s.yaml", imu="defaults")
    assert cal.imu == ImuCalibration(rate=cal.imu.rate)
    d = sevensense_dict(calibration())
    del d["sensors"][0]["sigmas"]["gyro_noise_density"]
    (tmp_path / "7s.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError) as exc:
        load_calibration(tmp_path / "7s.yaml", imu="defaults")  # one figure missing: never a default
    assert exc.value.field == "sensors[0].sigmas.gyro_noise_density"
    k = tmp_path / "camchain.yaml"
    k.write_text(KALIBR_CAMCHAIN)
    with pytest.raises(CalibrationError, match="no IMU noise figures"):
        load_calibration(k)


def test_vendor_layout_round_trips_with_extrinsics_and_the_ground_truth_frame(tmp_path):
    from vio_gym.geometry import inv_T

    cal = calibration()  # T_B_G is not the identity
    write_sevensense(cal, tmp_path / "7s_sensors.yaml")
    d = yaml.safe_load((tmp_path / "7s_sensors.yaml").read_text())
    assert isinstance(d["ncameras"], list) and d["sensors"][0]["sensor_type"] == "IMU"
    back = load_calibration(tmp_path / "7s_sensors.yaml")
    assert [c.to_dict() for c in back.cameras] == [c.to_dict() for c in cal.cameras]
    assert back.imu == cal.imu
    np.testing.assert_array_equal(back.T_B_G, cal.T_B_G)
    # a rig placed by an extrinsic relative to a base that the IMU is also placed in
    T_base_imu = make_T(Rotation.from_rotvec([0.1, -0.2, 0.3]), [0.3, 0.1, -0.2])
    T_base_rig = make_T(Rotation.from_rotvec([0.0, 0.4, 0.0]), [0.5, 0.0, 0.1])
    d["ncameras"][0]["id"] = "rig"
    d["sensors"][0]["id"] = "imu"
    d["sensors"].append({"sensor_type": "BASE", "id": "base"})
    d["extrinsics"] = [{"sensor_id": "rig", "base_sensor_id": "base", "T_B_S": {"data": T_base_rig.reshape(-1).tolist()}},
                       {"sensor_id": "imu", "base_sensor_id": "base", "T_B_S": {"data": T_base_imu.reshape(-1).tolist()}}]
    (tmp_path / "chained.yaml").write_text(yaml.safe_dump(d))
    chained = load_calibration(tmp_path / "chained.yaml")
    np.testing.assert_allclose(chained.cameras[1].T_B_C, inv_T(T_base_imu) @ T_base_rig @ cal.cameras[1].T_B_C,
                               atol=1e-12)
