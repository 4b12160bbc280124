"""A tiny in-memory sequence for environment tests (no tests of its own here).

Images are read-only views of one stored buffer, exactly the kind of array an
environment must not hand out without copying.
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.memory import ArraySequence
from vio_gym.geometry import make_T, so3_exp
from vio_gym.trajectory import Trajectory


class TinySequence(ArraySequence):
    """A body moving on a circle of radius 2 m at 0.5 m/s; 20 Hz stereo 32x24, 200 Hz IMU."""

    def __init__(self, duration: float = 3.0, rate: float = 20.0, name: str = "tiny") -> None:
        n = int(round(duration * rate)) + 1
        times = np.arange(n) / rate
        cam0 = CameraCalibration(32, 24, (30.0, 30.0, 16.0, 12.0), name="cam0")
        cam1 = CameraCalibration(32, 24, (30.0, 30.0, 16.0, 12.0), name="cam1",
                                 T_B_C=make_T(np.eye(3), [0.1, 0.0, 0.0]))
        cal = Calibration(cameras=(cam0, cam1), imu=ImuCalibration(rate=200.0),
                          T_B_G=make_T(so3_exp([0.0, 0.0, 0.3]), [0.05, 0.0, 0.0]))
        rng = np.random.default_rng(7)
        frames = rng.integers(0, 256, size=(n, 2, 24, 32), dtype=np.uint8)
        tg = np.arange(int(round(duration * 100)) + 1) / 100.0
        ang = 0.25 * tg
        T_W_B = make_T(so3_exp(np.stack([0 * ang, 0 * ang, ang + np.pi / 2], 1)),
                       np.stack([2 * np.cos(ang), 2 * np.sin(ang), 0 * ang], 1))
        gt = Trajectory(tg, T_W_B @ cal.T_B_G)
        ti = np.arange(int(round(duration * 200)) + 1) / 200.0 - 0.1
        imu = np.zeros((ti.size, 7))
        imu[:, 0] = ti
        imu[:, 3] = 0.25
        imu[:, 6] = 9.81
        super().__init__(times, frames, imu, cal, gt, id=f"test/{name}")
        self._frames = self._fr  # the stored buffer images are views of


def tiny_env(**kwargs):
    """A VioEnv over a fresh TinySequence (module-level: picklable for AsyncVectorEnv)."""
    from vio_gym.env import VioEnv

    duration = kwargs.pop("duration", 3.0)
    return VioEnv(TinySequence(duration=duration), **kwargs)


TINY_ID = "vio_gym_test/Tiny-v0"


def register_tiny() -> str:
    import gymnasium

    if TINY_ID not in gymnasium.registry:
        gymnasium.register(id=TINY_ID, entry_point="test_env_support:tiny_env")
    return TINY_ID


@pytest.fixture(scope="session")
def synthetic() -> None:
    """The synthetic tunnel opens (it is part of vio_gym: a failure here is a failure)."""
    from vio_gym.data import open_sequence

    open_sequence("synthetic/tunnel", duration=1.0).close()
