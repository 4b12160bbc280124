"""Sevensense Alphasense calibration YAML (the vendor's ``7s_sensors.yaml``, maplab layout).

Layouts read (all three are found in the wild)::

    ncameras:                         # the vendor file: a LIST of camera rigs
      - id: 5db0...                   #   (each an NCAMERA of maplab)
        label: ncamera
        cameras:
          - T_B_C: {rows: 4, cols: 4, data: [16 values, row-major]}
            camera:
              label: /alphasense_driver_ros/cam0    # the driver's topic, as labels go
              image_width: 1440
              image_height: 1080
              type: pinhole
              intrinsics: {rows: 4, cols: 1, data: [fu, fv, cu, cv]}
              distortion:
                type: equidistant
                parameters: {rows: 4, cols: 1, data: [k2, k3, k4, k5]}
              line-delay-nanoseconds: 0
    sensors:                          # IMU noise (and other sensors) as maplab sensors
      - sensor_type: IMU
        id: 2da7...
        hardware_id: /alphasense_driver_ros/imu
        sigmas: {acc_noise_density, acc_bias_random_walk_noise_density,
                 gyro_noise_density, gyro_bias_random_walk_noise_density}
      - sensor_type: ODOMETRY_6DOF    # optional: the frame the ground truth is given in
        id: 9f1c...
        label: base
    extrinsics:                       # optional, maplab: T_B_S of a sensor in a base sensor
      - {sensor_id: 9f1c..., base_sensor_id: 2da7..., T_B_S: {rows: 4, cols: 4, data: [...]}}

and the older ones: ``ncameras: {cameras: [...]}`` (one rig as a mapping), a bare
``cameras: [...]``, IMU sigmas under ``imu:``, ``imu_params:`` or ``imus: [...]``.

Frames: ``T_B_C`` is the camera pose in its rig's frame; the body frame B of vio_gym is
the IMU. A rig with an ``extrinsics`` entry (relative to the IMU, or to a base sensor
that itself has one) is chained into the IMU frame; without one the rig frame is the
IMU's, as in the vendor file. A single ``ODOMETRY_6DOF`` sensor with an extrinsic gives
``T_B_G`` (the pose of the ground-truth frame in the IMU frame).

The IMU noise figures come from the file (or from ``imu=``). A file without them is an
error naming the missing block, unless the caller asks for vio_gym's defaults
(``imu="defaults"``), which is then reported as a :class:`~vio_gym.errors.DataWarning`;
a block missing one figure is always an error naming it. The IMU rate is read from
``rate``/``update_rate`` if present; else 200 Hz is assumed and said.

Coefficient numbering: Sevensense writes the equidistant model as
``theta_d = k1 theta + k2 theta^3 + k3 theta^5 + ...`` with k1 fixed to 1, so the four
stored values are *their* k2..k5 — which are Kalibr/OpenCV's k1..k4. vio_gym stores them
unchanged in OpenCV order: ``distortion[0]`` is OpenCV k1 = Sevensense k2, and the
paper's "k1" perturbation scales exactly that coefficient.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.kalibr import matrix4, need, numbers, read_yaml
from vio_gym.errors import CalibrationError, warn_data
from vio_gym.geometry import inv_T

#: Sevensense's names of the four stored equidistant coefficients, in stored order ...
SEVENSENSE_COEFFICIENTS = ("k2", "k3", "k4", "k5")
#: ... and the OpenCV/Kalibr names of the same four (vio_gym's ``distortion`` order).
OPENCV_COEFFICIENTS = ("k1", "k2", "k3", "k4")
#: IMU rate assumed (and reported) when the file gives none (the Alphasense driver's).
DEFAULT_IMU_RATE = 200.0
#: ``imu=`` value that asks for vio_gym's default noise figures (reported, never silent).
IMU_DEFAULTS = "defaults"

_DIST = {"equidistant": "equidistant", "radial-tangential": "radtan", "radtan": "radtan", "none": "none"}
_SIGMAS = ("acc_noise_density", "acc_bias_random_walk_noise_density", "gyro_noise_density",
           "gyro_bias_random_walk_noise_density")


def _rigs(d: Any, file: Path) -> list[tuple[str, dict, str | None]]:
    """``(where, rig, rig id)`` of every camera rig in the file."""
    out: list[tuple[str, dict, str | None]] = []
    if isinstance(d, dict):
        nc = d.get("ncameras")
        if isinstance(nc, list):
            for r, rig in enumerate(nc):
                if not isinstance(rig, dict):
                    raise CalibrationError("must be a mapping", file=file, field=f"ncameras[{r}]")
                out.append((f"ncameras[{r}]", rig, rig.get("id")))
        elif isinstance(nc, dict):
            out.append(("", nc, nc.get("id")))
        elif "cameras" in d:
            out.append(("", d, d.get("id")))
        for s, sensor in enumerate(d.get("sensors") or []):
            if isinstance(sensor, dict) and str(sensor.get("sensor_type", "")).upper() == "NCAMERA":
                out.append((f"sensors[{s}]", sensor, sensor.get("id")))
    elif isinstance(d, list):
        out.append(("", {"cameras": d}, None))
    if not out:
        raise CalibrationError("missing key (no ncameras, cameras or NCAMERA sensor)", file=file, field="cameras")
    for where, rig, _ in out:
        cams = rig.get("cameras")
        field = f"{where}.cameras" if where else "cameras"
        if not isinstance(cams, list) or not cams:
            raise CalibrationError("must be a non-empty list", file=file, field=field)
    return out


def _extrinsics(d: Any, file: Path) -> dict[str, tuple[str, np.ndarray]]:
    """``{sensor_id: (base_sensor_id, T_base_sensor)}`` of a maplab ``extrinsics`` list."""
    out: dict[str, tuple[str, np.ndarray]] = {}
    items = d.get("extrinsics") if isinstance(d, dict) else None
    if items is None:
        return out
    if not isinstance(items, list):
        raise CalibrationError("must be a list", file=file, field="extrinsics")
    for k, e in enumerate(items):
        where = f"extrinsics[{k}]"
        sid = str(need(e, "sensor_id", where, file))
        base = str(need(e, "base_sensor_id", where, file))
        out[sid] = (base, matrix4(need(e, "T_B_S", where, file), f"{where}.T_B_S", file))
    return out


def _in_imu(sensor_id: str | None, imu_id: str | None, extr: dict[str, tuple[str, np.ndarray]],
            file: Path, what: str) -> np.ndarray | None:
    """Pose of sensor ``sensor_id`` in the IMU frame through the extrinsics (None: none given)."""
    if sensor_id is None or sensor_id not in extr:
        return None

    def to_base(sid: str, seen: tuple[str, ...]) -> tuple[str, np.ndarray]:
        T = np.eye(4)
        while sid in extr:
            if sid in seen:
                raise CalibrationError(f"extrinsics of {what} form a loop", file=file, field="extrinsics")
            seen = seen + (sid,)
            base, T_b_s = extr[sid]
            T = T_b_s @ T
            sid = base
        return sid, T

    root_s, T_root_s = to_base(sensor_id, ())
    if imu_id is None:
        raise CalibrationError(f"extrinsics place {what} but the file has no IMU sensor id to refer them to",
                               file=file, field="extrinsics")
    root_i, T_root_i = to_base(imu_id, ())
    if root_s != root_i:
        raise CalibrationError(f"extrinsics of {what} do not lead to the IMU's frame", file=file, field="extrinsics")
    return inv_T(T_root_i) @ T_root_s


def _imu_block(d: Any) -> tuple[dict | None, str, str | None]:
    """``(block holding sigmas, where, imu sensor id)``."""
    if not isinstance(d, dict):
        return None, "", None
    for s, sensor in enumerate(d.get("sensors") or []):
        if isinstance(sensor, dict) and str(sensor.get("sensor_type", "")).upper() == "IMU":
            return sensor, f"sensors[{s}]", None if sensor.get("id") is None else str(sensor["id"])
    for key in ("imu", "imu_params"):
        if isinstance(d.get(key), dict):
            block, where = d[key], key
            if isinstance(block.get("imu"), dict):
                block, where = block["imu"], f"{key}.imu"
            return block, where, None if block.get("id") is None else str(block["id"])
    if isinstance(d.get("imus"), list) and d["imus"]:
        block, where = d["imus"][0], "imus[0]"
        if isinstance(block, dict) and isinstance(block.get("imu"), dict):  # imus: [{imu: {sigmas: ...}}]
            block, where = block["imu"], "imus[0].imu"
        return block, where, None
    if isinstance(d.get("sigmas"), dict):
        return d, "", None
    return None, "", None


def _rate(block: dict, where: str, given: float | None, file: Path) -> float:
    if given is not None:
        return float(given)
    for key in ("rate", "update_rate", "rate_hz", "frequency"):
        if key in block:
            try:
                return float(block[key])
            except (TypeError, ValueError):
                raise CalibrationError(f"malformed values ({block[key]!r} is not a rate in Hz)", file=file,
                                       field=where or key) from None
    warn_data(f"no IMU rate in the file: {DEFAULT_IMU_RATE:g} Hz assumed (the Alphasense driver's)",
              file=file, field=f"{where}.rate" if where else "rate", stacklevel=4)
    return DEFAULT_IMU_RATE


def _imu(d: Any, file: Path, rate: float | None, *, defaults: bool = False) -> ImuCalibration:
    block, where, _ = _imu_block(d)
    if block is None:
        if defaults:
            base = ImuCalibration() if rate is None else ImuCalibration(rate=rate)
            figures = ", ".join(f"{k} {v:g}" for k, v in base.to_dict().items())
            warn_data(f"no IMU noise figures in the file: vio_gym's defaults used as asked ({figures})",
                      file=file, field="sensors", stacklevel=4)
            return base
        raise CalibrationError(
            "no IMU noise figures (expected sensors: [{sensor_type: IMU, sigmas: ...}]); give the IMU "
            "calibration apart (imu=FILE) or ask for vio_gym's defaults (imu='defaults')",
            file=file, field="sensors")
    sig = need(block, "sigmas", where, file)
    sw = f"{where}.sigmas" if where else "sigmas"
    values = {k: need(sig, k, sw, file) for k in _SIGMAS}
    try:
        return ImuCalibration(
            rate=_rate(block, where, rate, file),
            accel_noise_density=values["acc_noise_density"],
            accel_random_walk=values["acc_bias_random_walk_noise_density"],
            gyro_noise_density=values["gyro_noise_density"],
            gyro_random_walk=values["gyro_bias_random_walk_noise_density"],
        )
    except CalibrationError as exc:
        if exc.file is None:
            raise CalibrationError(exc.message, file=file, field=f"{sw}:{exc.field}") from None
        raise


def _camera(entry: Any, where: str, path: Path, index: int) -> tuple[CameraCalibration, np.ndarray]:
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
        c = CameraCalibration(
            width=int(need(cam, "image_width", cw, path)), height=int(need(cam, "image_height", cw, path)),
            intrinsics=tuple(intr), distortion_model=model, distortion=tuple(coeffs), T_B_C=np.eye(4),
            name=str(cam.get("label") or cam.get("topic") or f"cam{index}"),
        )
    except CalibrationError as exc:
        raise CalibrationError(exc.message, file=path, field=f"{where}:{exc.field}") from None
    except (TypeError, ValueError) as exc:  # image_width / image_height not integers
        raise CalibrationError(f"malformed values ({exc})", file=path, field=cw) from None
    return c, T


def read_sevensense(path: str | PathLike[str], *, imu: str | PathLike[str] | None = None,
                    imu_rate: float | None = None) -> Calibration:
    """A :class:`Calibration` with every camera of a Sevensense/maplab YAML (see the module).

    Args:
        path: the calibration file.
        imu: a separate file with the IMU sigmas, or ``"defaults"`` for vio_gym's default
            noise figures when the file has none (reported as a warning).
        imu_rate: the IMU rate (Hz), overriding the file's.
    """
    path = Path(path)
    d = read_yaml(path)
    extr = _extrinsics(d, path)
    _, _, imu_id = _imu_block(d)
    cams = []
    for where, rig, rig_id in _rigs(d, path):
        T_imu_rig = _in_imu(None if rig_id is None else str(rig_id), imu_id, extr, path, f"rig {rig_id}")
        for i, entry in enumerate(rig["cameras"]):
            cw = f"{where}.cameras[{i}]" if where else f"cameras[{i}]"
            cam, T_rig_c = _camera(entry, cw, path, len(cams))
            T = T_rig_c if T_imu_rig is None else T_imu_rig @ T_rig_c
            try:
                cams.append(cam.replace(T_B_C=T))
            except CalibrationError as exc:
                raise CalibrationError(exc.message, file=path, field=f"{cw}.T_B_C") from None
    if imu is not None and str(imu) == IMU_DEFAULTS:
        imu_cal = _imu(d, path, imu_rate, defaults=True)
    elif imu is not None:
        imu_cal = _imu(read_yaml(imu), Path(imu), imu_rate)
    else:
        imu_cal = _imu(d, path, imu_rate)
    T_B_G = _ground_truth_frame(d, imu_id, extr, path)
    return Calibration(cameras=tuple(cams), imu=imu_cal, T_B_G=np.eye(4) if T_B_G is None else T_B_G)


def _ground_truth_frame(d: Any, imu_id: str | None, extr: dict, path: Path) -> np.ndarray | None:
    """``T_B_G`` from the single ODOMETRY_6DOF sensor's extrinsic, if the file gives one."""
    if not isinstance(d, dict):
        return None
    odo = [s for s in (d.get("sensors") or [])
           if isinstance(s, dict) and str(s.get("sensor_type", "")).upper() == "ODOMETRY_6DOF"]
    if len(odo) != 1 or odo[0].get("id") is None:
        return None
    return _in_imu(str(odo[0]["id"]), imu_id, extr, path, "the ODOMETRY_6DOF sensor")


