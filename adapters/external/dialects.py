"""Calibration dialects: the files each external system reads, from a believed Calibration.

Each writer takes the calibration the agent is to believe (what belief wrappers hand
out), writes that system's own files into a folder and returns ``{role: path}``. Key names
are the ones the systems read (their own configuration parsers):

- ``openvins``: ``kalibr_imucam_chain.yaml`` (``camN.T_imu_cam``, ``intrinsics``,
  ``distortion_model``, ``distortion_coeffs``, ``resolution``), ``kalibr_imu_chain.yaml``
  (``imu0.gyroscope_noise_density``, ``accelerometer_noise_density``, ``*_random_walk``,
  ``update_rate``) and ``estimator_config.yaml`` with online calibration
  (``calib_cam_extrinsics``, ``calib_cam_intrinsics``, ``calib_cam_timeoffset``) OFF by
  default, since it would absorb the errors a sweep injects;
- ``schurvins``: SVO-style camera YAML (``cameras[i].camera.intrinsics.data``,
  ``distortion.type`` / ``distortion.parameters.data``, ``cameras[i].T_B_C.data``) and IMU
  YAML (``imu_params.sigma_omega_c``, ``sigma_acc_c``, ``sigma_omega_bias_c``,
  ``sigma_acc_bias_c``; ``imu_initialization.omega_bias``, ``acc_bias``);
- ``airslam``: camera YAML (``camN.intrinsics``, ``distortion_type`` 1 radtan / 2
  equidistant, ``distortion_coeffs``, ``camN.T`` with ``T_type`` 0 = T_b_c) and a VO YAML
  whose matcher image size is the sequence's;
- ``orbslam3``: ORB-SLAM3's settings (:mod:`vio_gym_adapters.orbslam3.settings`) for its
  upstream ``stereo_inertial_euroc`` binary, plus the timestamps file it reads.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vio_gym.atomic import atomic_write
from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.errors import CalibrationError

OPENVINS_MODELS = {"radtan": "radtan", "none": "radtan", "equidistant": "equidistant"}
SVO_MODELS = {"radtan": "radial-tangential", "none": "none", "equidistant": "equidistant"}
AIRSLAM_TYPES = {"radtan": 1, "none": 1, "equidistant": 2}


def _rows(T: np.ndarray) -> list[list[float]]:
    return [[float(x) for x in row] for row in np.asarray(T, dtype=np.float64)]


def _dist(cam: CameraCalibration) -> list[float]:
    return [float(x) for x in cam.distortion] if cam.distortion else [0.0, 0.0, 0.0, 0.0]


class _IndentedDumper(yaml.SafeDumper):
    """Block sequences indented under their key: OpenCV's ``FileStorage`` parser (OpenVINS,
    AirSLAM) rejects PyYAML's default ``- item`` at the key's own indentation."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        return super().increase_indent(flow, False)


def _dump(path: Path, data: Mapping[str, Any], *, opencv_header: bool = False) -> Path:
    dumper = _IndentedDumper if opencv_header else yaml.SafeDumper
    text = yaml.dump(dict(data), Dumper=dumper, sort_keys=False, default_flow_style=None)
    atomic_write(path, ("%YAML:1.0\n---\n" if opencv_header else "") + text)
    return path


def _need_stereo(calibration: Calibration, system: str) -> None:
    if not calibration.stereo:
        raise CalibrationError(f"{system} is run stereo here: the calibration needs two cameras",
                               field="cameras")


