"""SchurVINS (SVO 2.0 + the Schur-complement VIO) as a live vio_gym estimator, frame by frame.

SchurVINS is built from the user's source by ``vio-gym build schurvins`` (:mod:`.build`)
with vio_gym's own bridge (``bridge/svo_bridge.cpp``), which drives SVO's stereo frame
handler as upstream's ROS node does. Each episode writes SVO's calibration from the
*believed* calibration and its options (:mod:`.config`) and runs one frame handler in a
worker process through the native plug-in kit
(:class:`~vio_gym_adapters.native.NativeEstimator`, the mechanism every C++ system uses):
a failed ``CHECK`` (abort), a segfault, an ``exit()`` or a hang raises
:class:`~vio_gym_adapters.native.WorkerDied` naming the signal and SVO's last lines, and
the runner records a failed episode.

Per frame: the IMU samples in ``(t_prev, t]`` go in first, then the stereo pair at the
camera time ``t`` (SVO applies the believed time offset through ``delay_imu_cam``).
Status, from SVO's stage and update result: NOT_INITIALIZED until SVO first reaches its
tracking stage (``kPaused``/``kInitializing`` before), OK while tracking, LOST in
relocalisation (a failed update), when SVO re-initialises after having tracked (its new
map starts a new world frame), or when the pose is not finite. An *insufficient* tracking
quality while tracking is not a loss in SVO's stereo pipeline: it makes the frame a
keyframe and re-triangulates from the stereo pair, the pose kept
(``svo/src/frame_handler_stereo.cpp``); it is in :attr:`SchurVinsLive.tracking`. The pose
is SVO's ``T_W_B`` (IMU frame in SVO's gravity-aligned world). SchurVINS is a filter over
a sliding window and does not re-optimise the past: :meth:`SchurVinsLive.final_trajectory`
is None.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

from vio_gym_adapters.native.estimator import LOST, NOT_INITIALIZED, NativeEstimator
from vio_gym_adapters.schurvins.build import SchurVinsBuild, current_build
from vio_gym_adapters.schurvins.config import (
    episode_settings,
    read_params,
    upstream_imu_noise,
    write_episode_files,
)

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Status
from vio_gym.trajectory import Trajectory

#: the bridge's refusal of options it does not read (its constructor throws it)
_UNREAD = re.compile(r"SchurVINS reads no option ([A-Za-z0-9_/]+)[^;]*?\(its keys are those of svo_ros/src/svo_factory\.cpp\)")


class SchurVinsLive(NativeEstimator):
    """SchurVINS (stereo-inertial), built from source, stepped live in a worker process.

    Args:
        options: keys of SchurVINS's ``vio_stereo.yaml`` (any key upstream's
            ``svo_factory.cpp`` reads) that override it and vio_gym's defaults
            (:mod:`.config`), e.g. ``{"max_fts": 120, "obs_dev": 1.5}``.
        imu_noise: ``"believed"`` (default): the IMU noise densities and random walks of the
            believed calibration (Kalibr values), so an IMU-noise belief error reaches
            SchurVINS; ``"upstream"``: SchurVINS's own EuRoC tuning from
            ``svo_ros/param/calib/euroc_stereo.yaml`` (white noise ~20-40x Kalibr's, bias
            random walks smaller), which it needs on real EuRoC data (measured on
            ``euroc_v1_01_micro``: believed values drift 1 m at rest, upstream's track).
        timeout: seconds allowed for one frame before the worker is killed.
        open_timeout: seconds allowed for loading the bridge and constructing SVO.
        build: a build manifest (``manifest.json``) to use instead of the current build.
            Its bridge module is loaded: from a scenario or the command line, a manifest
            that is not a build in vio_gym's SchurVINS cache needs ``--allow-import``
            (:mod:`vio_gym.trust`).
        workdir: parent folder of each episode's work folder (``settings.yaml``,
            ``calib.yaml`` and ``schurvins.log``); default the system temp folder.
            ``keep_workdir`` keeps it.
    """

    system = "schurvins"
    label = "SchurVINS"
    handler = "native"
    #: One thread of computation per episode (see :data:`.config.VIO_GYM_DEFAULTS`): short
    #: runs repeat bit for bit; over 60 s one run of three differed (SchurVINS iterates a
    #: std::set of point pointers, in heap-address order; docs/real_systems.md).
    deterministic = True
    #: Bumped when the adapter's behaviour (its defaults, its conversions) changes.
    version = 1

    def __init__(
        self,
        *,
        options: Mapping[str, Any] | None = None,
        imu_noise: str = "believed",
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
        self.options = dict(options or {})
        if imu_noise not in ("believed", "upstream"):
            raise EstimatorError(f"imu_noise must be 'believed' or 'upstream', got {imu_noise!r}",
                                 field="imu_noise")
        self.imu_noise = imu_noise
        self.build_manifest = None if build is None else Path(build)
        self._tracked = False
        self._imu_frames = 0
        #: the options of the current episode
        self.settings: dict[str, Any] = {}

    @staticmethod
    def available() -> tuple[bool, str]:
        """Whether a bridge is built for this source (else the command that builds it)."""
        built, why = current_build()
        return (True, f"built: {built.bridge}") if built is not None else (False, why)

    def _build(self) -> SchurVinsBuild:
        if self.build_manifest is not None:
            return SchurVinsBuild.from_file(self.build_manifest)
        built, why = current_build()
        if built is None:
            raise EstimatorError(f"SchurVINS is not available: {why}", field="schurvins")
        return built

    # -- the kit's hooks ------------------------------------------------------------------
    def bridge_path(self) -> str:
        return self._build().bridge

    def write_config(self, workdir: Path, calibration: Calibration, seed: int | None) -> Path:
        """``settings.yaml`` (the options, naming ``calib.yaml``) and ``calib.yaml`` from the
        believed calibration (SVO's RANSAC draws from its own fixed seed: ``seed`` is
        unused); the bridge opens ``settings.yaml``."""
        built = self._build()
        self.settings = episode_settings(read_params(built.stereo_params), self.options, workdir)
        noise = None
        if self.imu_noise == "upstream":
            noise = upstream_imu_noise(Path(built.source) / "SchurVINS" / "svo_ros" / "param" / "calib"
                                       / "euroc_stereo.yaml")
        files = write_episode_files(workdir, calibration, self.settings, imu_noise=noise,
                                    user_keys=sorted(self.options))
        self._tracked, self._imu_frames = False, 0
        return files["settings"]

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        """Start a fresh SchurVINS for ``calibration``; an option SVO does not read is refused, naming it."""
        try:
            super().reset(calibration, seed)
        except EstimatorError as exc:
            m = _UNREAD.search(str(exc))
            if m is None:
                raise
            self.close()
            raise EstimatorError(m.group(0), field=f"options.{m.group(1)}") from None

    def to_estimate(self, state: dict[str, Any]) -> Estimate:
        """SVO's stage and update result as a status (see the module docstring); the pose ``T_W_B``."""
        self._imu_frames += int(bool(state.get("imu_ready")) and state["stage"] == "Tracking")
        T = state.get("T_W_B")
        if state["stage"] != "Tracking" or T is None:
            # before the first tracked frame SVO is initialising; after it, a relocalisation
            # or a restart (a new map, a new world frame) is a lost track
            return LOST if self._tracked else NOT_INITIALIZED
        if not all(math.isfinite(x) for row in T for x in row):  # 16 plain floats, no array made
            return LOST
        if state["update_result"] == "Failure":
            return LOST
        self._tracked = True
        return Estimate(T, Status.OK)

    def diagnostics(self) -> dict[str, float]:
        """What SVO and SchurVINS hold after the last frame.

        ``num_features``: features in the last frame bundle; ``num_observations``: SVO's
        count of feature observations in it; ``num_keyframes``: keyframes in the map;
        ``state_size``: SchurVINS's error-state dimension as its update rule sets it, 15
        (IMU) + 6 per pose in its window, one pose per frame with IMU up to
        ``window_size`` (counted here: the filter's covariance is private); ``imu_ready``: 1 if the frame carried
        the IMU samples SchurVINS propagates with; ``restarts``: automatic
        re-initialisations so far.
        """
        s = self._state
        if s is None:
            return {}
        window = int(self.settings.get("window_size", 5))
        out = {k: float(s[k]) for k in ("num_features", "num_observations", "num_keyframes", "restarts")}
        out["imu_ready"] = float(bool(s.get("imu_ready")))
        out["state_size"] = float(15 + 6 * min(self._imu_frames, window))
        return out

    @property
    def tracking(self) -> dict[str, str]:
        """SVO's own words for the last frame: its stage, tracking quality and update result."""
        if self._state is None:
            return {}
        return {k: str(self._state[k]) for k in ("stage", "tracking_quality", "update_result")}

    def final_trajectory(self) -> Trajectory | None:
        """None: SchurVINS does not re-optimise its past poses."""
        return None
