"""ORB-SLAM3 (stereo-inertial, through ``pyorbslam3``) as a vio_gym estimator.

Each episode runs ORB-SLAM3 in its own worker process (:mod:`vio_gym_adapters.native`): a settings file
written from the believed calibration (:mod:`.settings`), a DBoW2 vocabulary
(:mod:`.vocabulary`: the official ``ORBvoc.txt`` if given, else vio_gym's own,
built and cached on first use), then one request per frame with the IMU samples in
``(t_prev, t]``. If ORB-SLAM3 exits, crashes or hangs, ``step`` raises
:class:`~vio_gym_adapters.native.WorkerDied` and the runner records a failed episode with the reason.

Outputs: online poses are ORB-SLAM3's live camera poses turned into body poses with the
believed ``T_B_C0`` and made continuous across its world-frame redefinitions
(:mod:`.segments`); :meth:`OrbSlam3.final_trajectory` is the trajectory ORB-SLAM3 saves
after shutdown (body poses, its final map's world), read when the episode ends.

Status mapping: ``OK``/``OK_KLT`` with a pose -> OK; ``SYSTEM_NOT_READY``,
``NO_IMAGES_YET``, ``NOT_INITIALIZED`` -> NOT_INITIALIZED; ``LOST`` -> LOST;
``RECENTLY_LOST`` (ORB-SLAM3 coasts on the IMU for a while) -> LOST by default, or OK
with its IMU-predicted pose when ``recently_lost="ok"``.
"""

from __future__ import annotations

import importlib.util
import math
import os
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np
from vio_gym_adapters.native import NativeProcess, WorkerEpisodes
from vio_gym_adapters.orbslam3.segments import WorldJumpSegmenter
from vio_gym_adapters.orbslam3.settings import OrbSlam3Options, derotated_camera, write_settings

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Observation, Status
from vio_gym.geometry import inv_T, is_rigid
from vio_gym.trajectory import Trajectory

#: pyorbslam3 TrackingState value -> name (the enum's order in ORB-SLAM3's Tracking.h).
STATE_NAMES = {-1: "SYSTEM_NOT_READY", 0: "NO_IMAGES_YET", 1: "NOT_INITIALIZED", 2: "OK",
               3: "RECENTLY_LOST", 4: "LOST", 5: "OK_KLT"}


def map_state(state: str, pose_valid: bool, recently_lost: str = "lost") -> Status:
    """ORB-SLAM3's tracking state (by name) -> vio_gym :class:`Status`."""
    if state in ("OK", "OK_KLT"):
        return Status.OK if pose_valid else Status.LOST
    if state == "RECENTLY_LOST":
        return Status.OK if recently_lost == "ok" and pose_valid else Status.LOST
    if state == "LOST":
        return Status.LOST
    return Status.NOT_INITIALIZED


def read_euroc_trajectory(path: str | PathLike[str], frame_times: np.ndarray | None = None,
                          time_offset: float = 0.0) -> Trajectory:
    """ORB-SLAM3's ``SaveTrajectoryEuRoC`` file: ``t_ns x y z qx qy qz qw`` rows.

    Read by :mod:`vio_gym.trajectory_formats` (through
    :func:`vio_gym_adapters.external.adapter.read_program_trajectory`). Times are snapped
    to the nearest of ``frame_times`` within 1 ms (the file prints a few digits only) after
    subtracting ``time_offset``; of rows that land on one time the last is kept.
    """
    from vio_gym_adapters.external.adapter import read_program_trajectory

    p = Path(path)
    if not p.is_file() or p.stat().st_size == 0:
        return Trajectory.empty()
    tr = read_program_trajectory(p, time_unit="ns")
    if len(tr) == 0:
        return tr
    t, T = tr.t - time_offset, tr.T
    if frame_times is not None and len(frame_times):
        ft = np.asarray(frame_times, dtype=np.float64)
        j = np.clip(np.searchsorted(ft, t), 1, len(ft) - 1)
        near = np.where(np.abs(ft[j - 1] - t) <= np.abs(ft[j] - t), j - 1, j)
        t = np.where(np.abs(ft[near] - t) < 1e-3, ft[near], t)
    keep = np.ones(len(t), bool)
    keep[:-1] = np.diff(t) > 0
    return Trajectory(t[keep], T[keep])


