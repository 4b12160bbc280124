"""The sequence contract every data source implements.

A sequence is a recording (or a synthetic one): calibration, a timeline of stereo frames,
the IMU stream and the ground truth. Times are float64 seconds on one clock (the camera
clock); IMU rows are ``[t, wx, wy, wz, ax, ay, az]`` in the IMU frame (rad/s, m/s^2).
Ground truth is ``T_W_G`` with the sequence's ``calibration.T_B_G`` relating G to the
body.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.trajectory import Trajectory


class Sequence(ABC):
    """Base class of sequence sources.

    Subclasses provide ``id``, ``calibration``, ``frame_times``, ``imu``,
    ``ground_truth``, ``images(i)`` and ``fingerprint()``; the rest derives from those.
    Arrays a sequence returns may be read-only views of its own buffers: copy before
    changing them.
    """

    @property
    @abstractmethod
    def id(self) -> str:
        """Canonical id ``dataset/name`` (e.g. ``synthetic/tunnel``, ``cerberus/seq3``)."""

    @property
    @abstractmethod
    def calibration(self) -> Calibration:
        """The true calibration of the rig."""

    @property
    @abstractmethod
    def frame_times(self) -> np.ndarray:
        """(N,) float64 timestamps of the stereo frames, strictly increasing."""

    @property
    @abstractmethod
    def imu(self) -> np.ndarray:
        """(M,7) float64 IMU samples, time strictly increasing."""

    @property
    @abstractmethod
    def ground_truth(self) -> Trajectory:
        """Ground-truth trajectory ``T_W_G``."""

    @abstractmethod
    def images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The stereo pair of frame ``index`` as uint8 (H, W) arrays (possibly read-only)."""

    @abstractmethod
    def fingerprint(self) -> str:
        """A short hex digest of the sequence's identity and content (cache key)."""

    @property
    def frame_stamps_ns(self) -> np.ndarray:
        """(N,) int64 frame stamps in nanoseconds: the recording's own where it stores them
        (EuRoC file names, bag header stamps), else ``round(t * 1e9)``. Float64 seconds
        cannot hold epoch nanoseconds (their spacing near 1.4e9 s is 238 ns); writers use
        these so a recording round-trips bit for bit."""
        return np.round(np.asarray(self.frame_times) * 1e9).astype(np.int64)

    @property
    def imu_stamps_ns(self) -> np.ndarray:
        """(M,) int64 IMU stamps in nanoseconds (see :attr:`frame_stamps_ns`)."""
        return np.round(np.asarray(self.imu)[:, 0] * 1e9).astype(np.int64)

    def describe(self) -> dict[str, Any]:
        """Small, serialisable description (for run records)."""
        return {
            "id": self.id,
            "fingerprint": self.fingerprint(),
            "frames": len(self),
            "duration": self.duration,
        }

    def __len__(self) -> int:
        return int(self.frame_times.shape[0])

    @property
    def duration(self) -> float:
        ft = self.frame_times
        return float(ft[-1] - ft[0]) if len(ft) else 0.0

    def imu_between(self, t0: float, t1: float) -> np.ndarray:
        """A copy of the IMU rows with ``t0 < t <= t1``."""
        imu = self.imu
        i0 = int(np.searchsorted(imu[:, 0], t0, side="right"))
        i1 = int(np.searchsorted(imu[:, 0], t1, side="right"))
        return imu[i0:i1].copy()

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release files or memory maps (optional)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.id!r}, frames={len(self)})"
