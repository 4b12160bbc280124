"""ORB-SLAM3 settings files (``File.version: "1.0"``) from a believed :class:`Calibration`.

ORB-SLAM3 reads an OpenCV-YAML file; a missing required key makes it print the key and call
``exit()``, so every key its ``Settings`` class reads for the stereo-inertial sensor is
written, the ``Viewer.*`` keys included (required even without a viewer).

Camera model rule: ``radtan`` (or ``none``) -> ``Camera.type: "PinHole"`` with
``k1 k2 p1 p2`` (ORB-SLAM3 then rectifies the stereo pair itself); ``equidistant`` ->
``"KannalaBrandt8"`` with ``k1..k4`` and the stereo overlap keys. Note ORB-SLAM3 1.0 reads
camera 2's Kannala-Brandt coefficients from the ``Camera1.k*`` keys (a bug upstream): the
``Camera2.k*`` keys are written but, for that model, a distortion error on camera 2 alone
never reaches ORB-SLAM3 (:func:`keys_reaching_orbslam3` says which keys it reads).

Frames: ``IMU.T_b_c1`` is camera 1's pose in the IMU frame (= ``cameras[0].T_B_C``),
``Stereo.T_c1_c2`` camera 2's pose in camera 1 (= ``Calibration.T_C0_C1``). IMU noise values
are continuous-time densities, the same units as Kalibr and vio_gym.

Rolled and turned rigs: ORB-SLAM3 rectifies a PinHole pair with OpenCV's ``stereoRectify``,
which turns each camera by half the relative rotation and then aligns the baseline with
the image x or y axis, whichever is closer. For a second camera rolled by ~180 deg about
its optical axis (the Alphasense Core's mounting) the half turn is 90 deg, the baseline
lands on y, and ORB-SLAM3 searches its row-aligned stereo matches in a vertically
rectified pair: no stereo at all. So when the believed cameras are turned against each
other by more than ``OrbSlam3Options.derotate_deg``, camera 2 is described to ORB-SLAM3
as the *derotated* camera of :mod:`vio_gym_adapters.frontend.rectification` (camera 1's
orientation, intrinsics and distortion, at camera 2's position) and the adapter hands it
camera 2's image re-rendered accordingly (:func:`derotated_camera`): ORB-SLAM3 then sees
a parallel pair, for either camera model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from vio_gym_adapters.frontend.rectification import DerotatedCamera, relative_rotation_deg

from vio_gym.atomic import atomic_write
from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.errors import CalibrationError

CAMERA_TYPES = {"radtan": "PinHole", "none": "PinHole", "equidistant": "KannalaBrandt8"}


@dataclass(frozen=True)
class OrbSlam3Options:
    """Tracking options written next to the calibration.

    ORB-SLAM3's EuRoC values except the extractor's: 2000 features with FAST thresholds
    12/5 (EuRoC: 1200, 20/7) suit the low-contrast rock of the synthetic tunnel (chosen
    for a lower final ATE than the EuRoC values on its 30 s default).
    """

    n_features: int = 2000
    scale_factor: float = 1.2
    n_levels: int = 8
    ini_th_fast: int = 12
    min_th_fast: int = 5
    th_depth: float = 60.0  # close/far point threshold, in baselines
    fps: int | None = None  # default: from the IMU/camera rate given to write_settings
    rgb: int = 0
    insert_kfs_when_lost: int = 1
    # Written as ``loopClosing``. ORB-SLAM3's default (on). Measured with pyorbslam3 0.1.1:
    # ``loopClosing: 0`` makes it segfault within the first frames, so switching place
    # recognition off is not an option with that build.
    loop_closing: bool = True
    # Above this believed rotation between the cameras (degrees) camera 2 is derotated
    # (module note); OpenCV's rectification handles small ones, as on EuRoC's rig.
    derotate_deg: float = 10.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> OrbSlam3Options:
        d = dict(d or {})
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise CalibrationError(f"unknown ORB-SLAM3 option(s) {sorted(unknown)}; known: {sorted(known)}",
                                   field="orbslam3_options")
        return cls(**d)


def _num(v: float) -> str:
    v = float(v)
    if not np.isfinite(v):
        raise CalibrationError(f"not finite: {v}", field="settings")
    text = repr(v)
    return text if ("." in text or "e" in text or "n" in text) else text + ".0"


def _matrix(T: np.ndarray) -> list[str]:
    data = ", ".join(_num(x) for x in np.asarray(T, dtype=np.float64).reshape(-1))
    return ["!!opencv-matrix", "   rows: 4", "   cols: 4", "   dt: f", f"   data: [{data}]"]


def _camera(i: int, cam: CameraCalibration, model: str) -> list[tuple[str, Any]]:
    fx, fy, cx, cy = cam.intrinsics
    rows: list[tuple[str, Any]] = [(f"Camera{i}.fx", fx), (f"Camera{i}.fy", fy),
                                   (f"Camera{i}.cx", cx), (f"Camera{i}.cy", cy)]
    d = cam.distortion if cam.distortion else (0.0, 0.0, 0.0, 0.0)
    if model == "PinHole":
        rows += [(f"Camera{i}.k1", d[0]), (f"Camera{i}.k2", d[1]), (f"Camera{i}.p1", d[2]),
                 (f"Camera{i}.p2", d[3])]
    else:
        rows += [(f"Camera{i}.k{j + 1}", d[j]) for j in range(4)]
        rows += [(f"Camera{i}.overlappingBegin", 0), (f"Camera{i}.overlappingEnd", cam.width - 1)]
    return rows


def derotated_camera(calibration: Calibration,
                     options: OrbSlam3Options | None = None) -> DerotatedCamera | None:
    """The derotated camera 2 ORB-SLAM3 is given for a turned rig, or None for a near-parallel
    one (see the module note); its :meth:`~DerotatedCamera.warp` turns camera 2's images."""
    opt = options or OrbSlam3Options()
    if not calibration.stereo or relative_rotation_deg(calibration) <= opt.derotate_deg:
        return None
    return DerotatedCamera.from_calibration(calibration)


