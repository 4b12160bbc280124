"""ORB-SLAM3 settings written from a believed calibration: exact keys, model rule, perturbations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from external_helpers import believed, changed_keys, known_calibration
from vio_gym_adapters.orbslam3.settings import (
    OrbSlam3Options,
    keys_reaching_orbslam3,
    read_settings,
    settings_text,
    write_settings,
)

from vio_gym.errors import CalibrationError

GOLDEN = Path(__file__).parent / "golden"

#: Every key ORB-SLAM3 1.0's Settings reads for IMU_STEREO with a PinHole camera pair.
PINHOLE_KEYS = {
    "File.version", "Camera.type",
    "Camera1.fx", "Camera1.fy", "Camera1.cx", "Camera1.cy",
    "Camera1.k1", "Camera1.k2", "Camera1.p1", "Camera1.p2",
    "Camera2.fx", "Camera2.fy", "Camera2.cx", "Camera2.cy",
    "Camera2.k1", "Camera2.k2", "Camera2.p1", "Camera2.p2",
    "Camera.width", "Camera.height", "Camera.fps", "Camera.RGB",
    "Stereo.ThDepth", "Stereo.T_c1_c2", "IMU.T_b_c1",
    "IMU.NoiseGyro", "IMU.NoiseAcc", "IMU.GyroWalk", "IMU.AccWalk", "IMU.Frequency",
    "IMU.InsertKFsWhenLost",
    "ORBextractor.nFeatures", "ORBextractor.scaleFactor", "ORBextractor.nLevels",
    "ORBextractor.iniThFAST", "ORBextractor.minThFAST",
    "Viewer.KeyFrameSize", "Viewer.KeyFrameLineWidth", "Viewer.GraphLineWidth", "Viewer.PointSize",
    "Viewer.CameraSize", "Viewer.CameraLineWidth", "Viewer.ViewpointX", "Viewer.ViewpointY",
    "Viewer.ViewpointZ", "Viewer.ViewpointF", "loopClosing",
}
KB_KEYS = (PINHOLE_KEYS - {"Camera1.p1", "Camera1.p2", "Camera2.p1", "Camera2.p2"}) | {
    "Camera1.k3", "Camera1.k4", "Camera2.k3", "Camera2.k4",
    "Camera1.overlappingBegin", "Camera1.overlappingEnd",
    "Camera2.overlappingBegin", "Camera2.overlappingEnd",
}


def test_settings_match_the_golden_file_byte_for_byte():
    text = settings_text(known_calibration("radtan"), fps=20)
    assert text == (GOLDEN / "orbslam3_settings_pinhole.yaml").read_text()


def test_radtan_gives_pinhole_with_every_required_key(tmp_path):
    s = read_settings(write_settings(tmp_path / "s.yaml", known_calibration("radtan"), fps=20))
    assert set(s) == PINHOLE_KEYS
    assert s["File.version"] == "1.0" and s["Camera.type"] == "PinHole"
    assert (s["Camera1.fx"], s["Camera1.fy"], s["Camera1.cx"], s["Camera1.cy"]) == (400.5, 401.25, 320.125, 240.0625)
    assert (s["Camera2.fx"], s["Camera2.cy"]) == (399.75, 241.25)
    assert s["Camera1.k1"] == pytest.approx(-0.1) and s["Camera1.p2"] == pytest.approx(-0.002)
    assert s["Camera2.k1"] == pytest.approx(-0.11)
    assert (s["Camera.width"], s["Camera.height"], s["Camera.fps"]) == (640, 480, 20)
    assert s["IMU.NoiseGyro"] == pytest.approx(1.7e-4) and s["IMU.NoiseAcc"] == pytest.approx(2.0e-3)
    assert s["IMU.GyroWalk"] == pytest.approx(1.9e-5) and s["IMU.AccWalk"] == pytest.approx(3.0e-3)
    assert s["IMU.Frequency"] == 200.0


def test_extrinsics_are_camera_poses_in_the_imu_frame_and_c1_to_c2(tmp_path):
    cal = known_calibration("radtan")
    s = read_settings(write_settings(tmp_path / "s.yaml", cal))
    np.testing.assert_allclose(s["IMU.T_b_c1"], cal.cameras[0].T_B_C, atol=1e-7)
    np.testing.assert_allclose(s["Stereo.T_c1_c2"], cal.T_C0_C1, atol=1e-7)
    # camera 2 sits 10 cm to the right of camera 1 (x right in OpenCV's camera frame)
    np.testing.assert_allclose(s["Stereo.T_c1_c2"][:3, 3], [0.1, 0.0, 0.0], atol=1e-7)


def test_equidistant_gives_kannala_brandt8_with_overlap_keys(tmp_path):
    s = read_settings(write_settings(tmp_path / "s.yaml", known_calibration("equidistant")))
    assert s["Camera.type"] == "KannalaBrandt8"
    assert set(s) == KB_KEYS
    assert s["Camera1.k4"] == pytest.approx(-0.00004)
    assert (s["Camera1.overlappingBegin"], s["Camera1.overlappingEnd"]) == (0, 639)


def test_loop_closing_is_recorded_in_the_settings(tmp_path):
    from vio_gym_adapters.orbslam3.settings import OrbSlam3Options

    assert read_settings(write_settings(tmp_path / "a.yaml", known_calibration()))["loopClosing"] == 1
    off = write_settings(tmp_path / "b.yaml", known_calibration(), OrbSlam3Options(loop_closing=False))
    assert read_settings(off)["loopClosing"] == 0


def test_kannala_brandt_camera2_distortion_does_not_reach_orbslam3():
    # ORB-SLAM3 1.0 reads camera 2's KB coefficients from the Camera1.k* keys
    keys = keys_reaching_orbslam3(known_calibration("equidistant"))
    assert "Camera1.k1" in keys and "Camera2.k1" not in keys
    assert "Camera2.k1" in keys_reaching_orbslam3(known_calibration("radtan"))


def test_mixed_camera_models_are_refused():
    cal = known_calibration("radtan")
    cam1 = cal.cameras[1].replace(distortion_model="equidistant", distortion=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(CalibrationError, match="one camera model"):
        settings_text(cal.with_camera(1, cam1))


def _keys_changed_by(perturbation: dict, model: str = "radtan") -> set[str]:
    from vio_gym_adapters.orbslam3.settings import settings_entries

    nominal = dict(settings_entries(believed(None, model)))
    other = dict(settings_entries(believed(perturbation, model)))
    return changed_keys(nominal, other)


@pytest.mark.parametrize("perturbation, keys", [
    ({"name": "FocalLengthError", "scale": 1.05},
     {"Camera1.fx", "Camera1.fy", "Camera2.fx", "Camera2.fy"}),
    ({"name": "PrincipalPointError", "offset": 10.0, "direction": [1.0, 0.0]}, {"Camera1.cx", "Camera2.cx"}),
    ({"name": "DistortionError", "scale": 2.0}, {"Camera1.k1", "Camera2.k1"}),
    ({"name": "ExtrinsicRotationError", "angle": 1.0, "axis": [0.0, 0.0, 1.0]}, {"IMU.T_b_c1"}),
    ({"name": "ExtrinsicTranslationError", "offset": 2.0, "axis": [1.0, 0.0, 0.0]}, {"IMU.T_b_c1"}),
    ({"name": "ImuNoise", "sensor": "gyro", "x": 1.0, "target": "belief"}, {"IMU.NoiseGyro"}),
    ({"name": "ImuNoise", "sensor": "accel", "x": -1.0, "target": "belief"}, {"IMU.NoiseAcc"}),
])
def test_each_belief_perturbation_reaches_its_keys(perturbation, keys):
    assert _keys_changed_by(perturbation) == keys


def test_per_camera_rotation_error_reaches_the_stereo_extrinsic():
    changed = _keys_changed_by({"name": "ExtrinsicRotationError", "angle": 1.0, "axis": [0.0, 0.0, 1.0],
                                "mode": "per_camera", "cameras": [1]})
    assert changed == {"Stereo.T_c1_c2"}


def _rectified_baseline_axis(path) -> int:
    """The image axis (0 = u, 1 = v) along which ORB-SLAM3's own rectification of a PinHole
    pair (OpenCV stereoRectify on Stereo.T_c1_c2, as its Settings does) puts the baseline."""
    import cv2

    s = read_settings(path)
    K = [np.array([[s[f"Camera{i}.fx"], 0, s[f"Camera{i}.cx"]], [0, s[f"Camera{i}.fy"], s[f"Camera{i}.cy"]],
                   [0, 0, 1.0]]) for i in (1, 2)]
    D = [np.array([s[f"Camera{i}.k1"], s[f"Camera{i}.k2"], s[f"Camera{i}.p1"], s[f"Camera{i}.p2"]]) for i in (1, 2)]
    T21 = np.linalg.inv(s["Stereo.T_c1_c2"])
    size = (int(s["Camera.width"]), int(s["Camera.height"]))
    *_, P2, _, _, _ = cv2.stereoRectify(K[0], D[0], K[1], D[1], size, T21[:3, :3].copy(),
                                        T21[:3, 3].reshape(3, 1).copy(), flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)
    return int(np.argmax(np.abs(P2[:2, 3])))


def test_a_rolled_second_camera_is_written_derotated_so_orbslam3_rectifies_it_horizontally(tmp_path):
    """cam1 rolled 180 deg (the Alphasense Core's mounting): written as is, ORB-SLAM3's own
    rectification would make the pair vertical (its stereo search runs along rows). The
    writer describes camera 2 derotated (camera 1's orientation and intrinsics at camera
    2's position) and the adapter turns its images to match: a horizontal pair."""
    from rolled_rig import rolled_calibration
    from vio_gym_adapters.orbslam3.settings import derotated_camera, orbslam3_calibration

    calib = known_calibration()
    rolled = rolled_calibration(calib)
    raw = write_settings(tmp_path / "raw.yaml", rolled, OrbSlam3Options(derotate_deg=360.0))
    assert _rectified_baseline_axis(raw) == 1  # what ORB-SLAM3 would do with the rolled rig
    fixed = write_settings(tmp_path / "fixed.yaml", rolled)
    assert _rectified_baseline_axis(fixed) == 0
    told = orbslam3_calibration(rolled)
    np.testing.assert_allclose(told.T_C0_C1[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(told.T_C0_C1[:3, 3], rolled.T_C0_C1[:3, 3])
    assert told.cameras[0] == rolled.cameras[0]  # camera 1 and IMU.T_b_c1 untouched
    assert derotated_camera(calib) is None  # a near-parallel rig is written as it is
    assert settings_text(calib) == settings_text(calib, OrbSlam3Options(derotate_deg=360.0))