class OrbSlam3(WorkerEpisodes):
    """ORB-SLAM3 stereo-inertial through pyorbslam3, in a worker process.

    Not deterministic (``deterministic = False``): ORB-SLAM3's mapping threads race with
    tracking, so two runs on the same data differ.

    Args:
        vocabulary: path of a DBoW2 text vocabulary (e.g. the official ``ORBvoc.txt``);
            default ``$VIO_GYM_ORBVOC`` or vio_gym's own (built and cached if missing).
        vocabulary_options: options of :func:`.vocabulary.build_vocabulary` for the
            built vocabulary (``k``, ``levels``, ``source``...).
        options: :class:`~.settings.OrbSlam3Options` fields (ORB extractor, ``th_depth``...).
        timeout: seconds allowed for one frame before the worker is killed.
        open_timeout: seconds allowed for loading the vocabulary and settings.
        recently_lost: ``"lost"`` or ``"ok"`` (see the module note).
        jump_translation, jump_rotation_deg: world-jump thresholds of the segmenter.
        settings_drop, settings_extra: keys removed from / added to the settings file
            (tests use them to provoke ORB-SLAM3's exit()).
        workdir: parent folder for each episode's work folder (settings, log, trajectory);
            default the system temp folder. ``keep_workdir`` keeps it after ``close``.

    From a scenario or the command line, ``vocabulary``, ``workdir`` and file names in
    ``settings_extra`` / ``vocabulary_options`` must lie in the folders the user named
    (or vio_gym's cache), else they need ``--allow-import`` (:mod:`vio_gym.trust`).
    """

    deterministic = False
    #: Behaviour version: bumped whenever a change moves the numbers this estimator
    #: produces (``bench/sections.py`` records it; the staleness test compares).
    version = "2"

    def __init__(
        self,
        *,
        vocabulary: str | PathLike[str] | None = None,
        vocabulary_options: Mapping[str, Any] | None = None,
        options: Mapping[str, Any] | None = None,
        timeout: float = 60.0,
        open_timeout: float = 300.0,
        recently_lost: str = "lost",
        jump_translation: float = 0.05,
        jump_rotation_deg: float = 1.5,
        settings_drop: Sequence[str] = (),
        settings_extra: Mapping[str, Any] | None = None,
        workdir: str | PathLike[str] | None = None,
        keep_workdir: bool = False,
    ) -> None:
        if recently_lost not in ("lost", "ok"):
            raise EstimatorError(f"recently_lost must be 'lost' or 'ok', got {recently_lost!r}",
                                 field="recently_lost")
        if not (float(timeout) > 0 and float(open_timeout) > 0):
            raise EstimatorError("timeouts must be positive", field="timeout")
        self.vocabulary = None if vocabulary is None else str(vocabulary)
        self.vocabulary_options = dict(vocabulary_options or {})
        self.options = OrbSlam3Options.from_dict(options)
        self.timeout = float(timeout)
        self.open_timeout = float(open_timeout)
        self.recently_lost = recently_lost
        self.settings_drop = tuple(settings_drop)
        self.settings_extra = dict(settings_extra or {})
        self.workdir_parent = None if workdir is None else Path(workdir)
        self.keep_workdir = bool(keep_workdir)
        for name, value in (("jump_translation", jump_translation), ("jump_rotation_deg", jump_rotation_deg)):
            try:
                ok = math.isfinite(float(value)) and float(value) > 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise EstimatorError(f"{name} must be a positive number, got {value!r}", field=name)
        self.segmenter = WorldJumpSegmenter(translation=float(jump_translation),
                                            rotation_deg=float(jump_rotation_deg))
        self._proc: NativeProcess | None = None
        self._workdir: Path | None = None
        self._calibration: Calibration | None = None
        self._T_C0_B = np.eye(4)
        self._derotated = None
        self._times: list[float] = []
        self._final: Trajectory | None = None
        self.states: list[str] = []
        #: frame times (s) at which ORB-SLAM3 reported a big map change (loop closure, merge)
        self.map_events: list[float] = []
        self.vocabulary_path: Path | None = None

    @staticmethod
    def available() -> tuple[bool, str]:
        """Whether pyorbslam3 is installed (the vocabulary is built on first use if missing)."""
        if importlib.util.find_spec("pyorbslam3") is None:
            return False, "pyorbslam3 is not installed (pip install 'vio-gym[orbslam3]')"
        from vio_gym_adapters.orbslam3.vocabulary import ENV_VAR, default_vocabulary_path

        if os.environ.get(ENV_VAR):
            return True, f"vocabulary from ${ENV_VAR}"
        if default_vocabulary_path().is_file():
            return True, "vio_gym vocabulary cached"
        return True, "vocabulary not cached yet: built on first use (or run `vio-gym vocab build`)"

    # -- the estimator protocol ------------------------------------------------------------
    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        """Start a fresh ORB-SLAM3 for ``calibration`` (ORB-SLAM3 is not seedable; ignored)."""
        from vio_gym_adapters.orbslam3.vocabulary import resolve_vocabulary

        self.close()
        self._calibration = calibration
        self._T_C0_B = inv_T(calibration.cameras[0].T_B_C)
        # a turned rig: camera 2's images are re-rendered in camera 1's orientation (settings)
        self._derotated = derotated_camera(calibration, self.options)
        self.vocabulary_path = resolve_vocabulary(self.vocabulary, **self.vocabulary_options)
        self._new_workdir("orbslam3")
        settings = write_settings(self._workdir / "settings.yaml", calibration, self.options,
                                  fps=None, drop=self.settings_drop, extra=self.settings_extra)
        self.segmenter.reset()
        self._times, self.states, self._final, self.map_events = [], [], None, []
        self._tracked = False
        self.final_note: str | None = None
        self._start_worker("orbslam3", "ORB-SLAM3", self.timeout)
        self._proc.request("open", str(self.vocabulary_path), str(settings), timeout=self.open_timeout)

    def step(self, observation: Observation) -> Estimate:
        if self._proc is None or self._calibration is None:
            raise EstimatorError("step() before reset()", field="reset")
        t_cam = float(np.asarray(observation["t"]))
        t = t_cam + self._calibration.time_offset  # ORB-SLAM3 wants one clock: the IMU's
        imu = np.array(observation["imu"], dtype=np.float64).reshape(-1, 7)
        left = np.ascontiguousarray(observation["cam0"], dtype=np.uint8)
        right = np.ascontiguousarray(observation["cam1"], dtype=np.uint8)
        if self._derotated is not None:
            right = self._derotated.warp(right)
        state, pose_valid, pose_wc, _n, _imu_time, map_changed = self._proc.request("track", t, left, right, imu)
        self._last_T_W_C = np.asarray(pose_wc, dtype=np.float64) if pose_valid and pose_wc is not None else None
        if map_changed:  # a loop closure, map merge or global BA since the last frame
            self.map_events.append(t_cam)
        name = STATE_NAMES.get(state, str(state))
        self.states.append(name)
        self._times.append(t_cam)
        self.segmenter.add_imu(imu)
        status = map_state(name, pose_valid and pose_wc is not None, self.recently_lost)
        self._tracked = self._tracked or bool(pose_valid)
        if status != Status.OK:
            return Estimate(np.eye(4), status)
        T_W_C = np.asarray(pose_wc, dtype=np.float64)
        if not is_rigid(T_W_C, tol=1e-3):
            return Estimate.lost()
        T_W_B = T_W_C @ self._T_C0_B
        T_out = self.segmenter.update(t, T_W_B)
        # re-orthonormalise (ORB-SLAM3 computes in float32)
        u, _, vt = np.linalg.svd(T_out[:3, :3])
        T_out = T_out.copy()
        T_out[:3, :3] = u @ vt
        return Estimate(T_out, Status.OK)

    def tracked_map_points(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The map points ORB-SLAM3 tracked in the last frame -- its inliers, in its own
        world frame (N, 3) -- and that frame's camera-0 pose ``T_C_W`` (None when it had
        no pose), to see where its features are (e.g. on an occluder). One extra request
        to the worker; not used by :meth:`step`."""
        if self._proc is None:
            raise EstimatorError("tracked_map_points() before reset()", field="reset")
        points = self._proc.request("map_points")
        T_W_C = getattr(self, "_last_T_W_C", None)
        return points, (None if T_W_C is None else np.linalg.inv(T_W_C))

    def final_trajectory(self) -> Trajectory | None:
        """ORB-SLAM3's saved trajectory after shutdown (body poses), or None if it has none.

        A map that never held a pose (ORB-SLAM3 did not initialise) has no trajectory to
        save — asking ORB-SLAM3 for one makes it raise — so that is None, and
        :attr:`final_note` says why.
        """
        if self._final is None and self._proc is not None and not getattr(self, "_tracked", True):
            self.final_note = (f"ORB-SLAM3 never initialised (last state {self.states[-1] if self.states else 'none'}):"
                               " its map is empty")
            return None
        if self._final is None and self._proc is not None and self._proc.alive and self._workdir is not None:
            path = self._workdir / "trajectory_euroc.txt"
            self._proc.request("finish", str(path), timeout=max(self.timeout, 120.0))
            offset = self._calibration.time_offset if self._calibration is not None else 0.0
            self._final = read_euroc_trajectory(path, np.array(self._times), time_offset=offset)
        if self._final is None or len(self._final) == 0:
            return None
        return self._final

    @property
    def segments(self) -> list[dict[str, Any]]:
        """The live-pose segments of the last episode (start, end, cause, frames)."""
        return [s.to_dict() for s in self.segmenter.segments]
