"""OpenVINS (``ov_msckf::VioManager``) as a live vio_gym estimator, stepped frame by frame.

OpenVINS is built from the user's source by ``vio-gym build openvins`` (:mod:`.build`) with
vio_gym's own bridge (``bridge/ov_bridge.cpp``). Each episode writes OpenVINS's three
files from the *believed* calibration (:mod:`.config`) and runs one ``VioManager`` in a
worker process through the native plug-in kit (:class:`~vio_gym_adapters.native.NativeEstimator`,
the mechanism every C++ system uses): a segfault, an abort, an ``exit()`` or a hang raises
:class:`~vio_gym_adapters.native.WorkerDied` naming the signal and OpenVINS's last lines,
and the runner records a failed episode.

Per frame: the IMU samples in ``(t_prev, t]`` go in first, then the stereo pair (camera
ids 0 and 1, empty masks) at the camera time ``t``; OpenVINS applies the believed time
offset itself. Status: NOT_INITIALIZED until ``initialized()``, OK after, LOST if the state
turns non-finite. The pose is OpenVINS's IMU state converted once
(:func:`vio_gym.geometry.T_from_jpl`). OpenVINS is a filter and does not re-optimise:
:meth:`OpenVins.final_trajectory` is None.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from vio_gym_adapters.native.estimator import LOST, NOT_INITIALIZED, NativeEstimator
from vio_gym_adapters.openvins.build import OpenVinsBuild, current_build
from vio_gym_adapters.openvins.config import (
    ONLINE_CALIBRATION_KEYS,
    episode_settings,
    read_opencv_yaml,
    write_episode_files,
)

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Status
from vio_gym.geometry import T_from_jpl
from vio_gym.trajectory import Trajectory


class OpenVins(NativeEstimator):
    """OpenVINS's MSCKF (stereo-inertial), built from source, in a worker process.

    Args:
        options: keys of OpenVINS's ``estimator_config.yaml`` that override its EuRoC
            config and vio_gym's defaults (:mod:`.config`), e.g. ``{"init_dyn_use": false}``.
        online_calibration: turn OpenVINS's online calibration of camera extrinsics,
            intrinsics and time offset on (default off: it would absorb injected errors);
            a ``calib_cam_*`` key in ``options`` wins.
        timeout: seconds allowed for one frame before the worker is killed.
        open_timeout: seconds allowed for loading the bridge and constructing OpenVINS.
        build: a build manifest (``manifest.json``) to use instead of the current build.
            Its bridge module is loaded: from a scenario or the command line, a manifest
            that is not a build in vio_gym's OpenVINS cache needs ``--allow-import``
            (:mod:`vio_gym.trust`).
        workdir: parent folder of each episode's work folder (its three config files and
            ``openvins.log``); default the system temp folder. ``keep_workdir`` keeps it.
    """

    system = "openvins"
    label = "OpenVINS"
    handler = "openvins"
    #: the bridge binds OpenVINS's ``VioManager`` under its own name too
    bridge_class = "VioManager"
    #: One thread of computation per episode (see :data:`.config.VIO_GYM_DEFAULTS`).
    deterministic = True
    #: Bumped when the adapter's behaviour (its defaults, its conversions) changes.
    version = 1

    def __init__(
        self,
        *,
        options: Mapping[str, Any] | None = None,
        online_calibration: bool = False,
        timeout: float = 60.0,
        open_timeout: float = 120.0,
        build: str | PathLike[str] | None = None,
        workdir: str | PathLike[str] | None = None,
        keep_workdir: bool = False,
    ) -> None:
        if options is not None and not isinstance(options, Mapping):
            raise EstimatorError(f"options must be a mapping, got {type(options).__name__}",
                                 field="options")
        super().__init__(timeout=timeout, open_timeout=open_timeout, workdir=workdir,
                         keep_workdir=keep_workdir)
        opts = dict(options or {})
        if online_calibration:
            for key in ONLINE_CALIBRATION_KEYS:
                opts.setdefault(key, True)
        self.options = opts
        self.build_manifest = None if build is None else Path(build)
        #: the ``estimator_config.yaml`` values of the current episode
        self.settings: dict[str, Any] = {}

    @staticmethod
    def available() -> tuple[bool, str]:
        """Whether a bridge is built for this source tree (else the command that builds it)."""
        built, why = current_build()
        return (True, f"built: {built.bridge}") if built is not None else (False, why)

    def _build(self) -> OpenVinsBuild:
        if self.build_manifest is not None:
            return OpenVinsBuild.from_file(self.build_manifest)
        built, why = current_build()
        if built is None:
            raise EstimatorError(f"OpenVINS is not available: {why}", field="openvins")
        return built

    # -- the kit's hooks ------------------------------------------------------------------
    def bridge_path(self) -> str:
        return self._build().bridge

    def write_config(self, workdir: Path, calibration: Calibration, seed: int | None) -> Path:
        """OpenVINS's three files from the believed calibration (OpenVINS draws no random
        numbers: ``seed`` is unused); the bridge opens ``estimator_config.yaml``."""
        built = self._build()
        self.settings = episode_settings(read_opencv_yaml(built.euroc_config), self.options, workdir)
        return write_episode_files(workdir, calibration, self.settings)["estimator"]

    def to_estimate(self, state: dict[str, Any]) -> Estimate:
        """NOT_INITIALIZED until ``initialized()``; the JPL IMU state converted once; LOST if non-finite."""
        if not state["initialized"]:
            return NOT_INITIALIZED
        q, p = state["q_GtoI"], state["p_IinG"]
        # seven numbers: plain floats are checked faster than arrays are made
        if not all(map(math.isfinite, (*q, *p))) or sum(x * x for x in q) < 0.25:  # |q| < 0.5
            return LOST
        return Estimate(T_from_jpl(q, p), Status.OK)

    def diagnostics(self) -> dict[str, float]:
        """What OpenVINS's state holds after the last frame.

        ``num_slam``: SLAM features in the state; ``num_msckf``: MSCKF features used in the
        last update; ``num_clones``: pose clones in the window; ``state_size``: error-state
        dimension; ``pose_cov_trace``: trace of the 6x6 pose covariance (rad^2 + m^2; absent
        before initialisation); ``position_std``: sqrt of its position block's trace (m).
        """
        s = self._state
        if s is None:
            return {}
        out = {k: float(s[k]) for k in ("num_slam", "num_msckf", "num_clones", "state_size")}
        cov = s.get("pose_covariance")
        if cov is not None:
            cov = np.asarray(cov, dtype=np.float64)
            out["pose_cov_trace"] = float(np.trace(cov))
            out["position_std"] = float(np.sqrt(max(np.trace(cov[3:, 3:]), 0.0)))
        return out

    def final_trajectory(self) -> Trajectory | None:
        """None: OpenVINS is a filter and does not re-optimise its past poses."""
        return None

    @property
    def camera_intrinsics(self) -> list[np.ndarray]:
        """OpenVINS's current intrinsics per camera ``[fx fy cx cy k1 k2 k3 k4]`` (online calibration moves them)."""
        if self._state is None:
            return []
        return [np.asarray(v, dtype=np.float64) for v in self._state["cam_intrinsics"]]
