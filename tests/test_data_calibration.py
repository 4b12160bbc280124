"""Calibration files: Kalibr camchain + imu, Sevensense layout (k1/k2 numbering), dialect detection."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from data_helpers import calibration

from vio_gym.calibration import Calibration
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
    d = sevensense_dict(calibration())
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