def orbslam3_calibration(calibration: Calibration, options: OrbSlam3Options | None = None) -> Calibration:
    """The calibration ORB-SLAM3 is told: ``calibration``, with camera 2 derotated on a turned rig."""
    derot = derotated_camera(calibration, options)
    return calibration if derot is None else calibration.with_camera(1, derot.virtual)


def settings_entries(calibration: Calibration, options: OrbSlam3Options | None = None,
                     *, fps: float | None = None) -> list[tuple[str, Any]]:
    """``(key, value)`` pairs of the settings file, in file order (values: numbers, str, 4x4).

    ``calibration`` is the believed one; on a turned rig camera 2 is written derotated
    (:func:`orbslam3_calibration`).
    """
    opt = options or OrbSlam3Options()
    if not calibration.stereo:
        raise CalibrationError("ORB-SLAM3 stereo-inertial needs two cameras", field="cameras")
    calibration = orbslam3_calibration(calibration, opt)
    c1, c2 = calibration.cameras[0], calibration.cameras[1]
    if c1.distortion_model != c2.distortion_model:
        raise CalibrationError(
            f"ORB-SLAM3 needs one camera model for both cameras, got {c1.distortion_model!r} "
            f"and {c2.distortion_model!r}", field="cameras[1].distortion_model")
    if (c1.width, c1.height) != (c2.width, c2.height):
        raise CalibrationError("ORB-SLAM3 needs both cameras at one resolution", field="cameras[1].width")
    model = CAMERA_TYPES[c1.distortion_model]
    rate = opt.fps if opt.fps is not None else int(round(fps)) if fps else 20
    imu = calibration.imu
    out: list[tuple[str, Any]] = [("File.version", "1.0"), ("Camera.type", model)]
    out += _camera(1, c1, model) + _camera(2, c2, model)
    out += [("Camera.width", c1.width), ("Camera.height", c1.height), ("Camera.fps", int(rate)),
            ("Camera.RGB", int(opt.rgb)), ("Stereo.ThDepth", float(opt.th_depth)),
            ("Stereo.T_c1_c2", calibration.T_C0_C1),
            ("IMU.T_b_c1", c1.T_B_C),
            ("IMU.NoiseGyro", imu.gyro_noise_density), ("IMU.NoiseAcc", imu.accel_noise_density),
            ("IMU.GyroWalk", imu.gyro_random_walk), ("IMU.AccWalk", imu.accel_random_walk),
            ("IMU.Frequency", float(imu.rate)), ("IMU.InsertKFsWhenLost", int(opt.insert_kfs_when_lost)),
            ("ORBextractor.nFeatures", int(opt.n_features)),
            ("ORBextractor.scaleFactor", float(opt.scale_factor)),
            ("ORBextractor.nLevels", int(opt.n_levels)), ("ORBextractor.iniThFAST", int(opt.ini_th_fast)),
            ("ORBextractor.minThFAST", int(opt.min_th_fast)),
            ("Viewer.KeyFrameSize", 0.05), ("Viewer.KeyFrameLineWidth", 1.0),
            ("Viewer.GraphLineWidth", 0.9), ("Viewer.PointSize", 2.0), ("Viewer.CameraSize", 0.08),
            ("Viewer.CameraLineWidth", 3.0), ("Viewer.ViewpointX", 0.0), ("Viewer.ViewpointY", -0.7),
            ("Viewer.ViewpointZ", -1.8), ("Viewer.ViewpointF", 500.0),
            ("loopClosing", int(bool(opt.loop_closing)))]
    return out