# -- OpenVINS ---------------------------------------------------------------------------------
def write_openvins(folder: str | PathLike[str], calibration: Calibration, *,
                   topics: Mapping[str, str] | None = None,
                   calib_cam_extrinsics: bool = False, calib_cam_intrinsics: bool = False,
                   calib_cam_timeoffset: bool = False, **estimator: Any) -> dict[str, Path]:
    """OpenVINS's three files; extra keyword options go into ``estimator_config.yaml``."""
    _need_stereo(calibration, "OpenVINS")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    tp = {"cam0": "/cam0/image_raw", "cam1": "/cam1/image_raw", "imu": "/imu0"} | dict(topics or {})
    chain: dict[str, Any] = {}
    n = len(calibration.cameras)
    for i, cam in enumerate(calibration.cameras):
        chain[f"cam{i}"] = {
            "T_imu_cam": _rows(cam.T_B_C),
            "cam_overlaps": [j for j in range(n) if j != i],
            "camera_model": "pinhole",
            "distortion_coeffs": _dist(cam),
            "distortion_model": OPENVINS_MODELS[cam.distortion_model],
            "intrinsics": [float(x) for x in cam.intrinsics],
            "resolution": [cam.width, cam.height],
            "rostopic": tp.get(f"cam{i}", f"/cam{i}/image_raw"),
            "timeshift_cam_imu": float(calibration.time_offset),
        }
    imu = calibration.imu
    imu_chain = {"imu0": {
        "T_i_b": _rows(np.eye(4)),
        "accelerometer_noise_density": imu.accel_noise_density,
        "accelerometer_random_walk": imu.accel_random_walk,
        "gyroscope_noise_density": imu.gyro_noise_density,
        "gyroscope_random_walk": imu.gyro_random_walk,
        "rostopic": tp["imu"],
        "time_offset": 0.0,
        "update_rate": float(imu.rate),
        "model": "kalibr",
        # IMU intrinsics (OpenVINS reads all five): vio_gym's IMU model has none, i.e. ideal axes
        "Tw": _rows(np.eye(3)),
        "R_IMUtoGYRO": _rows(np.eye(3)),
        "Ta": _rows(np.eye(3)),
        "R_IMUtoACC": _rows(np.eye(3)),
        "Tg": _rows(np.zeros((3, 3))),
    }}
    config: dict[str, Any] = {
        "verbosity": "INFO",
        "use_fej": True,
        "integration": "rk4",
        "use_stereo": True,
        "max_cameras": min(n, 2),
        "calib_cam_extrinsics": bool(calib_cam_extrinsics),
        "calib_cam_intrinsics": bool(calib_cam_intrinsics),
        "calib_cam_timeoffset": bool(calib_cam_timeoffset),
        "calib_imu_intrinsics": False,
        "calib_imu_g_sensitivity": False,
        "max_clones": 11,
        "max_slam": 50,
        "max_slam_in_update": 25,
        "max_msckf_in_update": 40,
        "dt_slam_delay": 1,
        "gravity_mag": 9.81,
        "init_window_time": 2.0,
        "init_imu_thresh": 1.5,
        "init_max_disparity": 10.0,
        "init_max_features": 50,
        "init_dyn_use": False,
        "num_pts": 200,
        "fast_threshold": 20,
        "grid_x": 5,
        "grid_y": 5,
        "min_px_dist": 10,
        "use_klt": True,
        "downsample_cameras": False,
        "relative_config_imu": "kalibr_imu_chain.yaml",
        "relative_config_imucam": "kalibr_imucam_chain.yaml",
        "record_timing_information": False,
        "save_total_state": False,
    }
    config.update(estimator)
    return {
        "imucam": _dump(out / "kalibr_imucam_chain.yaml", chain, opencv_header=True),
        "imu": _dump(out / "kalibr_imu_chain.yaml", imu_chain, opencv_header=True),
        "estimator": _dump(out / "estimator_config.yaml", config, opencv_header=True),
    }


# -- SchurVINS (SVO camera and IMU files) -------------------------------------------------------
def write_schurvins(folder: str | PathLike[str], calibration: Calibration, *,
                    omega_bias: Any = (0.0, 0.0, 0.0), acc_bias: Any = (0.0, 0.0, 0.0),
                    label: str = "vio_gym") -> dict[str, Path]:
    _need_stereo(calibration, "SchurVINS")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    cams = []
    for i, cam in enumerate(calibration.cameras):
        cams.append({
            "camera": {
                "distortion": {"parameters": {"cols": 1, "rows": len(_dist(cam)), "data": _dist(cam)},
                               "type": SVO_MODELS[cam.distortion_model]},
                "image_height": cam.height,
                "image_width": cam.width,
                "intrinsics": {"cols": 1, "rows": 4, "data": [float(x) for x in cam.intrinsics]},
                "label": cam.name or f"cam{i}",
                "line-delay-nanoseconds": 0,
                "type": "pinhole",
            },
            "T_B_C": {"cols": 4, "rows": 4, "data": [float(x) for x in cam.T_B_C.reshape(-1)]},
        })
    imu = calibration.imu
    imu_params = {
        "imu_params": {
            # SVO reads t_imu = t_cam - delay_imu_cam (svo/src/imu_handler.cpp); vio_gym's
            # time_offset is t_imu = t_cam + offset: the delay is its negative
            "delay_imu_cam": -float(calibration.time_offset),
            "max_imu_delta_t": 0.01,
            "acc_max": 176.0,
            "omega_max": 7.8,
            "sigma_omega_c": imu.gyro_noise_density,
            "sigma_acc_c": imu.accel_noise_density,
            "sigma_omega_bias_c": imu.gyro_random_walk,
            "sigma_acc_bias_c": imu.accel_random_walk,
            "sigma_integration": 0.0,
            "g": 9.81,
            "imu_rate": float(imu.rate),
        },
        "imu_initialization": {
            "velocity": [0.0, 0.0, 0.0],
            "omega_bias": [float(x) for x in np.asarray(omega_bias, dtype=float).reshape(3)],
            "acc_bias": [float(x) for x in np.asarray(acc_bias, dtype=float).reshape(3)],
            "velocity_sigma": 2.0,
            "omega_bias_sigma": 0.01,
            "acc_bias_sigma": 0.1,
        },
    }
    return {
        "camera": _dump(out / "camera.yaml", {"label": label, "id": label, "cameras": cams}),
        "imu": _dump(out / "imu.yaml", imu_params),
    }


