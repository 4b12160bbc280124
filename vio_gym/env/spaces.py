"""Spaces of the environment: the pose action space and the observation space builder.

A pose is ``[x y z qx qy qz qw]`` (TUM order, metres, unit quaternion). It is not a box:
its quaternion lives on the unit sphere, so a ``Box`` would sample invalid poses and
``check_env`` would flag an unbounded or un-normalised action box. :class:`PoseSpace`
samples valid poses and checks membership properly; batched (vector environments) it is a
``Box(n, 7)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from vio_gym.calibration import Calibration
from vio_gym.estimator import Status

#: Largest |position| coordinate (m) a pose may have.
POSITION_BOUND = 1.0e6


class PoseSpace(spaces.Space[np.ndarray]):
    """Poses ``[x y z qx qy qz qw]``: positions within ``bound`` metres, unit quaternions.

    ``sample()`` draws a position from a standard normal (metres) and a uniformly random
    rotation, from this space's own generator.

    Example:
        >>> s = PoseSpace()
        >>> _ = s.seed(0)
        >>> p = s.sample()
        >>> p.shape, bool(abs(np.linalg.norm(p[3:]) - 1) < 1e-12), p in s
        ((7,), True, True)
    """

    def __init__(self, bound: float = POSITION_BOUND, seed: int | None = None) -> None:
        self.bound = float(bound)
        super().__init__(shape=(7,), dtype=np.float64, seed=seed)

    @property
    def is_np_flattenable(self) -> bool:
        return True

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        p = self.np_random.standard_normal(3)
        q = self.np_random.standard_normal(4)
        q /= np.linalg.norm(q)
        if q[3] < 0:
            q = -q
        return np.concatenate([p, q])

    def contains(self, x: Any) -> bool:
        x = np.asarray(x)
        if x.shape != (7,) or not np.issubdtype(x.dtype, np.floating):
            return False
        if not np.all(np.isfinite(x)) or np.any(np.abs(x[:3]) > self.bound):
            return False
        return bool(abs(np.linalg.norm(x[3:]) - 1.0) < 1e-6)

    def __repr__(self) -> str:
        return f"PoseSpace(bound={self.bound:g})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PoseSpace) and other.bound == self.bound

    __hash__ = object.__hash__


@batch_space.register(PoseSpace)
def _batch_pose_space(space: PoseSpace, n: int = 1) -> spaces.Box:
    low = np.tile(np.r_[[-space.bound] * 3, [-1.0] * 4], (n, 1))
    return spaces.Box(low=low, high=-low, shape=(n, 7), dtype=np.float64, seed=space.np_random)


def action_space() -> spaces.Dict:
    """``{"pose": PoseSpace, "status": Discrete(3)}`` — what ``Estimate.to_action()`` gives."""
    return spaces.Dict({"pose": PoseSpace(), "status": spaces.Discrete(len(Status))})


def imu_row_space() -> spaces.Box:
    """One IMU row ``[t, wx, wy, wz, ax, ay, az]``."""
    return spaces.Box(low=-np.inf, high=np.inf, shape=(7,), dtype=np.float64)


def observation_space(calibration: Calibration, t_first: float, t_last: float) -> spaces.Dict:
    """The observation space of a sequence: images of the calibrated size, IMU rows, time.

    ``t`` is bounded by the first and last frame times (finite bounds: ``check_env`` warns
    on infinite ones).
    """
    cams = calibration.cameras
    c0 = cams[0]
    c1 = cams[1] if len(cams) > 1 else cams[0]
    if t_last <= t_first:
        t_last = t_first + 1.0
    return spaces.Dict(
        {
            "cam0": spaces.Box(0, 255, shape=(c0.height, c0.width), dtype=np.uint8),
            "cam1": spaces.Box(0, 255, shape=(c1.height, c1.width), dtype=np.uint8),
            "imu": spaces.Sequence(imu_row_space(), stack=True),
            "t": spaces.Box(low=t_first, high=t_last, shape=(), dtype=np.float64),
        }
    )
