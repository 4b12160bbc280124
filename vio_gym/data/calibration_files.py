"""One entry point for calibration files of any dialect vio_gym reads.

:func:`load_calibration` accepts a :class:`Calibration`, a mapping (vio_gym's
``to_dict`` layout) or a YAML path, and recognises the dialect from the keys:
Kalibr camchain (``cam0``), Sevensense/maplab (``ncameras`` as a list or a mapping,
``cameras[i].camera``, or an ``NCAMERA`` entry of ``sensors``), vio_gym
(``cameras[i].intrinsics``). Kalibr files carry no ``T_B_G``: give it apart; a
Sevensense file gives it where it places an ``ODOMETRY_6DOF`` sensor (see
:mod:`vio_gym.data.sevensense`). A file that gives no ``T_B_G`` comes back with the
identity and ``T_B_G_assumed`` set, so a sequence with ground truth can say so.
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym.calibration import Calibration
from vio_gym.errors import CalibrationError

CalibrationSpec = Calibration | Mapping[str, Any] | str | PathLike[str]


def calibration_dialect(d: Any) -> str:
    """``"kalibr"``, ``"sevensense"`` or ``"vio_gym"`` for parsed YAML content."""
    if isinstance(d, dict):
        if "cam0" in d:
            return "kalibr"
        if "ncameras" in d:
            return "sevensense"
        sensors = d.get("sensors")
        if isinstance(sensors, list) and any(isinstance(x, dict) and str(x.get("sensor_type", "")).upper()
                                             == "NCAMERA" for x in sensors):
            return "sevensense"
        cams = d.get("cameras")
        if isinstance(cams, list) and cams and isinstance(cams[0], dict):
            return "sevensense" if "camera" in cams[0] else "vio_gym"
    return "unknown"


def load_calibration(spec: CalibrationSpec, *, imu: str | PathLike[str] | None = None) -> Calibration:
    """A :class:`Calibration` from an object, a mapping or a YAML file of any known dialect.

    Args:
        spec: the calibration or where to read it.
        imu: a separate IMU file (Kalibr ``imu.yaml`` or a Sevensense file with ``sigmas``),
            or ``"defaults"`` to accept vio_gym's default noise figures for a Sevensense file
            that has none (reported as a warning, never silent).
    """
    if isinstance(spec, Calibration):
        return spec
    if isinstance(spec, Mapping):
        return _stated(Calibration.from_dict(dict(spec)), spec)
    from vio_gym.data.kalibr import read_kalibr, read_yaml
    from vio_gym.data.sevensense import read_sevensense

    path = Path(spec)
    d = read_yaml(path)
    dialect = calibration_dialect(d)
    if dialect == "kalibr":  # a camchain never holds the ground truth's frame
        return read_kalibr(path, imu).replace(T_B_G_assumed=True)
    if dialect == "sevensense":
        cal = read_sevensense(path, imu=imu)
        return cal if _sevensense_gives_T_B_G(d) else cal.replace(T_B_G_assumed=True)
    if dialect == "vio_gym":
        return _stated(Calibration.from_dict(d, file=path), d)
    raise CalibrationError(
        "not a calibration file vio_gym knows (expected Kalibr 'cam0', Sevensense 'cameras[].camera' "
        "or vio_gym 'cameras[].intrinsics')",
        file=path, field="cameras",
    )


def _stated(cal: Calibration, d: Mapping[str, Any]) -> Calibration:
    """``cal`` marked ``T_B_G_assumed`` when its mapping holds no ``T_B_G``."""
    return cal if "T_B_G" in d or cal.T_B_G_assumed else cal.replace(T_B_G_assumed=True)


def _sevensense_gives_T_B_G(d: Any) -> bool:
    """Whether a Sevensense file places the ground-truth frame: one ``ODOMETRY_6DOF`` sensor
    with an id (the rule :func:`vio_gym.data.sevensense.read_sevensense` reads it by)."""
    sensors = d.get("sensors") if isinstance(d, dict) else None
    odo = [x for x in (sensors if isinstance(sensors, list) else [])
           if isinstance(x, dict) and str(x.get("sensor_type", "")).upper() == "ODOMETRY_6DOF"]
    return len(odo) == 1 and odo[0].get("id") is not None
