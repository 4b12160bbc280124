"""A tiny in-memory sequence and environment for the wrappers' examples and unit tests.

:class:`MemorySequence` is a real :class:`~vio_gym.data.sequence.Sequence` held in
memory (a slow forward walk, random-texture images, read-only buffers); :func:`tiny_env`
wraps it in :class:`vio_gym.env.VioEnv` when that is available, else in a minimal
environment with the same observation contract (``cam0``, ``cam1``, ``imu``, ``t``;
reset ``info["calibration"]``; ``unwrapped.sequence``).
"""

from __future__ import annotations

import hashlib
from typing import Any

import gymnasium as gym
import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.sequence import Sequence
from vio_gym.geometry import make_T
from vio_gym.trajectory import Trajectory


class MemorySequence(Sequence):
    """A short stereo-inertial sequence generated in memory, deterministic from ``seed``.

    Args:
        frames: number of stereo frames (at ``frame_rate`` Hz).
        width, height: image size.
        imu_rate: IMU rate (Hz).
        constant: if given, every image is this grey level (for exact pixel counts).
        distortion_model: ``"radtan"`` or ``"equidistant"`` (k1 = -0.05) or ``"none"``.
        seed: seed of the textures and of the IMU values.
    """

    def __init__(
        self,
        frames: int = 20,
        width: int = 64,
        height: int = 48,
        frame_rate: float = 20.0,
        imu_rate: float = 200.0,
        constant: int | None = None,
        distortion_model: str = "radtan",
        seed: int = 0,
    ) -> None:
        rng = np.random.default_rng(seed)
        f = 0.5 * width
        dist = {"none": (), "radtan": (-0.05, 0.01, 0.0, 0.0), "equidistant": (-0.05, 0.01, 0.0, 0.0)}
        R_B_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # camera looks along body x
        cams = tuple(
            CameraCalibration(
                width=width, height=height, intrinsics=(f, f, width / 2.0, height / 2.0),
                distortion_model=distortion_model, distortion=dist[distortion_model],
                T_B_C=make_T(R_B_C, [0.05, 0.05 - 0.1 * i, 0.0]), name=f"cam{i}",
            )
            for i in range(2)
        )
        self._calibration = Calibration(cameras=cams, imu=ImuCalibration(rate=imu_rate))
        self._frame_times = np.arange(frames) / frame_rate
        t_imu = np.arange(-0.1, self._frame_times[-1] + 1e-9, 1.0 / imu_rate)
        imu = np.zeros((t_imu.size, 7))
        imu[:, 0] = t_imu
        imu[:, 1:4] = 0.01 * rng.standard_normal((t_imu.size, 3))
        imu[:, 6] = 9.81
        imu.setflags(write=False)
        self._imu = imu
        poses = make_T(np.broadcast_to(np.eye(3), (frames, 3, 3)), np.c_[0.5 * self._frame_times, np.zeros((frames, 2))])
        self._gt = Trajectory(self._frame_times.copy(), poses)
        if constant is not None:
            base = np.full((height, width), constant, np.uint8)
            self._images = [(base, base)] * frames
        else:
            tex = rng.integers(0, 256, size=(height, width + frames * 4), dtype=np.uint8)
            self._images = [
                (np.ascontiguousarray(tex[:, 4 * i:4 * i + width]), np.ascontiguousarray(tex[:, 4 * i + 2:4 * i + 2 + width]))
                for i in range(frames)
            ]
        for pair in self._images:
            for img in pair:
                img.setflags(write=False)
        self._key = hashlib.sha1(repr((frames, width, height, constant, distortion_model, seed)).encode()).hexdigest()[:16]

    @property
    def id(self) -> str:
        return "memory/tiny"

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def frame_times(self) -> np.ndarray:
        return self._frame_times

    @property
    def imu(self) -> np.ndarray:
        return self._imu

    @property
    def ground_truth(self) -> Trajectory:
        return self._gt

    def images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        return self._images[index]

    def fingerprint(self) -> str:
        return self._key


class MinimalEnv(gym.Env):
    """The observation contract of VioEnv over a sequence, without scoring (tests only)."""

    metadata = {"render_modes": []}

    def __init__(self, sequence: Sequence) -> None:
        self.sequence = sequence
        cam = sequence.calibration.cameras[0]
        img = gym.spaces.Box(0, 255, (cam.height, cam.width), np.uint8)
        self.observation_space = gym.spaces.Dict({
            "cam0": img, "cam1": img,
            "imu": gym.spaces.Sequence(gym.spaces.Box(-np.inf, np.inf, (7,), np.float64), stack=True),
            "t": gym.spaces.Box(-np.inf, np.inf, (), np.float64),
        })
        self.action_space = gym.spaces.Dict({
            "pose": gym.spaces.Box(-np.inf, np.inf, (7,), np.float64),
            "status": gym.spaces.Discrete(3),
        })
        self._k = 0

    def _obs(self) -> dict[str, Any]:
        t = self.sequence.frame_times
        k = self._k
        t_prev = t[k - 1] if k > 0 else -np.inf
        c0, c1 = self.sequence.images(k)
        return {"cam0": c0, "cam1": c1, "imu": self.sequence.imu_between(t_prev, t[k]), "t": np.array(t[k])}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._k = 0
        info = {"calibration": self.sequence.calibration, "sequence_id": self.sequence.id, "frame_index": 0}
        return self._obs(), info

    def step(self, action: Any):
        self._k += 1
        last = self._k >= len(self.sequence) - 1
        return self._obs(), 0.0, last, False, {"frame_index": self._k}


def tiny_env(**sequence_options: Any) -> gym.Env:
    """A small environment over a :class:`MemorySequence` (VioEnv when available)."""
    seq = MemorySequence(**sequence_options)
    try:
        from vio_gym.env import VioEnv
    except ImportError:
        return MinimalEnv(seq)
    return VioEnv(seq)


def truth_action(env: gym.Env, t: float) -> dict[str, Any]:
    """The action a perfect estimator would give for time ``t`` (ground-truth body pose)."""
    from vio_gym.estimator import Estimate, Status
    from vio_gym.geometry import inv_T

    seq = env.unwrapped.sequence
    T_W_G = seq.ground_truth.interpolate(np.array([float(t)])).T[0]
    return Estimate(T_W_G @ inv_T(seq.calibration.T_B_G), Status.OK).to_action()


def rollout(env: gym.Env, seed: int | None = 0, steps: int | None = None) -> tuple[list[dict], dict]:
    """Reset with ``seed`` and step with ground-truth actions; ``(observations, reset info)``."""
    obs, info = env.reset(seed=seed)
    out = [obs]
    while steps is None or len(out) <= steps:
        obs, _, terminated, truncated, _ = env.step(truth_action(env, float(out[-1]["t"])))
        out.append(obs)
        if terminated or truncated:
            break
    return out, info