def find_camera(cal: Calibration, name: str) -> int | None:
    """Index of the camera called ``name``: its label, or a label ending in ``/name``
    (``cam2`` finds ``/alphasense_driver_ros/cam2``), or ``name`` ending in ``/label``."""
    n = name.strip()
    for i, c in enumerate(cal.cameras):
        if c.name == n:
            return i
    hits = [i for i, c in enumerate(cal.cameras)
            if c.name.endswith("/" + n.lstrip("/")) or n.endswith("/" + c.name.lstrip("/"))]
    return hits[0] if len(hits) == 1 else None


def sevensense_dict(cal: Calibration, *, layout: str = "vendor") -> dict[str, Any]:
    """Sevensense YAML content for ``cal`` (coefficients stored as their k2..k5).

    Args:
        layout: ``vendor`` (the Alphasense Core's ``7s_sensors.yaml``: ``ncameras`` as a
            list of one rig, the IMU a ``sensors`` entry; with ``T_B_G`` not the identity,
            an ``ODOMETRY_6DOF`` sensor and its extrinsic give the ground-truth frame) or
            ``mapping`` (the older ``cameras:`` + ``imu:`` layout).
    """
    cams = []
    for c in cal.cameras:
        cams.append({
            "T_B_C": {"rows": 4, "cols": 4, "data": c.T_B_C.reshape(-1).tolist()},
            "camera": {
                "label": c.name, "image_width": c.width, "image_height": c.height, "type": "pinhole",
                "intrinsics": {"rows": 4, "cols": 1, "data": list(c.intrinsics)},
                "distortion": {
                    "type": {"radtan": "radial-tangential"}.get(c.distortion_model, c.distortion_model),
                    "parameters": {"rows": len(c.distortion), "cols": 1, "data": list(c.distortion)},
                },
                "line-delay-nanoseconds": 0,
            },
        })
    imu = cal.imu
    sigmas = {
        "acc_noise_density": imu.accel_noise_density,
        "acc_bias_random_walk_noise_density": imu.accel_random_walk,
        "gyro_noise_density": imu.gyro_noise_density,
        "gyro_bias_random_walk_noise_density": imu.gyro_random_walk,
    }
    if layout == "mapping":
        return {"cameras": cams, "imu": {"rate": imu.rate, "sigmas": sigmas}}
    if layout != "vendor":
        raise CalibrationError(f"layout must be vendor or mapping, got {layout!r}", field="layout")
    imu_id = "00000000000000000000000000000001"
    out: dict[str, Any] = {
        "ncameras": [{"cameras": cams, "id": "00000000000000000000000000000002", "label": "ncamera"}],
        "sensors": [{"sensor_type": "IMU", "id": imu_id, "hardware_id": "imu", "rate": imu.rate,
                     "sigmas": sigmas}],
    }
    if not np.array_equal(cal.T_B_G, np.eye(4)):
        gt_id = "00000000000000000000000000000003"
        out["sensors"].append({"sensor_type": "ODOMETRY_6DOF", "id": gt_id, "label": "base",
                               "description": "robot base: the frame of the ground truth"})
        out["extrinsics"] = [{"sensor_id": gt_id, "base_sensor_id": imu_id,
                              "T_B_S": {"rows": 4, "cols": 4, "data": cal.T_B_G.reshape(-1).tolist()}}]
    return out


def write_sevensense(cal: Calibration, path: str | PathLike[str], *, layout: str = "vendor") -> Path:
    """Write ``cal`` as a Sevensense YAML (atomically; see :func:`sevensense_dict`)."""
    import yaml

    from vio_gym.atomic import atomic_write

    return atomic_write(path, yaml.safe_dump(sevensense_dict(cal, layout=layout), sort_keys=False))
