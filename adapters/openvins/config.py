"""OpenVINS's settings for one episode: its own EuRoC config, vio_gym's few overrides, the user's.

The values OpenVINS runs with come, in this order of precedence, from

1. the user's ``options`` (``config: {options: {...}}`` in a scenario), any key of
   OpenVINS's ``estimator_config.yaml``;
2. :data:`VIO_GYM_DEFAULTS`: online calibration of the camera extrinsics, intrinsics and
   time offset OFF (it would absorb the calibration errors a sweep injects; OpenVINS's
   EuRoC config turns all three on), the dynamic initialiser (the synthetic tunnel moves
   from its first frame; on a static start it waits for motion), serial execution (one
   OpenCV thread, one initialiser thread and an iteration-bounded instead of a
   time-bounded initialiser MLE, so two runs on the same data agree), and OpenVINS's
   output files inside the episode's work folder;
3. OpenVINS's own ``config/euroc_mav/estimator_config.yaml`` from the built source.

The calibration files (``kalibr_imucam_chain.yaml``, ``kalibr_imu_chain.yaml``) are written
from the *believed* calibration by the shared dialect writer
(:func:`vio_gym_adapters.external.dialects.write_openvins`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym_adapters.external.dialects import write_openvins

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.yaml_input import load_yaml

#: vio_gym's overrides of OpenVINS's EuRoC config (see the module docstring for why).
VIO_GYM_DEFAULTS: dict[str, Any] = {
    "calib_cam_extrinsics": False,
    "calib_cam_intrinsics": False,
    "calib_cam_timeoffset": False,
    "init_dyn_use": True,
    "num_opencv_threads": 0,
    "init_dyn_mle_max_threads": 1,
    "init_dyn_mle_max_time": 10.0,
    "record_timing_information": False,
    "save_total_state": False,
}
ONLINE_CALIBRATION_KEYS = ("calib_cam_extrinsics", "calib_cam_intrinsics", "calib_cam_timeoffset")
#: Keys vio_gym sets itself: the calibration files it writes and where OpenVINS may write.
_OWN_KEYS = ("relative_config_imu", "relative_config_imucam", "record_timing_filepath",
             "filepath_est", "filepath_std", "filepath_gt")
_FLOAT = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+$")


def read_opencv_yaml(path: str | PathLike[str]) -> dict[str, Any]:
    """An OpenCV ``FileStorage`` YAML file (``%YAML:1.0`` header) as a dict.

    PyYAML reads ``1e-12`` (no dot) as a string; such values become floats, as OpenCV reads them.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise EstimatorError(f"cannot read OpenVINS config ({exc.strerror})", file=p) from None
    body = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("%YAML"))
    data = load_yaml(body, error=EstimatorError, file=p)
    if not isinstance(data, dict):
        raise EstimatorError("expected a mapping of settings", file=p)
    return {k: (float(v) if isinstance(v, str) and _FLOAT.match(v) else v) for k, v in data.items()}


def episode_settings(euroc_config: Mapping[str, Any], options: Mapping[str, Any] | None,
                     workdir: Path) -> dict[str, Any]:
    """The ``estimator_config.yaml`` values of one episode (see the module docstring).

    Raises:
        EstimatorError: an option names a key vio_gym sets itself (``relative_config_*``,
            output paths), naming it.
    """
    user = dict(options or {})
    for key in user:
        if key in _OWN_KEYS:
            raise EstimatorError(f"{key} is set by vio_gym (it writes the calibration files and "
                                 "keeps OpenVINS's outputs in the episode folder)",
                                 field=f"options.{key}")
    settings = {k: v for k, v in euroc_config.items() if k not in _OWN_KEYS}
    settings.update(VIO_GYM_DEFAULTS)
    settings.update({
        "record_timing_filepath": str(workdir / "timing.txt"),
        "filepath_est": str(workdir / "state_estimate.txt"),
        "filepath_std": str(workdir / "state_std.txt"),
        "filepath_gt": str(workdir / "state_groundtruth.txt"),
    })
    settings.update(user)
    return settings


def write_episode_files(workdir: Path, calibration: Calibration, settings: Mapping[str, Any]
                        ) -> dict[str, Path]:
    """Write the three OpenVINS files into ``workdir`` from the believed calibration."""
    estimator = {k: v for k, v in settings.items() if k not in ONLINE_CALIBRATION_KEYS}
    calib = {k: bool(settings[k]) for k in ONLINE_CALIBRATION_KEYS}
    return write_openvins(workdir, calibration, **calib, **estimator)
