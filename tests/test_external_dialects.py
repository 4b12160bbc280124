"""Calibration dialects of OpenVINS, SchurVINS, AirSLAM and ORB-SLAM3 (upstream): golden files,
exact key names, and which keys each belief perturbation reaches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from external_helpers import believed, changed_keys, flatten, known_calibration
from vio_gym_adapters.external.dialects import write_dialect

from vio_gym.errors import CalibrationError

GOLDEN = Path(__file__).parent / "golden"
GOLDEN_FILES = {
    "openvins": ["kalibr_imucam_chain.yaml", "kalibr_imu_chain.yaml", "estimator_config.yaml"],
    "schurvins": ["camera.yaml", "imu.yaml"],
    "airslam": ["camera.yaml", "vo_vio_gym.yaml"],
    "orbslam3": ["orbslam3_settings.yaml", "times.txt"],
}


def load(path: Path) -> dict:
    text = path.read_text()
    if text.startswith("%YAML:1.0"):
        text = text.split("\n", 1)[1]
    return yaml.safe_load(text)


def write(dialect: str, folder: Path, cal=None, **kw) -> dict[str, Path]:
    cal = known_calibration() if cal is None else cal
    if dialect == "orbslam3":
        kw.setdefault("frame_times", [0.0, 0.05, 0.1])
    return write_dialect(dialect, folder, cal, **kw)


@pytest.mark.parametrize("dialect", sorted(GOLDEN_FILES))
def test_dialect_matches_golden_files(dialect, tmp_path):
    files = write(dialect, tmp_path)
    assert sorted(p.name for p in files.values()) == sorted(GOLDEN_FILES[dialect])
    for name in GOLDEN_FILES[dialect]:
        assert (tmp_path / name).read_text() == (GOLDEN / f"{dialect}_{name}").read_text(), name


def test_openvins_keys_and_values(tmp_path):
    files = write("openvins", tmp_path)
    chain = load(files["imucam"])
    cam0, cam1 = chain["cam0"], chain["cam1"]
    assert set(cam0) == {"T_imu_cam", "cam_overlaps", "camera_model", "distortion_coeffs",
                         "distortion_model", "intrinsics", "resolution", "rostopic", "timeshift_cam_imu"}
    assert cam0["intrinsics"] == [400.5, 401.25, 320.125, 240.0625]
    assert cam0["distortion_model"] == "radtan" and cam0["distortion_coeffs"] == [-0.1, 0.02, 0.001, -0.002]
    assert cam1["resolution"] == [640, 480] and cam0["timeshift_cam_imu"] == 0.0025
    np.testing.assert_allclose(cam1["T_imu_cam"], known_calibration().cameras[1].T_B_C)
    imu = load(files["imu"])["imu0"]
    assert (imu["gyroscope_noise_density"], imu["gyroscope_random_walk"]) == (1.7e-4, 1.9e-5)
    assert (imu["accelerometer_noise_density"], imu["accelerometer_random_walk"]) == (2.0e-3, 3.0e-3)
    assert imu["update_rate"] == 200.0


def test_openvins_online_calibration_is_off_by_default_and_recorded(tmp_path):
    cfg = load(write("openvins", tmp_path / "a")["estimator"])
    assert (cfg["calib_cam_extrinsics"], cfg["calib_cam_intrinsics"], cfg["calib_cam_timeoffset"]) == (False, False, False)
    on = load(write("openvins", tmp_path / "b", calib_cam_intrinsics=True)["estimator"])
    assert on["calib_cam_intrinsics"] is True and on["calib_cam_extrinsics"] is False
    assert cfg["relative_config_imucam"] == "kalibr_imucam_chain.yaml"


def test_openvins_equidistant_model_name(tmp_path):
    chain = load(write("openvins", tmp_path, known_calibration("equidistant"))["imucam"])
    assert chain["cam0"]["distortion_model"] == "equidistant"


def test_schurvins_keys_and_values(tmp_path):
    files = write("schurvins", tmp_path, omega_bias=[0.001, 0.0, -0.002])
    cam = load(files["camera"])["cameras"][0]
    assert cam["camera"]["intrinsics"]["data"] == [400.5, 401.25, 320.125, 240.0625]
    assert cam["camera"]["distortion"]["type"] == "radial-tangential"
    assert cam["camera"]["distortion"]["parameters"]["data"] == [-0.1, 0.02, 0.001, -0.002]
    np.testing.assert_allclose(np.reshape(cam["T_B_C"]["data"], (4, 4)), known_calibration().cameras[0].T_B_C)
    imu = load(files["imu"])
    p = imu["imu_params"]
    assert (p["sigma_omega_c"], p["sigma_acc_c"], p["sigma_omega_bias_c"], p["sigma_acc_bias_c"]) == (
        1.7e-4, 2.0e-3, 1.9e-5, 3.0e-3)
    assert imu["imu_initialization"]["omega_bias"] == [0.001, 0.0, -0.002]
    assert imu["imu_initialization"]["acc_bias"] == [0.0, 0.0, 0.0]


def test_airslam_keys_values_and_matcher_image_size(tmp_path):
    files = write("airslam", tmp_path)
    cam = load(files["camera"])
    assert (cam["image_width"], cam["image_height"]) == (640, 480)
    c1 = cam["cam1"]
    assert c1["intrinsics"] == [399.75, 400.5, 318.5, 241.25]
    assert c1["distortion_type"] == 1 and c1["distortion_coeffs"] == [-0.11, 0.021, 0.0005, -0.001]
    assert c1["T_type"] == 0
    np.testing.assert_allclose(c1["T"], known_calibration().cameras[1].T_B_C)
    vo = load(files["vo"])
    assert (vo["point_matcher"]["image_width"], vo["point_matcher"]["image_height"]) == (640, 480)
    kb = load(write("airslam", tmp_path / "kb", known_calibration("equidistant"))["camera"])
    assert kb["cam0"]["distortion_type"] == 2


def test_orbslam3_upstream_times_file_is_nanoseconds(tmp_path):
    files = write("orbslam3", tmp_path, frame_times=[0.0, 0.05, 1.0])
    assert files["times"].read_text() == "0\n50000000\n1000000000\n"


def test_unknown_dialect_is_named():
    with pytest.raises(CalibrationError, match="unknown calibration dialect 'kalibr2'"):
        write_dialect("kalibr2", "/nonexistent", known_calibration())


def _flat(dialect: str, perturbation: dict | None, tmp_path: Path) -> dict:
    folder = tmp_path / ("nominal" if perturbation is None else "perturbed")
    files = write(dialect, folder, believed(perturbation))
    out = {}
    for role, path in files.items():
        if path.suffix == ".yaml":
            out.update({f"{role}:{k}": v for k, v in flatten(load(path)).items()})
    return out


REACH = {
    "FocalLengthError": ({"name": "FocalLengthError", "scale": 1.05}, {
        "openvins": {"imucam:cam0.intrinsics", "imucam:cam1.intrinsics"},
        "schurvins": {"camera:cameras[0].camera.intrinsics.data", "camera:cameras[1].camera.intrinsics.data"},
        "airslam": {"camera:cam0.intrinsics", "camera:cam1.intrinsics"},
    }),
    "DistortionError": ({"name": "DistortionError", "scale": 2.0}, {
        "openvins": {"imucam:cam0.distortion_coeffs", "imucam:cam1.distortion_coeffs"},
        "schurvins": {"camera:cameras[0].camera.distortion.parameters.data",
                      "camera:cameras[1].camera.distortion.parameters.data"},
        "airslam": {"camera:cam0.distortion_coeffs", "camera:cam1.distortion_coeffs"},
    }),
    "ExtrinsicTranslationError": ({"name": "ExtrinsicTranslationError", "offset": 2.0, "axis": [1.0, 0.0, 0.0]}, {
        "openvins": {"imucam:cam0.T_imu_cam", "imucam:cam1.T_imu_cam"},
        "schurvins": {"camera:cameras[0].T_B_C.data", "camera:cameras[1].T_B_C.data"},
        "airslam": {"camera:cam0.T", "camera:cam1.T"},
    }),
    "ImuNoise": ({"name": "ImuNoise", "sensor": "gyro", "x": 1.0, "target": "belief"}, {
        "openvins": {"imu:imu0.gyroscope_noise_density"},
        "schurvins": {"imu:imu_params.sigma_omega_c"},
        "airslam": {"camera:imu.gyroscope_noise_density"},
    }),
    "TimeOffset": ({"name": "TimeOffset", "offset": 0.004, "target": "belief"}, {
        "openvins": {"imucam:cam0.timeshift_cam_imu", "imucam:cam1.timeshift_cam_imu"},
        "schurvins": {"imu:imu_params.delay_imu_cam"},
        "airslam": set(),  # AirSLAM has no time-offset key: the error cannot reach it
    }),
}


@pytest.mark.parametrize("name", sorted(REACH))
@pytest.mark.parametrize("dialect", ["openvins", "schurvins", "airslam"])
def test_each_belief_perturbation_reaches_the_keys_it_should(name, dialect, tmp_path):
    perturbation, expected = REACH[name]
    nominal = _flat(dialect, None, tmp_path)
    perturbed = _flat(dialect, perturbation, tmp_path)
    assert changed_keys(nominal, perturbed) == expected[dialect]


def test_schurvins_delay_is_the_negative_of_vio_gyms_time_offset(tmp_path):
    # SVO: t_imu = t_cam - delay_imu_cam; vio_gym: t_imu = t_cam + time_offset (as the live adapter writes)
    flat = _flat("schurvins", {"name": "TimeOffset", "offset": 0.004, "target": "belief"}, tmp_path)
    nominal = _flat("schurvins", None, tmp_path)
    assert flat["imu:imu_params.delay_imu_cam"] == pytest.approx(nominal["imu:imu_params.delay_imu_cam"] - 0.004)
