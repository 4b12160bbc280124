"""A tiny in-memory sequence and environment for the wrappers' examples and tests.

:func:`tiny_sequence` is an :class:`~vio_gym.data.memory.ArraySequence` (read-only
buffers); :func:`tiny_env` plays it in :class:`vio_gym.env.VioEnv`; :func:`rollout`
steps an environment with ground-truth actions.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.memory import ArraySequence
from vio_gym.geometry import make_T
from vio_gym.trajectory import Trajectory


def tiny_sequence(
    frames: int = 20,
    width: int = 64,
    height: int = 48,
    frame_rate: float = 20.0,
    imu_rate: float = 200.0,
    constant: int | None = None,
    distortion_model: str = "radtan",
    seed: int = 0,
) -> ArraySequence:
    """A short stereo-inertial sequence in memory, deterministic from ``seed``.

    The rig walks forward at 0.5 m/s; the images are a random texture scrolling by 4 px
    per frame (or a constant grey level ``constant``, for exact pixel counts); the
    cameras look along body x with a 10 cm baseline; ``distortion_model`` ``"radtan"``
    or ``"equidistant"`` has k1 = -0.05.
    """
    rng = np.random.default_rng(seed)
    f = 0.5 * width
    dist = {"none": (), "radtan": (-0.05, 0.01, 0.0, 0.0), "equidistant": (-0.05, 0.01, 0.0, 0.0)}
    R_B_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cams = tuple(
        CameraCalibration(
            width=width, height=height, intrinsics=(f, f, width / 2.0, height / 2.0),
            distortion_model=distortion_model, distortion=dist[distortion_model],
            T_B_C=make_T(R_B_C, [0.05, 0.05 - 0.1 * i, 0.0]), name=f"cam{i}",
        )
        for i in range(2)
    )
    calibration = Calibration(cameras=cams, imu=ImuCalibration(rate=imu_rate))
    times = np.arange(frames) / frame_rate
    t_imu = np.arange(-0.1, times[-1] + 1e-9, 1.0 / imu_rate)
    imu = np.zeros((t_imu.size, 7))
    imu[:, 0] = t_imu
    imu[:, 1:4] = 0.01 * rng.standard_normal((t_imu.size, 3))
    imu[:, 6] = 9.81
    if constant is not None:
        images = np.full((frames, 2, height, width), constant, np.uint8)
    else:
        tex = rng.integers(0, 256, size=(height, width + frames * 4 + 2), dtype=np.uint8)
        images = np.stack([
            np.stack([tex[:, 4 * i:4 * i + width], tex[:, 4 * i + 2:4 * i + 2 + width]]) for i in range(frames)
        ])
    poses = make_T(np.broadcast_to(np.eye(3), (frames, 3, 3)), np.c_[0.5 * times, np.zeros((frames, 2))])
    return ArraySequence(times, images, imu, calibration, Trajectory(times.copy(), poses), id="memory/tiny")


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


def tiny_env(**sequence_options: Any) -> gym.Env:
    """A :class:`~vio_gym.env.VioEnv` over :func:`tiny_sequence` (``**sequence_options``)."""
    from vio_gym.env import VioEnv

    return VioEnv(tiny_sequence(**sequence_options))