# -- AirSLAM ---------------------------------------------------------------------------------------
def write_airslam(folder: str | PathLike[str], calibration: Calibration, **vo: Any) -> dict[str, Path]:
    """AirSLAM's camera file and a VO file whose matcher image size is the sequence's."""
    _need_stereo(calibration, "AirSLAM")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    c0 = calibration.cameras[0]
    imu = calibration.imu
    camera: dict[str, Any] = {
        "image_height": c0.height,
        "image_width": c0.width,
        "use_imu": 1,
        "depth_lower_thr": 0.1,
        "depth_upper_thr": 10.0,
        "max_y_diff": 2,
    }
    for i, cam in enumerate(calibration.cameras[:2]):
        camera[f"cam{i}"] = {
            "T_type": 0,  # 0: T is T_b_c (camera pose in the IMU frame); 1: T_c_b
            "T": _rows(cam.T_B_C),
            "intrinsics": [float(x) for x in cam.intrinsics],
            "distortion_type": AIRSLAM_TYPES[cam.distortion_model],
            "distortion_coeffs": _dist(cam),
        }
    camera["imu"] = {
        "gyroscope_noise_density": imu.gyro_noise_density,
        "gyroscope_random_walk": imu.gyro_random_walk,
        "accelerometer_noise_density": imu.accel_noise_density,
        "accelerometer_random_walk": imu.accel_random_walk,
        "rate": float(imu.rate),
    }
    vo_cfg: dict[str, Any] = {
        "plnet": {"use_superpoint": 1, "max_keypoints": 400, "keypoint_threshold": 0.004,
                  "remove_borders": 4, "line_threshold": 0.75, "line_length_threshold": 50},
        "point_matcher": {"matcher": 0, "image_width": c0.width, "image_height": c0.height,
                          "onnx_file": "superpoint_lightglue.onnx", "engine_file": "superpoint_lightglue.engine"},
        "keyframe": {"min_init_stereo_feature": 90, "lost_num_match": 10, "min_num_match": 30,
                     "max_num_match": 80, "tracking_point_rate": 0.65, "tracking_parallax_rate": 0.1},
        "optimization": {"tracking": {"mono_point": 50, "stereo_point": 75, "mono_line": 50,
                                      "stereo_line": 75, "rate": 0.5},
                         "backend": {"mono_point": 50, "stereo_point": 75, "mono_line": 50,
                                     "stereo_line": 75, "rate": 0.5}},
    }
    for key, value in vo.items():
        vo_cfg[key] = value
    return {
        "camera": _dump(out / "camera.yaml", camera, opencv_header=True),
        "vo": _dump(out / "vo_vio_gym.yaml", vo_cfg, opencv_header=True),
    }


# -- ORB-SLAM3 upstream -------------------------------------------------------------------------------
def write_orbslam3(folder: str | PathLike[str], calibration: Calibration, *,
                   frame_times: Any = None, options: Mapping[str, Any] | None = None) -> dict[str, Path]:
    """ORB-SLAM3 settings and the timestamps file (ns, one per line) of its EuRoC examples."""
    from vio_gym_adapters.orbslam3.settings import OrbSlam3Options, write_settings

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    files = {"settings": write_settings(out / "orbslam3_settings.yaml", calibration,
                                        OrbSlam3Options.from_dict(options))}
    if frame_times is not None:
        ns = [str(int(round(float(t) * 1e9))) for t in np.asarray(frame_times).reshape(-1)]
        atomic_write(out / "times.txt", "\n".join(ns) + "\n")
        files["times"] = out / "times.txt"
    return files


DIALECTS: dict[str, Callable[..., dict[str, Path]]] = {
    "openvins": write_openvins,
    "schurvins": write_schurvins,
    "airslam": write_airslam,
    "orbslam3": write_orbslam3,
}


def write_dialect(name: str, folder: str | PathLike[str], calibration: Calibration, **options: Any) -> dict[str, Path]:
    """Write dialect ``name`` (one of :data:`DIALECTS`) into ``folder``."""
    if name not in DIALECTS:
        raise CalibrationError(f"unknown calibration dialect {name!r}; known: {sorted(DIALECTS)}",
                               field="config.dialect")
    return DIALECTS[name](folder, calibration, **options)
