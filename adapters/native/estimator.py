"""The kit's Python side: :class:`NativeEstimator`, the base of every C++ system's adapter.

A subclass names its system and says where its bridge and its settings come from; the
base does the rest: a work folder and a worker process per episode (a crash, ``exit()``
or hang is a :class:`~vio_gym_adapters.native.WorkerDied`, i.e. a failed episode, and the
next episode starts a fresh process), a timeout per frame, the stepping protocol (IMU
samples of ``(t_prev, t]`` first, then the stereo pair at camera time ``t``), the state
read back as an :class:`~vio_gym.estimator.Estimate`, diagnostics and the worker's CPU
time. A plug-in whose bridge is a folder of C++ next to its Python sets
:attr:`NativeEstimator.bridge_dir` and gets the cached build of
:func:`~vio_gym_adapters.native.build.build_bridge` (built on the first episode, or ahead
with :meth:`NativeEstimator.build`).

Hooks (see ``docs/plugins.md``):

- :meth:`write_config` (required): the episode's settings file from the *believed*
  calibration; its path is what the bridge's constructor gets.
- :meth:`bridge_path`: the built module (default: :attr:`bridge_dir`'s cached build).
- :meth:`to_estimate`: the bridge's state as an Estimate (default: a ``vio_gym::State``).
- :meth:`diagnostics`: numbers per frame (default: the state's ``diagnostics``).
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from vio_gym_adapters.native.bridge_worker import pack_step
from vio_gym_adapters.native.build import (
    BridgeBuild,
    build_bridge,
    find_bridge,
    missing_requirements,
)
from vio_gym_adapters.native.episode import WorkerEpisodes
from vio_gym_adapters.native.frames import SharedFrames
from vio_gym_adapters.native.frames import available as frames_available

from vio_gym.calibration import Calibration
from vio_gym.errors import BuildError, EstimatorError, check_number
from vio_gym.estimator import Estimate, Observation, Status
from vio_gym.trajectory import Trajectory

#: the answers that carry no pose, made once (an Estimate is immutable; making one costs
#: microseconds every frame)
NOT_INITIALIZED = Estimate.not_initialized()
LOST = Estimate.lost()


class NativeEstimator(WorkerEpisodes):
    """A C++ system's estimator, one worker process per episode.

    Args:
        timeout: seconds allowed for one frame before the worker is killed.
        open_timeout: seconds allowed for loading the bridge and constructing the system.
        workdir: parent folder of each episode's work folder (its settings and the
            system's log ``<system>.log``); default the run's scratch folder in a sweep,
            else the system temp folder. ``keep_workdir`` keeps it.
    """

    #: the system's name: its log, its work folders, its bridge cache folder
    system: ClassVar[str] = "native"
    #: the system's name in messages
    label: ClassVar[str] = "native system"
    #: the folder of the bridge's C++ and CMakeLists.txt (a plug-in's own), or None
    bridge_dir: ClassVar[Path | None] = None
    #: the bridge module's name (``VIO_GYM_BRIDGE(name, ...)``)
    bridge_module: ClassVar[str] = ""
    #: the class the worker constructs from the settings file
    bridge_class: ClassVar[str] = "Estimator"
    #: Debian packages the bridge's build needs
    packages: ClassVar[tuple[str, ...]] = ("libopencv-dev", "libeigen3-dev")
    #: the worker's handler (:data:`~vio_gym_adapters.native.worker.HANDLERS`)
    handler: ClassVar[str] = "native"
    #: one thread of computation per episode (a subclass whose system races says False)
    deterministic: ClassVar[bool] = True
    #: bumped when the adapter's behaviour changes
    version: ClassVar[int] = 1

    def __init__(self, *, timeout: float = 60.0, open_timeout: float = 120.0,
                 workdir: str | PathLike[str] | None = None, keep_workdir: bool = False) -> None:
        self.timeout = check_number(timeout, "timeout", error=EstimatorError, low=0, low_open=True)
        self.open_timeout = check_number(open_timeout, "open_timeout", error=EstimatorError, low=0,
                                         low_open=True)
        self.workdir_parent = None if workdir is None else Path(workdir)
        self.keep_workdir = bool(keep_workdir)
        self._proc = None
        self._workdir = None
        self._frames: SharedFrames | None = None
        self._state: dict[str, Any] | None = None
        #: camera time (s) of the first frame reported initialised, or None
        self.initialized_at: float | None = None

    # -- hooks -----------------------------------------------------------------------------
    def write_config(self, workdir: Path, calibration: Calibration, seed: int | None) -> Path:
        """Write the episode's settings into ``workdir``; return the file the bridge opens."""
        raise NotImplementedError(f"{type(self).__name__} must define write_config()")

    def bridge_path(self) -> str:
        """The bridge module to load: by default :attr:`bridge_dir`'s cached build (built now if absent)."""
        return self.build().bridge

    def to_estimate(self, state: dict[str, Any]) -> Estimate:
        """The bridge's state (``vio_gym::State``: status, T_world_body) as an Estimate.

        A pose that is not a finite rigid transform is LOST.
        """
        status = Status(int(state["status"]))
        if status != Status.OK:
            return LOST if status == Status.LOST else NOT_INITIALIZED
        T = np.asarray(state["T_world_body"], dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return LOST
        R = T[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            return LOST
        return Estimate(T, Status.OK)

    def diagnostics(self) -> dict[str, float]:
        """The bridge's ``State::diagnostics`` after the last frame."""
        if self._state is None:
            return {}
        return {str(k): float(v) for k, v in dict(self._state.get("diagnostics") or {}).items()}

    # -- the build -------------------------------------------------------------------------
    @classmethod
    def build(cls, *, jobs: int | None = None, progress=None) -> BridgeBuild:
        """Build :attr:`bridge_dir`'s bridge into the cache, or find it there."""
        if cls.bridge_dir is None or not cls.bridge_module:
            raise BuildError(f"{cls.__name__} names no bridge_dir and bridge_module", field="bridge_dir")
        return build_bridge(cls.system, cls.bridge_dir, cls.bridge_module, packages=cls.packages,
                            jobs=jobs, progress=progress)

    @classmethod
    def available(cls) -> tuple[bool, str]:
        """Built, or buildable on the first episode (the tools and packages are there)."""
        if cls.bridge_dir is None:
            return False, f"{cls.__name__} names no bridge_dir"
        built = find_bridge(cls.system, cls.bridge_dir, cls.packages)
        if built is not None:
            return True, f"built: {built.bridge}"
        missing = missing_requirements(cls.packages)
        if missing:
            return False, f"missing Debian packages {', '.join(missing)}; run: apt-get install -y {' '.join(missing)}"
        return True, "the bridge builds on the first episode"

    # -- the estimator protocol --------------------------------------------------------------
    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        """A fresh worker and system for ``calibration`` (settings from :meth:`write_config`)."""
        self.close()
        bridge = self.bridge_path()
        workdir = self._new_workdir(self.system)
        config = self.write_config(workdir, calibration, seed)
        self._state, self.initialized_at = None, None
        self._start_worker(self.system, self.label, self.timeout, handler=self.handler)
        self._proc.request("open", str(bridge), str(config), self.bridge_class, timeout=self.open_timeout)
        self._frames = self._share_frames(calibration)

    def _share_frames(self, calibration: Calibration) -> SharedFrames | None:
        """A shared frame buffer the worker has mapped (then unlinked), or None (pairs go in the request)."""
        if not frames_available() or len(calibration.cameras) < 2:
            return None
        try:
            shared = SharedFrames(*((c.height, c.width) for c in calibration.cameras[:2]))
        except OSError:
            return None
        try:
            self._proc.request("attach", str(shared.path))
        except EstimatorError:
            return None
        finally:
            shared.unlink()
        return shared

    def step(self, observation: Observation) -> Estimate:
        if self._proc is None:
            raise EstimatorError("step() before reset()", field="reset")
        t = float(np.asarray(observation["t"]))
        imu = np.ascontiguousarray(np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7))
        left = np.ascontiguousarray(observation["cam0"], dtype=np.uint8)
        right = np.ascontiguousarray(observation["cam1"], dtype=np.uint8)
        shapes = self._frames.write(left, right) if self._frames is not None else None
        if shapes is not None and left.ndim == 2 and right.ndim == 2:
            # the pair through shared memory (:mod:`.frames`), the rest in a fixed binary
            # layout (:func:`.bridge_worker.pack_step`): nothing pickled on the way there
            state = self._proc.request_packed("step", pack_step(t, imu, *shapes))
        elif shapes is not None:
            state = self._proc.request("step", t, imu, *shapes)
        else:
            state = self._proc.request("step", t, imu, left, right)
        self._state = state
        estimate = self.to_estimate(state)
        if estimate.status == Status.OK and self.initialized_at is None:
            self.initialized_at = t
        return estimate

    def final_trajectory(self) -> Trajectory | None:
        """None: the bridge reports poses online only (a subclass may read a final one)."""
        return None

    @property
    def worker_cpu_seconds(self) -> float:
        """CPU time (s) the worker process spent in this episode's steps (the system's own cost)."""
        return 0.0 if self._state is None else float(self._state.get("cpu_seconds", 0.0))
