"""ORB-SLAM3's handler in the native worker process (:mod:`vio_gym_adapters.native.worker`).

Owns one ``pyorbslam3.Slam``. ORB-SLAM3 calls ``exit()`` on a bad settings file and may
crash: that kills only the worker. Requests: ``("open", vocab, settings)``,
``("track", t, left, right, imu)``, ``("map_points",)``, ``("finish", trajectory_path)``,
``("timing",)``, ``("quit",)``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


class OrbSlam3Worker:
    """One ORB-SLAM3 stereo-inertial system, driven request by request."""

    def __init__(self) -> None:
        self.slam: Any = None
        #: summed over the episode: process CPU (every thread) and wall time inside ``track_stereo``
        self.track_cpu = 0.0
        self.track_wall = 0.0
        #: this (the request loop's) thread's CPU between two ``track`` requests: unpickling
        #: a request, pickling a reply -- the worker's share of the adapter's overhead
        self.loop_cpu = 0.0
        self._left_at: float | None = None

    def open(self, vocab: str, settings: str) -> None:
        import pyorbslam3

        self.slam = pyorbslam3.Slam(vocab, settings, pyorbslam3.Sensor.IMU_STEREO, use_viewer=False)

    def track(self, t: float, left: np.ndarray, right: np.ndarray, imu: np.ndarray) -> tuple:
        """``(state, pose_valid, T_W_C or None, tracked points, time since IMU init, map changed)``."""
        entered = time.thread_time()
        if self._left_at is not None:
            self.loop_cpu += entered - self._left_at
        c, w = time.process_time(), time.perf_counter()
        r = self.slam.track_stereo(left, right, t, imu=imu)
        self.track_wall += time.perf_counter() - w
        self.track_cpu += time.process_time() - c
        self._left_at = time.thread_time()
        pose = np.asarray(r.pose_wc, dtype=np.float64) if r.pose_valid else None
        return (int(r.state), bool(r.pose_valid), pose, int(r.num_tracked_points),
                float(self.slam.time_from_imu_init()), bool(self.slam.map_changed()))

    def timing(self) -> dict[str, float]:
        """ORB-SLAM3's own time so far: ``system_cpu_seconds`` (process CPU, its mapping
        threads' share during the call included) and ``system_wall_seconds`` inside
        ``track_stereo`` (the binding's image conversion included: it is ORB-SLAM3's API);
        ``loop_cpu_seconds``, the request loop's CPU between two frames (ORB-SLAM3's mapping
        threads also run there: the worker's process CPU minus this is ORB-SLAM3's)."""
        return {"system_cpu_seconds": self.track_cpu, "system_wall_seconds": self.track_wall,
                "loop_cpu_seconds": self.loop_cpu}

    def map_points(self) -> np.ndarray:
        """World positions (N, 3) of the map points the last frame tracked: its inliers
        (ORB-SLAM3 clears the frame's outliers before it reports them)."""
        return np.asarray(self.slam.tracked_map_points(), dtype=np.float64).reshape(-1, 3)

    def finish(self, path: str) -> str:
        self.slam.shutdown()
        self.slam.save_trajectory_euroc(path)
        return path

    def close(self) -> None:
        if self.slam is not None and not self.slam.is_shutdown():
            self.slam.shutdown()
