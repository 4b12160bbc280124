"""A sequence held in memory: arrays in, Sequence out (small recordings, tests, converted streams)."""

from __future__ import annotations

import hashlib
import json

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.data.sequence import Sequence
from vio_gym.errors import SequenceError
from vio_gym.trajectory import Trajectory


class ArraySequence(Sequence):
    """A sequence from arrays.

    Args:
        frame_times: (N,) strictly increasing seconds.
        frames: (N, 2, H, W) uint8 stereo images.
        imu: (M, 7) rows ``[t, wx, wy, wz, ax, ay, az]``, time strictly increasing.
        calibration: the rig's calibration.
        ground_truth: ``T_W_G`` trajectory (default empty).
        id: sequence id.
    """

    def __init__(self, frame_times: np.ndarray, frames: np.ndarray, imu: np.ndarray,
                 calibration: Calibration, ground_truth: Trajectory | None = None,
                 id: str = "memory/sequence") -> None:
        ft = np.array(frame_times, dtype=np.float64).reshape(-1)
        fr = np.array(frames, dtype=np.uint8)
        im = np.array(imu, dtype=np.float64)
        if im.ndim != 2 or im.shape[1] != 7:
            if im.size:
                raise SequenceError(f"IMU must be (M, 7) rows [t, wx, wy, wz, ax, ay, az], got {im.shape}", field="imu")
            im = im.reshape(0, 7)
        if fr.ndim != 4 or fr.shape[0] != ft.shape[0] or fr.shape[1] != 2:
            raise SequenceError(f"frames must be (N, 2, H, W) with N = {ft.shape[0]}, got {fr.shape}", field="frames")
        if ft.size > 1 and not np.all(np.diff(ft) > 0):
            raise SequenceError("frame times must increase strictly", field="frame_times")
        if im.shape[0] > 1 and not np.all(np.diff(im[:, 0]) > 0):
            raise SequenceError("IMU times must increase strictly", field="imu")
        if not np.all(np.isfinite(im)):
            raise SequenceError("IMU holds NaN or infinite values", field="imu")
        for a in (ft, fr, im):
            a.setflags(write=False)
        self._ft, self._fr, self._imu = ft, fr, im
        self._cal = calibration
        self._gt = ground_truth if ground_truth is not None else Trajectory.empty()
        self._id = id

    @property
    def id(self) -> str:
        return self._id

    @property
    def calibration(self) -> Calibration:
        return self._cal

    @property
    def frame_times(self) -> np.ndarray:
        return self._ft

    @property
    def imu(self) -> np.ndarray:
        return self._imu

    @property
    def ground_truth(self) -> Trajectory:
        return self._gt

    def images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        return self._fr[index, 0], self._fr[index, 1]

    def fingerprint(self) -> str:
        h = hashlib.sha1(self._id.encode())
        for a in (self._ft, self._fr, self._imu, self._gt.t, self._gt.T):
            h.update(a.tobytes())
        h.update(json.dumps(self._cal.to_dict(), sort_keys=True).encode())
        return h.hexdigest()[:16]
