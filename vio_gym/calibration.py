"""Sensor calibration: cameras (pinhole + radtan/equidistant), IMU noise, frames.

Units and frames:
- ``T_B_C``: camera pose in the IMU (body) frame B, 4x4 (Kalibr ``T_imu_cam``,
  ORB-SLAM3 ``IMU.T_b_c1``, Sevensense ``T_B_C``). Cameras use the OpenCV frame
  (x right, y down, z forward).
- ``T_B_G``: pose of the ground-truth frame G in B, so an estimate of ``T_W_B`` compares
  with ground truth ``T_W_G`` as ``T_W_B @ T_B_G``.
- IMU noise densities are continuous-time (Kalibr) values: gyroscope rad/s/sqrt(Hz),
  accelerometer m/s^2/sqrt(Hz); random walks rad/s^2/sqrt(Hz) and m/s^3/sqrt(Hz).
- ``time_offset``: Kalibr ``timeshift_cam_imu`` in seconds, ``t_imu = t_cam + time_offset``.

All objects are frozen and validated on construction: an invalid value raises
:class:`vio_gym.errors.CalibrationError` naming the field. Use :meth:`replace` to derive
a changed copy (validated again).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from vio_gym.errors import CalibrationError, check_number
from vio_gym.geometry import inv_T, is_rigid

#: Number of coefficients of each distortion model, in OpenCV / Kalibr order.
DISTORTION_SIZES: dict[str, int] = {
    "none": 0,
    "radtan": 4,  # k1 k2 p1 p2
    "equidistant": 4,  # k1 k2 k3 k4 (Kannala-Brandt / OpenCV fisheye)
}


def _frozen_matrix(value: Any, name: str) -> np.ndarray:
    try:
        T = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"not a 4x4 matrix of numbers ({exc})", field=name) from None
    if T.shape != (4, 4):
        raise CalibrationError(f"expected a 4x4 matrix, got shape {T.shape}", field=name)
    if not is_rigid(T, tol=1e-5):
        raise CalibrationError(
            "not a rigid transform (rotation must be orthonormal with det +1, "
            "last row 0 0 0 1)",
            field=name,
        )
    T.setflags(write=False)
    return T


def _finite(value: Any, name: str, *, positive: bool = False, nonneg: bool = False) -> float:
    low = 0.0 if positive or nonneg else None
    return check_number(value, name, error=CalibrationError, low=low, low_open=positive)


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """One pinhole camera.

    Args:
        width, height: image size in pixels.
        intrinsics: ``(fx, fy, cx, cy)`` in pixels.
        distortion_model: ``"radtan"`` (k1 k2 p1 p2), ``"equidistant"`` (k1 k2 k3 k4) or
            ``"none"``.
        distortion: coefficients in the model's order.
        T_B_C: camera pose in the IMU frame (4x4).
        model: projection model; only ``"pinhole"``.
        name: label (``cam0``, ``cam1``), used in messages and exported files.
    """

    width: int
    height: int
    intrinsics: tuple[float, float, float, float]
    distortion_model: str = "none"
    distortion: tuple[float, ...] = ()
    T_B_C: np.ndarray = field(default_factory=lambda: np.eye(4))
    model: str = "pinhole"
    name: str = "cam"

    def __post_init__(self) -> None:
        n = self.name
        for attr in ("width", "height"):
            v = getattr(self, attr)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise CalibrationError(f"must be a positive integer, got {v!r}", field=f"{n}.{attr}")
            object.__setattr__(self, attr, int(v))
        if self.model != "pinhole":
            raise CalibrationError(
                f"unsupported camera model {self.model!r} (only 'pinhole')", field=f"{n}.model"
            )
        try:
            intr = tuple(float(x) for x in self.intrinsics)
        except (TypeError, ValueError):
            raise CalibrationError(
                f"expected [fx, fy, cx, cy], got {self.intrinsics!r}", field=f"{n}.intrinsics"
            ) from None
        if len(intr) != 4:
            raise CalibrationError(
                f"expected 4 values [fx, fy, cx, cy], got {len(intr)}", field=f"{n}.intrinsics"
            )
        fx, fy, cx, cy = intr
        _finite(fx, f"{n}.intrinsics.fx", positive=True)
        _finite(fy, f"{n}.intrinsics.fy", positive=True)
        _finite(cx, f"{n}.intrinsics.cx")
        _finite(cy, f"{n}.intrinsics.cy")
        object.__setattr__(self, "intrinsics", intr)
        if self.distortion_model not in DISTORTION_SIZES:
            raise CalibrationError(
                f"unknown distortion model {self.distortion_model!r}; expected one of "
                f"{sorted(DISTORTION_SIZES)}",
                field=f"{n}.distortion_model",
            )
        try:
            dist = tuple(float(x) for x in self.distortion)
        except (TypeError, ValueError):
            raise CalibrationError(
                f"expected a list of numbers, got {self.distortion!r}", field=f"{n}.distortion"
            ) from None
        want = DISTORTION_SIZES[self.distortion_model]
        if len(dist) != want:
            raise CalibrationError(
                f"model {self.distortion_model!r} needs {want} coefficients, got {len(dist)}",
                field=f"{n}.distortion",
            )
        for i, d in enumerate(dist):
            _finite(d, f"{n}.distortion[{i}]")
        object.__setattr__(self, "distortion", dist)
        object.__setattr__(self, "T_B_C", _frozen_matrix(self.T_B_C, f"{n}.T_B_C"))

    # -- derived values -------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        fx, fy, cx, cy = self.intrinsics
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def resolution(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return (self.width, self.height)

    @property
    def T_C_B(self) -> np.ndarray:
        """IMU pose in the camera frame."""
        return inv_T(self.T_B_C)

    def replace(self, **changes: Any) -> CameraCalibration:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    # -- projection -----------------------------------------------------------------
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Distort normalised image coordinates (N,2) -> distorted normalised (N,2)."""
        xy = np.asarray(xy, dtype=np.float64)
        x, y = xy[..., 0], xy[..., 1]
        d = self.distortion
        if self.distortion_model == "none":
            return xy.copy()
        if self.distortion_model == "radtan":
            k1, k2, p1, p2 = d
            r2 = x * x + y * y
            radial = 1.0 + k1 * r2 + k2 * r2 * r2
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            return np.stack([xd, yd], axis=-1)
        k1, k2, k3, k4 = d
        r = np.sqrt(x * x + y * y)
        theta = np.arctan(r)
        t2 = theta * theta
        theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        scale = np.where(r > 1e-12, theta_d / np.maximum(r, 1e-12), 1.0)
        return np.stack([x * scale, y * scale], axis=-1)

    def project(self, P_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project points in the camera frame (N,3) to pixels (N,2).

        Returns ``(uv, valid)`` where ``valid`` marks points in front of the camera
        (z > 1 mm) that land inside the image.
        """
        P = np.asarray(P_C, dtype=np.float64)
        z = P[..., 2]
        front = z > 1e-3
        zs = np.where(front, z, 1.0)
        xy = P[..., :2] / zs[..., None]
        xyd = self.distort(xy)
        fx, fy, cx, cy = self.intrinsics
        uv = np.stack([fx * xyd[..., 0] + cx, fy * xyd[..., 1] + cy], axis=-1)
        inside = (
            (uv[..., 0] >= 0)
            & (uv[..., 0] <= self.width - 1)
            & (uv[..., 1] >= 0)
            & (uv[..., 1] <= self.height - 1)
        )
        return uv, front & inside

    def undistort_points(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (N,2) -> undistorted normalised coordinates (N,2) (x/z, y/z)."""
        import cv2

        uv = np.ascontiguousarray(np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2))
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        if self.distortion_model == "equidistant":
            out = cv2.fisheye.undistortPoints(uv, self.K, np.array(self.distortion))
        else:
            dist = np.array(self.distortion) if self.distortion else None
            out = cv2.undistortPoints(
                uv, self.K, dist, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)
            )
        return out.reshape(-1, 2)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "model": self.model,
            "width": self.width,
            "height": self.height,
            "intrinsics": list(self.intrinsics),
            "distortion_model": self.distortion_model,
            "distortion": list(self.distortion),
            "T_B_C": self.T_B_C.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, name: str = "cam") -> CameraCalibration:
        d = dict(d)
        name = d.pop("name", name)
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise CalibrationError(f"unknown key(s) {sorted(unknown)}", field=name)
        for key in ("width", "height", "intrinsics"):
            if key not in d:
                raise CalibrationError("missing key", field=f"{name}.{key}")
        return cls(name=name, **d)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CameraCalibration) and self.to_dict() == other.to_dict()

    __hash__ = object.__hash__


