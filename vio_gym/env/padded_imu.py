"""PaddedImu: a fixed-size IMU block, so vector environments can use shared memory."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from vio_gym.errors import VioGymError


class PaddedImu(gymnasium.ObservationWrapper, gymnasium.utils.RecordConstructorArgs):
    """Replace the variable-length ``imu`` (n, 7) by a zero-padded ``(max_n, 7)`` block
    plus ``imu_count`` (0-d int64): the first ``imu_count`` rows are the samples.

    ``AsyncVectorEnv`` with ``shared_memory=True`` needs fixed-shape observations;
    gymnasium's ``Sequence`` space has none. ``max_n`` defaults to the largest number of
    IMU samples one observation can carry (plus a margin of 2 rows): those between two
    frames of the sequence, or, with a :class:`~vio_gym.wrappers.FrameDrop` inside (whose
    observations carry the IMU of the frames dropped before them), those of the longest
    run of frames it may merge -- for any drop rate, the whole sequence's. An observation
    with more samples raises an error rather than silently dropping data.

    Apply it last: perturbation wrappers act on the unpadded IMU rows and refuse to wrap
    a ``PaddedImu``.

    Example:
        >>> import gymnasium, vio_gym
        >>> from vio_gym.env import PaddedImu
        >>> env = PaddedImu(gymnasium.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": 1.0}))
        >>> obs, _ = env.reset(seed=0)
        >>> obs["imu"].shape[0] == env.max_n, int(obs["imu_count"]) > 0
        (True, True)
    """

    def __init__(self, env: gymnasium.Env, max_n: int | None = None) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self, max_n=max_n)
        gymnasium.ObservationWrapper.__init__(self, env)
        if max_n is None:
            from vio_gym.wrappers.base import stack_of

            merged = [int(getattr(w, "max_frames_merged", 1)) for w in stack_of(env)]
            max_n = _max_samples(env.unwrapped, max(merged, default=1)) + 2
        if int(max_n) != max_n or max_n < 1:
            raise VioGymError(f"must be a positive integer, got {max_n!r}", field="max_n")
        self.max_n = int(max_n)
        inner = env.observation_space
        if not isinstance(inner, spaces.Dict) or "imu" not in inner.spaces:
            raise VioGymError("the environment's observation has no 'imu' entry", field="observation_space")
        row = inner["imu"].feature_space if isinstance(inner["imu"], spaces.Sequence) else None
        low = np.broadcast_to(row.low if row is not None else -np.inf, (7,))
        high = np.broadcast_to(row.high if row is not None else np.inf, (7,))
        # Padding rows are zeros: the bounds must admit 0.
        low = np.minimum(low, 0.0)
        high = np.maximum(high, 0.0)
        self.observation_space = spaces.Dict(
            {
                **{k: v for k, v in inner.spaces.items() if k != "imu"},
                "imu": spaces.Box(
                    low=np.tile(low, (self.max_n, 1)), high=np.tile(high, (self.max_n, 1)),
                    shape=(self.max_n, 7), dtype=np.float64,
                ),
                "imu_count": spaces.Box(0, self.max_n, shape=(), dtype=np.int64),
            }
        )

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        imu = np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7)
        n = imu.shape[0]
        if n > self.max_n:
            raise VioGymError(
                f"{n} IMU samples in one frame exceed max_n={self.max_n}; pass a larger max_n",
                field="max_n",
            )
        padded = np.zeros((self.max_n, 7))
        padded[:n] = imu
        out = dict(observation)
        out["imu"] = padded
        out["imu_count"] = np.array(n, dtype=np.int64)
        return out


def unpad_imu(observation: dict[str, Any]) -> np.ndarray:
    """The (n, 7) IMU samples of a padded observation (a view)."""
    return observation["imu"][: int(observation["imu_count"])]


def _max_samples(env: Any, frames: int = 1) -> int:
    """Most IMU samples in ``frames`` consecutive frame intervals of ``env``'s sequence."""
    seq = env.sequence
    times = np.asarray(seq.frame_times, dtype=np.float64)
    imu_t = np.asarray(seq.imu[:, 0], dtype=np.float64)
    dt = float(np.median(np.diff(times))) if times.size > 1 else 0.05
    edges = np.concatenate([[times[0] - dt], times])
    cum = np.searchsorted(imu_t, edges, side="right")
    w = min(max(int(frames), 1), cum.size - 1)
    counts = cum[w:] - cum[:-w] if w > 0 else np.zeros(0, dtype=np.int64)
    return int(counts.max()) if counts.size else 0
