"""Sevensense Alphasense calibration YAML (the maplab "ncamera" layout).

Layout read::

    cameras:                      # or ncameras: {cameras: [...]}
      - camera:
          label: cam0
          image_width: 720
          image_height: 540
          type: pinhole
          intrinsics: {rows: 4, cols: 1, data: [fu, fv, cu, cv]}
          distortion:
            type: equidistant
            parameters: {rows: 4, cols: 1, data: [k2, k3, k4, k5]}
        T_B_C: {rows: 4, cols: 4, data: [16 values, row-major]}
    imu:                          # optional, or imu_params / imus[0]
      sigmas: {acc_noise_density, acc_bias_random_walk_noise_density,
               gyro_noise_density, gyro_bias_random_walk_noise_density}

Coefficient numbering: Sevensense writes the equidistant model as
``theta_d = k1 theta + k2 theta^3 + k3 theta^5 + ...`` with k1 fixed to 1, so the four
stored values are *their* k2..k5 — which are Kalibr/OpenCV's k1..k4. vio_gym stores them
unchanged in OpenCV order: ``distortion[0]`` is OpenCV k1 = Sevensense k2, and the
paper's "k1" perturbation scales exactly that coefficient.
``T_B_C`` is the camera pose in the IMU frame, as vio_gym stores it.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.kalibr import matrix4, need, numbers, read_yaml
from vio_gym.errors import CalibrationError

#: Sevensense's names of the four stored equidistant coefficients, in stored order ...
SEVENSENSE_COEFFICIENTS = ("k2", "k3", "k4", "k5")
#: ... and the OpenCV/Kalibr names of the same four (vio_gym's ``distortion`` order).
OPENCV_COEFFICIENTS = ("k1", "k2", "k3", "k4")

_DIST = {"equidistant": "equidistant", "radial-tangential": "radtan", "radtan": "radtan", "none": "none"}


def _camera_list(d: Any, file: Path) -> list[Any]:
    if isinstance(d, dict) and isinstance(d.get("ncameras"), dict):
        d = d["ncameras"]
    if isinstance(d, dict) and "cameras" in d:
        cams = d["cameras"]
    elif isinstance(d, list):
        cams = d
    else:
        raise CalibrationError("missing key", file=file, field="cameras")
    if not isinstance(cams, list) or not cams:
        raise CalibrationError("must be a non-empty list", file=file, field="cameras")
    return cams


def _imu(d: Any, file: Path, rate: float | None) -> ImuCalibration:
    block = None
    if isinstance(d, dict):
        for key in ("imu", "imu_params"):
            if isinstance(d.get(key), dict):
                block, where = d[key], key
        if block is None and isinstance(d.get("imus"), list) and d["imus"]:
            block, where = d["imus"][0], "imus[0]"
        if block is None and isinstance(d.get("sigmas"), dict):
            block, where = d, ""
    if block is None:
        return ImuCalibration() if rate is None else ImuCalibration(rate=rate)
    if isinstance(block.get("imu"), dict):  # imus: [{imu: {sigmas: ...}}]
        block, where = block["imu"], f"{where}.imu"
    sig = need(block, "sigmas", where, file)
    sw = f"{where}.sigmas" if where else "sigmas"
    try:
        return ImuCalibration(
            rate=float(rate or block.get("rate", block.get("update_rate", 200.0))),
            accel_noise_density=need(sig, "acc_noise_density", sw, file),
            accel_random_walk=need(sig, "acc_bias_random_walk_noise_density", sw, file),
            gyro_noise_density=need(sig, "gyro_noise_density", sw, file),
            gyro_random_walk=need(sig, "gyro_bias_random_walk_noise_density", sw, file),
        )
    except CalibrationError as exc:
        if exc.file is None:
            raise CalibrationError(exc.message, file=file, field=exc.field) from None
        raise
    except (TypeError, ValueError) as exc:  # a rate that is not a number
        raise CalibrationError(f"malformed values ({exc})", file=file, field=where or "rate") from None


def read_sevensense(path: str | PathLike[str], *, imu: str | PathLike[str] | None = None,
                    imu_rate: float | None = None) -> Calibration:
    """A :class:`Calibration` from a Sevensense YAML (IMU sigmas from ``imu`` or the same file)."""
    path = Path(path)
    d = read_yaml(path)
    cams = []
    for i, entry in enumerate(_camera_list(d, path)):
        where = f"cameras[{i}]"
        cam = need(entry, "camera", where, path)
        cw = f"{where}.camera"
        if not isinstance(cam, dict):
            raise CalibrationError("must be a mapping", file=path, field=cw)
        ctype = str(cam.get("type", "pinhole"))
        if ctype != "pinhole":
            raise CalibrationError(f"unsupported camera type {ctype!r} (only pinhole)", file=path, field=f"{cw}.type")
        intr = numbers(need(cam, "intrinsics", cw, path), f"{cw}.intrinsics", path, 4)
        dist = need(cam, "distortion", cw, path)
        dtype = str(need(dist, "type", f"{cw}.distortion", path))
        if dtype not in _DIST:
            raise CalibrationError(f"unknown distortion type {dtype!r}", file=path, field=f"{cw}.distortion.type")
        model = _DIST[dtype]
        coeffs = [] if model == "none" else numbers(need(dist, "parameters", f"{cw}.distortion", path),
                                                    f"{cw}.distortion.parameters", path, 4)
        T = matrix4(need(entry, "T_B_C", where, path), f"{where}.T_B_C", path)
        try:
            cams.append(CameraCalibration(
                width=int(need(cam, "image_width", cw, path)), height=int(need(cam, "image_height", cw, path)),
                intrinsics=tuple(intr), distortion_model=model, distortion=tuple(coeffs), T_B_C=T,
                name=str(cam.get("label", f"cam{i}")),
            ))
        except CalibrationError as exc:
            raise CalibrationError(exc.message, file=path, field=f"{where}:{exc.field}") from None
        except (TypeError, ValueError) as exc:  # image_width / image_height not integers
            raise CalibrationError(f"malformed values ({exc})", file=path, field=cw) from None
    imu_cal = _imu(read_yaml(imu), Path(imu), imu_rate) if imu is not None else _imu(d, path, imu_rate)
    return Calibration(cameras=tuple(cams), imu=imu_cal)


def sevensense_dict(cal: Calibration) -> dict[str, Any]:
    """Sevensense YAML content for ``cal`` (coefficients stored as their k2..k5)."""
    cams = []
    for c in cal.cameras:
        cams.append({
            "camera": {
                "label": c.name, "image_width": c.width, "image_height": c.height, "type": "pinhole",
                "intrinsics": {"rows": 4, "cols": 1, "data": list(c.intrinsics)},
                "distortion": {
                    "type": {"radtan": "radial-tangential"}.get(c.distortion_model, c.distortion_model),
                    "parameters": {"rows": len(c.distortion), "cols": 1, "data": list(c.distortion)},
                },
            },
            "T_B_C": {"rows": 4, "cols": 4, "data": c.T_B_C.reshape(-1).tolist()},
        })
    imu = cal.imu
    return {
        "cameras": cams,
        "imu": {"rate": imu.rate, "sigmas": {
            "acc_noise_density": imu.accel_noise_density,
            "acc_bias_random_walk_noise_density": imu.accel_random_walk,
            "gyro_noise_density": imu.gyro_noise_density,
            "gyro_bias_random_walk_noise_density": imu.gyro_random_walk,
        }},
    }


def write_sevensense(cal: Calibration, path: str | PathLike[str]) -> Path:
    """Write ``cal`` as a Sevensense YAML (atomically)."""
    import yaml

    from vio_gym.atomic import atomic_write

    return atomic_write(path, yaml.safe_dump(sevensense_dict(cal), sort_keys=False))