@dataclass(frozen=True, eq=False)
class ImuCalibration:
    """IMU noise model, continuous-time (Kalibr) units, and sample rate (Hz)."""

    rate: float = 200.0
    gyro_noise_density: float = 1.0e-3  # rad/s/sqrt(Hz)
    gyro_random_walk: float = 1.0e-5  # rad/s^2/sqrt(Hz)
    accel_noise_density: float = 1.0e-2  # m/s^2/sqrt(Hz)
    accel_random_walk: float = 1.0e-4  # m/s^3/sqrt(Hz)

    def __post_init__(self) -> None:
        object.__setattr__(self, "rate", _finite(self.rate, "imu.rate", positive=True))
        for f in ("gyro_noise_density", "gyro_random_walk", "accel_noise_density", "accel_random_walk"):
            object.__setattr__(self, f, _finite(getattr(self, f), f"imu.{f}", nonneg=True))

    def replace(self, **changes: Any) -> ImuCalibration:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ImuCalibration:
        if not isinstance(d, dict):
            raise CalibrationError(f"must be a mapping, got {d!r}", field="imu")
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise CalibrationError(f"unknown key(s) {sorted(unknown)}", field="imu")
        return cls(**d)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ImuCalibration) and self.to_dict() == other.to_dict()

    __hash__ = object.__hash__