def settings_text(calibration: Calibration, options: OrbSlam3Options | None = None, *,
                  fps: float | None = None, drop: tuple[str, ...] = (),
                  extra: Mapping[str, Any] | None = None) -> str:
    """The settings file as text.

    ``drop`` removes keys (to provoke ORB-SLAM3's exit() in tests); ``extra`` adds or
    overrides keys.
    """
    entries = dict(settings_entries(calibration, options, fps=fps))
    for k in drop:
        entries.pop(k, None)
    entries.update(dict(extra or {}))
    lines = ["%YAML:1.0", "# written by vio_gym from the believed calibration", ""]
    for key, value in entries.items():
        if isinstance(value, str):
            lines.append(f'{key}: "{value}"')
        elif isinstance(value, np.ndarray):
            m = _matrix(value)
            lines.append(f"{key}: {m[0]}")
            lines.extend(m[1:])
        elif isinstance(value, (bool, int, np.integer)):
            lines.append(f"{key}: {int(value)}")
        else:
            lines.append(f"{key}: {_num(value)}")
    return "\n".join(lines) + "\n"


def write_settings(path: str | PathLike[str], calibration: Calibration,
                   options: OrbSlam3Options | None = None, **kw: Any) -> Path:
    """Write :func:`settings_text` atomically to ``path``; returns the path."""
    atomic_write(path, settings_text(calibration, options, **kw))
    return Path(path)


def read_settings(path: str | PathLike[str]) -> dict[str, Any]:
    """Read a settings file back with OpenCV (as ORB-SLAM3 does): ``{key: value}``.

    Matrices come back as 4x4 float64 arrays, strings as str, numbers as float.
    """
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise CalibrationError("OpenCV cannot parse this settings file", file=path)
    try:
        out: dict[str, Any] = {}
        root = fs.root()
        for key in root.keys():
            node = fs.getNode(key)
            if node.isString():
                out[key] = node.string()
            elif node.isMap():
                out[key] = np.asarray(node.mat(), dtype=np.float64)
            else:
                out[key] = float(node.real())
        return out
    finally:
        fs.release()


def keys_reaching_orbslam3(calibration: Calibration) -> set[str]:
    """The keys ORB-SLAM3 1.0 actually uses for this camera model (see the module note).

    On a turned rig camera 2's ``Camera2.*`` keys are those of the derotated camera: a
    belief error of camera 2 reaches ORB-SLAM3 through the warp of its images instead.
    """
    keys = {k for k, _ in settings_entries(calibration)}
    if CAMERA_TYPES[calibration.cameras[0].distortion_model] == "KannalaBrandt8":
        keys -= {f"Camera2.k{j}" for j in range(1, 5)}
    return keys


def options_dict(options: OrbSlam3Options) -> dict[str, Any]:
    return asdict(options)
