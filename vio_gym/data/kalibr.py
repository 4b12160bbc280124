"""Kalibr calibration files: ``camchain[-imucam].yaml`` and ``imu.yaml``.

Kalibr stores ``T_cam_imu`` (the IMU in the camera frame), so ``T_B_C = inv(T_cam_imu)``;
a camchain without IMU has only ``T_cn_cnm1`` (camera n from camera n-1), and cam0 is
then taken as the body frame. ``timeshift_cam_imu`` is vio_gym's ``time_offset``
(``t_imu = t_cam + shift``). Distortion: ``radtan`` (k1 k2 p1 p2) or ``equidistant``
(k1 k2 k3 k4), both in OpenCV order, as vio_gym stores them.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.errors import CalibrationError
from vio_gym.geometry import inv_T

_DISTORTION = {"radtan": "radtan", "plumb_bob": "radtan", "equidistant": "equidistant", "fisheye": "equidistant", "none": "none"}


def read_yaml(path: str | PathLike[str]) -> Any:
    """Parse a YAML file; errors name the file and line."""
    from vio_gym.yaml_input import load_yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark would hide %YAML:1.0
    except FileNotFoundError:
        raise CalibrationError("calibration file not found", file=path) from None
    except (IsADirectoryError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"not a YAML text file ({exc.__class__.__name__})", file=path) from None
    # OpenCV FileStorage YAML starts with a %YAML:1.0 directive PyYAML rejects
    if text.startswith("%YAML:"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    return load_yaml(text, error=CalibrationError, file=path)


def need(d: Any, key: str, where: str, file: Path) -> Any:
    """``d[key]`` or a CalibrationError naming ``where.key`` in ``file``."""
    if not isinstance(d, dict):
        raise CalibrationError("must be a mapping", file=file, field=where)
    if key not in d:
        raise CalibrationError("missing key", file=file, field=f"{where}.{key}" if where else key)
    return d[key]


def numbers(value: Any, field: str, file: Path, n: int) -> list[float]:
    """``n`` numbers of a calibration value: a (nested) list, or a ``{rows, cols, data}``
    block (EuRoC, maplab/Sevensense, OpenCV); errors name ``field`` in ``file``."""
    if isinstance(value, dict):
        if value.get("data") is None:
            raise CalibrationError("missing key", file=file, field=f"{field}.data")
        value, field = value["data"], f"{field}.data"
    try:
        vals = [float(x) for x in np.asarray(value, dtype=np.float64).reshape(-1)]
    except (TypeError, ValueError):
        raise CalibrationError("not a list of numbers", file=file, field=field) from None
    if len(vals) != n:
        raise CalibrationError(f"expected {n} values, got {len(vals)}", file=file, field=field)
    return vals


def matrix4(value: Any, field: str, file: Path) -> np.ndarray:
    """A 4x4 transform (row-major) from a list or a ``{rows, cols, data}`` block."""
    return np.array(numbers(value, field, file, 16)).reshape(4, 4)


def read_camchain(path: str | PathLike[str]) -> tuple[list[CameraCalibration], float, dict[str, str]]:
    """Cameras of a Kalibr camchain; returns ``(cameras, timeshift_cam_imu, {camN: rostopic})``."""
    path = Path(path)
    d = read_yaml(path)
    if not isinstance(d, dict) or "cam0" not in d:
        raise CalibrationError("not a Kalibr camchain (no cam0 key)", file=path, field="cam0")
    cams: list[CameraCalibration] = []
    topics: dict[str, str] = {}
    shift = 0.0
    T_B_prev = np.eye(4)
    i = 0
    while f"cam{i}" in d:
        name = f"cam{i}"
        c = d[name]
        model = need(c, "camera_model", name, path)
        if model != "pinhole":
            raise CalibrationError(f"unsupported camera_model {model!r} (only pinhole)", file=path, field=f"{name}.camera_model")
        intr = need(c, "intrinsics", name, path)
        dm = str(need(c, "distortion_model", name, path))
        if dm not in _DISTORTION:
            raise CalibrationError(f"unknown distortion_model {dm!r}", file=path, field=f"{name}.distortion_model")
        coeffs = need(c, "distortion_coeffs", name, path)
        res = need(c, "resolution", name, path)
        if "T_cam_imu" in c:
            T_B_C = inv_T(matrix4(c["T_cam_imu"], f"{name}.T_cam_imu", path))
        elif i == 0:
            T_B_C = np.eye(4)
        else:
            T_cn_cnm1 = matrix4(need(c, "T_cn_cnm1", name, path), f"{name}.T_cn_cnm1", path)
            T_B_C = T_B_prev @ inv_T(T_cn_cnm1)
        if i == 0:
            try:
                shift = float(c.get("timeshift_cam_imu", 0.0))
            except (TypeError, ValueError):
                raise CalibrationError(f"expected seconds, got {c['timeshift_cam_imu']!r}", file=path,
                                       field=f"{name}.timeshift_cam_imu") from None
        if "rostopic" in c:
            topics[name] = str(c["rostopic"])
        try:
            cams.append(CameraCalibration(
                width=int(res[0]), height=int(res[1]), intrinsics=tuple(intr),
                distortion_model=_DISTORTION[dm], distortion=tuple(coeffs) if _DISTORTION[dm] != "none" else (),
                T_B_C=T_B_C, name=name,
            ))
        except CalibrationError as exc:
            raise CalibrationError(exc.message, file=path, field=exc.field) from None
        except (TypeError, ValueError, IndexError) as exc:
            raise CalibrationError(f"malformed values ({exc})", file=path, field=name) from None
        T_B_prev = T_B_C
        i += 1
    return cams, shift, topics


def read_imu(path: str | PathLike[str]) -> tuple[ImuCalibration, str | None]:
    """A Kalibr ``imu.yaml`` (keys under ``imu0`` or top level); returns ``(imu, rostopic)``."""
    path = Path(path)
    d = read_yaml(path)
    where = "imu0" if isinstance(d, dict) and "imu0" in d else ""
    block = d.get("imu0") if where else d
    vals = {}
    for ours, theirs in (
        ("accel_noise_density", "accelerometer_noise_density"),
        ("accel_random_walk", "accelerometer_random_walk"),
        ("gyro_noise_density", "gyroscope_noise_density"),
        ("gyro_random_walk", "gyroscope_random_walk"),
        ("rate", "update_rate"),
    ):
        vals[ours] = need(block, theirs, where, path)
    try:
        imu = ImuCalibration(**vals)
    except CalibrationError as exc:
        raise CalibrationError(exc.message, file=path, field=exc.field) from None
    topic = block.get("rostopic") if isinstance(block, dict) else None
    return imu, topic


def read_kalibr(camchain: str | PathLike[str], imu: str | PathLike[str] | None = None) -> Calibration:
    """A :class:`Calibration` from a camchain and an imu.yaml (the noise model).

    A camchain holds no IMU noise figures: without ``imu`` this is an error, unless
    ``imu="defaults"`` asks for vio_gym's defaults (then reported as a warning).
    """
    from vio_gym.errors import warn_data

    cams, shift, _ = read_camchain(camchain)
    if imu is None:
        raise CalibrationError("a camchain holds no IMU noise figures: give the Kalibr imu.yaml "
                               "(imu=FILE, imu_calibration=) or ask for vio_gym's defaults (imu='defaults')",
                               file=camchain, field="imu")
    if str(imu) == "defaults":
        imu_cal = ImuCalibration()
        figures = ", ".join(f"{k} {v:g}" for k, v in imu_cal.to_dict().items())
        warn_data(f"no IMU noise file: vio_gym's defaults used as asked ({figures})", file=camchain,
                  field="imu", stacklevel=2)
    else:
        imu_cal = read_imu(imu)[0]
    return Calibration(cameras=tuple(cams), imu=imu_cal, time_offset=shift)


def camchain_dict(cal: Calibration, topics: dict[str, str] | None = None) -> dict[str, Any]:
    """Kalibr ``camchain-imucam.yaml`` content for ``cal``."""
    out: dict[str, Any] = {}
    for i, c in enumerate(cal.cameras):
        d: dict[str, Any] = {
            "T_cam_imu": inv_T(c.T_B_C).tolist(),
            "camera_model": "pinhole",
            "distortion_coeffs": list(c.distortion) or [0.0, 0.0, 0.0, 0.0],
            "distortion_model": c.distortion_model if c.distortion_model != "none" else "radtan",
            "intrinsics": list(c.intrinsics),
            "resolution": [c.width, c.height],
            "timeshift_cam_imu": cal.time_offset,
        }
        if i > 0:
            d["T_cn_cnm1"] = (inv_T(c.T_B_C) @ cal.cameras[i - 1].T_B_C).tolist()
            d["cam_overlaps"] = [i - 1]
        if topics and f"cam{i}" in topics:
            d["rostopic"] = topics[f"cam{i}"]
        out[f"cam{i}"] = d
    return out


def imu_dict(cal: Calibration, topic: str | None = None) -> dict[str, Any]:
    """Kalibr ``imu.yaml`` content for ``cal.imu``."""
    imu = cal.imu
    d: dict[str, Any] = {
        "accelerometer_noise_density": imu.accel_noise_density,
        "accelerometer_random_walk": imu.accel_random_walk,
        "gyroscope_noise_density": imu.gyro_noise_density,
        "gyroscope_random_walk": imu.gyro_random_walk,
        "update_rate": imu.rate,
    }
    if topic:
        d["rostopic"] = topic
    return {"imu0": d}


def write_kalibr(cal: Calibration, folder: str | PathLike[str], *, topics: dict[str, str] | None = None) -> tuple[Path, Path]:
    """Write ``camchain-imucam.yaml`` and ``imu.yaml`` into ``folder`` (atomically)."""
    import yaml

    from vio_gym.atomic import atomic_write

    folder = Path(folder)
    a = atomic_write(folder / "camchain-imucam.yaml", yaml.safe_dump(camchain_dict(cal, topics), sort_keys=False))
    b = atomic_write(folder / "imu.yaml", yaml.safe_dump(imu_dict(cal, (topics or {}).get("imu")), sort_keys=False))
    return a, b