@dataclass(frozen=True, eq=False)
class Calibration:
    """Calibration of a stereo-inertial rig and of its ground truth.

    Args:
        cameras: camera calibrations, ``cameras[0]`` the left (reference) camera.
        imu: IMU noise model.
        T_B_G: pose of the ground-truth frame G in the IMU frame B.
        time_offset: ``t_imu = t_cam + time_offset`` (s), Kalibr's ``timeshift_cam_imu``.
        T_B_G_assumed: True when the file read gave no ground-truth frame and ``T_B_G`` is
            the identity by assumption (a Kalibr camchain never gives one; set by
            :func:`vio_gym.data.calibration_files.load_calibration`, which the recorded
            sources use, not by :meth:`from_dict`: a synthetic rig's identity is its truth). Sequences with
            ground truth warn about it, and the silent-divergence test, which compares
            motions in that frame, is skipped. Giving ``T_B_G`` (:meth:`replace`) clears it.
    """

    cameras: tuple[CameraCalibration, ...]
    imu: ImuCalibration = field(default_factory=ImuCalibration)
    T_B_G: np.ndarray = field(default_factory=lambda: np.eye(4))
    time_offset: float = 0.0
    T_B_G_assumed: bool = False

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise CalibrationError("at least one camera is required", field="cameras")
        for i, c in enumerate(cams):
            if not isinstance(c, CameraCalibration):
                raise CalibrationError("not a CameraCalibration", field=f"cameras[{i}]")
        object.__setattr__(self, "cameras", cams)
        if not isinstance(self.imu, ImuCalibration):
            raise CalibrationError("not an ImuCalibration", field="imu")
        object.__setattr__(self, "T_B_G", _frozen_matrix(self.T_B_G, "T_B_G"))
        object.__setattr__(self, "time_offset", _finite(self.time_offset, "time_offset"))
        if not isinstance(self.T_B_G_assumed, (bool, np.bool_)):
            raise CalibrationError(f"must be true or false, got {self.T_B_G_assumed!r}", field="T_B_G_assumed")
        object.__setattr__(self, "T_B_G_assumed", bool(self.T_B_G_assumed))

    @property
    def stereo(self) -> bool:
        return len(self.cameras) >= 2

    @property
    def T_C0_C1(self) -> np.ndarray:
        """Pose of camera 1 in camera 0 (the stereo extrinsic)."""
        if not self.stereo:
            raise CalibrationError("calibration has one camera; no stereo extrinsic", field="cameras")
        return inv_T(self.cameras[0].T_B_C) @ self.cameras[1].T_B_C

    @property
    def baseline(self) -> float:
        """Stereo baseline in metres."""
        return float(np.linalg.norm(self.T_C0_C1[:3, 3]))

    def replace(self, **changes: Any) -> Calibration:
        """A validated copy with some fields changed (a new ``T_B_G`` is a given one)."""
        if "T_B_G" in changes:
            changes.setdefault("T_B_G_assumed", False)
        return dataclasses.replace(self, **changes)

    def with_camera(self, index: int, camera: CameraCalibration) -> Calibration:
        cams = list(self.cameras)
        cams[index] = camera
        return self.replace(cameras=tuple(cams))

    def to_dict(self) -> dict[str, Any]:
        d = {
            "cameras": [c.to_dict() for c in self.cameras],
            "imu": self.imu.to_dict(),
            "T_B_G": self.T_B_G.tolist(),
            "time_offset": self.time_offset,
        }
        if self.T_B_G_assumed:  # only then: every other calibration's dict is as before
            d["T_B_G_assumed"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, file: str | PathLike[str] | None = None) -> Calibration:
        """Build from :meth:`to_dict` output; errors name ``file`` and the field."""
        try:
            if not isinstance(d, dict):
                raise CalibrationError("top level must be a mapping")
            unknown = set(d) - {"cameras", "imu", "T_B_G", "time_offset", "T_B_G_assumed"}
            if unknown:
                raise CalibrationError(f"unknown key(s) {sorted(unknown)}")
            if "cameras" not in d:
                raise CalibrationError("missing key", field="cameras")
            if not isinstance(d["cameras"], list):
                raise CalibrationError("must be a list", field="cameras")
            cams = tuple(
                CameraCalibration.from_dict(c, name=f"cam{i}") if isinstance(c, dict)
                else _raise(CalibrationError("must be a mapping", field=f"cameras[{i}]"))
                for i, c in enumerate(d["cameras"])
            )
            imu = ImuCalibration.from_dict(d.get("imu", {}))
            return cls(
                cameras=cams,
                imu=imu,
                T_B_G=d.get("T_B_G", np.eye(4)),
                time_offset=d.get("time_offset", 0.0),
                T_B_G_assumed=d.get("T_B_G_assumed", False),
            )
        except CalibrationError as exc:
            if file is not None and exc.file is None:
                raise CalibrationError(exc.message, file=file, field=exc.field, line=exc.line) from None
            raise

    def to_yaml(self, path: str | PathLike[str]) -> None:
        """Write vio_gym's own calibration YAML (atomically)."""
        import yaml

        from vio_gym.atomic import atomic_write

        atomic_write(path, yaml.safe_dump(self.to_dict(), sort_keys=False))

    @classmethod
    def from_yaml(cls, path: str | PathLike[str]) -> Calibration:
        """Read vio_gym's own calibration YAML; malformed files raise CalibrationError.

        A relative ``scenarios/rigs/NAME.yaml`` that names no file in the current folder is
        the rig vio_gym ships under that name (:func:`shipped_rig`)."""
        from vio_gym.yaml_input import load_yaml

        path = shipped_rig(path) or path
        try:
            with open(path, encoding="utf-8") as fh:
                text = fh.read()
        except FileNotFoundError:
            raise CalibrationError("file not found", file=path) from None
        except (IsADirectoryError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"not a YAML text file ({exc.__class__.__name__})", file=path) from None
        return cls.from_dict(load_yaml(text, error=CalibrationError, file=path), file=path)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Calibration) and self.to_dict() == other.to_dict()

    __hash__ = object.__hash__


def shipped_rig(path: str | PathLike[str]) -> Path | None:
    """The rig file vio_gym ships that a relative ``scenarios/rigs/NAME.yaml`` names, where
    no such file is in the current folder (else None: read ``path`` as given).

    The repository keeps its rigs in ``scenarios/rigs/`` and the installed package has them
    beside its bundled scenarios, so a scenario's ``calibration:
    scenarios/rigs/alphasense_core.yaml`` reads the same file run from the repository's
    root, from any folder with the package installed, or on a Dask or Ray worker started
    elsewhere. Only a file of vio_gym's own is found this way."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return None
    parts = PurePosixPath(str(path).replace("\\", "/")).parts
    if len(parts) != 3 or parts[:2] != ("scenarios", "rigs") or parts[2] in ("..", "."):
        return None
    from vio_gym.sweep.scenario import bundled_dir

    shipped = bundled_dir() / "rigs" / parts[2]
    return shipped if shipped.is_file() else None


def _raise(exc: Exception):
    raise exc
