"""SchurVINS's settings and calibration for one episode.

The options SchurVINS runs with come, in this order of precedence, from

1. the user's ``options`` (``config: {options: {...}}`` in a scenario): any key the bridge
   reads (the keys of upstream's ``svo_ros/src/svo_factory.cpp``); a key SchurVINS does
   not read is refused when the episode opens, naming it;
2. :data:`VIO_GYM_DEFAULTS`: one thread of computation (the depth filter in the calling
   thread, no asynchronous reprojectors, no OpenCV threads), so two runs on the same data
   agree; no statistics traces (``trace_dir`` is the episode's work folder anyway);
3. SchurVINS's own ``svo_ros/param/vio_stereo.yaml`` from the built source (EuRoC stereo,
   with its ``obs_dev`` and ``window_size``).

The calibration file (SVO's format: ``cameras`` with ``T_B_C``, ``imu_params``,
``imu_initialization`` in one YAML, as upstream's ``calib/euroc_stereo.yaml``) is written
from the *believed* calibration by the shared dialect writer
(:func:`vio_gym_adapters.external.dialects.write_schurvins`), with one correction: SVO
reads ``delay_imu_cam`` as ``t_imu = t_cam - delay_imu_cam`` (``svo/src/imu_handler.cpp``),
so it is written as ``-time_offset`` (vio_gym's ``t_imu = t_cam + time_offset``).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import yaml
from vio_gym_adapters.external.dialects import write_schurvins

from vio_gym.atomic import atomic_write
from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.yaml_input import load_yaml

#: vio_gym's overrides of SchurVINS's vio_stereo.yaml (see the module docstring for why).
VIO_GYM_DEFAULTS: dict[str, Any] = {
    "use_threaded_depthfilter": False,
    "use_async_reprojectors": False,
    "num_opencv_threads": 0,
    "trace_statistics": False,
}
#: Keys vio_gym sets itself.
_OWN_KEYS = ("trace_dir", "calib_file", "vio_gym_user_keys")
#: Keys this build cannot honour (loop closing, global map and the ceres backend are not built).
FIXED_OFF = ("use_ceres_backend", "runlc", "use_global_map")


def read_params(path: str | PathLike[str]) -> dict[str, Any]:
    """A SchurVINS parameter file (``vio_stereo.yaml``) as a dict."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise EstimatorError(f"cannot read SchurVINS parameters ({exc.strerror})", file=p) from None
    data = load_yaml(text, error=EstimatorError, file=p)
    if not isinstance(data, dict):
        raise EstimatorError("expected a mapping of parameters", file=p)
    return data


def episode_settings(stereo_params: Mapping[str, Any], options: Mapping[str, Any] | None,
                     workdir: Path) -> dict[str, Any]:
    """The options of one episode (see the module docstring).

    Raises:
        EstimatorError: an option names a key vio_gym sets itself, or turns on a part this
            build leaves out (loop closing, global map, ceres backend), naming it.
    """
    user = dict(options or {})
    for key, value in user.items():
        if key in _OWN_KEYS:
            raise EstimatorError(f"{key} is set by vio_gym (it writes the calibration and keeps "
                                 "SchurVINS's outputs in the episode folder)", field=f"options.{key}")
        if key in FIXED_OFF and value:
            raise EstimatorError(f"{key}: vio_gym's SchurVINS build has no loop closing, global map "
                                 "or ceres backend", field=f"options.{key}")
    settings = {k: v for k, v in stereo_params.items() if k not in _OWN_KEYS}
    settings.update(VIO_GYM_DEFAULTS)
    settings["trace_dir"] = str(workdir)
    settings.update(user)
    return settings


#: The IMU noise keys of SVO's ``imu_params``.
IMU_NOISE_KEYS = ("sigma_omega_c", "sigma_acc_c", "sigma_omega_bias_c", "sigma_acc_bias_c")


def upstream_imu_noise(calib_yaml: str | PathLike[str]) -> dict[str, float]:
    """The IMU noise of an SVO calibration file (upstream's ``svo_ros/param/calib/euroc_stereo.yaml``)."""
    data = read_params(calib_yaml)
    try:
        return {k: float(data["imu_params"][k]) for k in IMU_NOISE_KEYS}
    except (KeyError, TypeError, ValueError):
        raise EstimatorError(f"no imu_params {', '.join(IMU_NOISE_KEYS)}", file=Path(calib_yaml)) from None


def write_episode_files(workdir: Path, calibration: Calibration, settings: Mapping[str, Any], *,
                        imu_noise: Mapping[str, float] | None = None,
                        user_keys: list[str] | None = None) -> dict[str, Path]:
    """Write ``settings.yaml`` (the options) and ``calib.yaml`` (SVO's cameras and IMU) into ``workdir``.

    ``settings.yaml`` names the calibration (``calib_file``) and, as ``vio_gym_user_keys``,
    ``user_keys``: the options the user set, which the bridge refuses if SVO reads none of
    them. ``imu_noise``: SVO ``imu_params`` noise values that replace the believed
    calibration's (see :class:`~vio_gym_adapters.schurvins.adapter.SchurVinsLive`'s
    ``imu_noise``).
    """
    staging = workdir / "dialect"
    files = write_schurvins(staging, calibration)
    calib = dict(yaml.safe_load(files["camera"].read_text()))
    calib.update(yaml.safe_load(files["imu"].read_text()))
    calib["imu_params"]["delay_imu_cam"] = -float(calibration.time_offset)
    calib["imu_params"].update(dict(imu_noise or {}))
    shutil.rmtree(staging, ignore_errors=True)
    out = {"settings": workdir / "settings.yaml", "calib": workdir / "calib.yaml"}
    atomic_write(out["calib"], yaml.safe_dump(calib, sort_keys=False, default_flow_style=None))
    own = {"calib_file": str(out["calib"]), "vio_gym_user_keys": list(user_keys or [])}
    atomic_write(out["settings"], yaml.safe_dump({**dict(settings), **own}, sort_keys=True))
    return out
