"""Trajectories: timestamps plus poses, with TUM text I/O.

A :class:`Trajectory` holds ``t`` (N,) float64 seconds, non-decreasing, and ``T``
(N,4,4) float64 poses ``T_W_X`` (the pose of some frame X in world W). Both arrays are
read-only; methods return new trajectories.

Repeated stamps are allowed because real files have them (the TUM RGB-D benchmark's own
ground truth, EuRoC ground truth exported by common tools) and evo keeps them; metrics
associate them as evo does. Consumers that need one pose per instant (interpolation,
speed profiles, a sequence's ground truth) use :meth:`Trajectory.unique`. Where the
stamps were read as integer nanoseconds, ``ns`` keeps them exactly (float64 seconds
cannot hold epoch nanoseconds: their spacing near 1.4e9 s is 238 ns), so writers put the
file's own stamps back.

TUM format: one pose a line, ``t x y z qx qy qz qw``, ``#`` starts a comment.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from typing import TYPE_CHECKING

import numpy as np

from vio_gym.errors import TrajectoryError
from vio_gym.geometry import T_from_pq, pq_from_T

if TYPE_CHECKING:  # scipy is imported where it is used: reading a file never needs it
    from scipy.spatial.transform import Rotation


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timestamped poses ``T_W_X``.

    Args:
        t: (N,) timestamps in seconds, non-decreasing.
        T: (N,4,4) poses.
        ns: optional (N,) int64 nanosecond stamps ``t`` was computed from (``t == ns / 1e9``).
    """

    t: np.ndarray
    T: np.ndarray
    ns: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=np.float64).reshape(-1)
        T = np.array(self.T, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4) or T.shape[0] != t.shape[0]:
            raise TrajectoryError(
                f"poses must be (N,4,4) with N = len(t) = {t.shape[0]}, got {T.shape}", field="T"
            )
        if not np.all(np.isfinite(t)):
            raise TrajectoryError("timestamps must be finite", field="t")
        if not np.all(np.isfinite(T)):
            bad = int(np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))[0])
            raise TrajectoryError(f"pose {bad} (t={t[bad]:.6f}) is not finite", field="T")
        if t.size > 1 and not np.all(np.diff(t) >= 0):
            bad = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
            raise TrajectoryError(
                f"timestamps must not decrease; pose {bad} at t={t[bad]:.9f} follows "
                f"t={t[bad - 1]:.9f}",
                field="t",
            )
        if self.ns is not None:
            ns = np.array(self.ns, dtype=np.int64).reshape(-1)
            if ns.shape != t.shape:
                raise TrajectoryError(f"ns must have {t.size} stamps, got {ns.size}", field="ns")
            ns.setflags(write=False)
            object.__setattr__(self, "ns", ns)
        t.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "T", T)

    # -- construction ---------------------------------------------------------------
    @classmethod
    def from_pq(cls, t: np.ndarray, p: np.ndarray, q_xyzw: np.ndarray,
                ns: np.ndarray | None = None) -> Trajectory:
        """From timestamps, positions (N,3) and quaternions (N,4) ``qx qy qz qw``."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        q = np.asarray(q_xyzw, dtype=np.float64).reshape(-1, 4)
        if len(p) == 0:
            return cls.empty()
        return cls(t, T_from_pq(p, q), ns)

    @classmethod
    def empty(cls) -> Trajectory:
        return cls(np.zeros(0), np.zeros((0, 4, 4)))

    @classmethod
    def from_tum(cls, path: str | PathLike[str]) -> Trajectory:
        """Read a TUM text file (:func:`vio_gym.trajectory_formats.read_tum`, the one reader);
        bad lines raise TrajectoryError naming file and line."""
        from vio_gym.trajectory_formats import read_tum

        return read_tum(path)

    def to_tum(self, path: str | PathLike[str]) -> None:
        """Write TUM text atomically (timestamps with 9 decimals)."""
        from vio_gym.atomic import atomic_write

        atomic_write(path, self.to_tum_text())

    def to_tum_text(self) -> str:
        p, q = pq_from_T(self.T) if len(self) else (np.zeros((0, 3)), np.zeros((0, 4)))
        lines = ["# t x y z qx qy qz qw"]
        for ti, pi, qi in zip(self.t, p, q):
            lines.append(
                f"{ti:.9f} {pi[0]:.9f} {pi[1]:.9f} {pi[2]:.9f} "
                f"{qi[0]:.9f} {qi[1]:.9f} {qi[2]:.9f} {qi[3]:.9f}"
            )
        return "\n".join(lines) + "\n"

    # -- views ----------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """(N,3) positions of X in W."""
        return self.T[:, :3, 3].copy()

    @property
    def quaternions(self) -> np.ndarray:
        """(N,4) orientations ``qx qy qz qw`` with qw >= 0."""
        return pq_from_T(self.T)[1]

    @property
    def rotations(self) -> Rotation:
        from scipy.spatial.transform import Rotation

        return Rotation.from_matrix(self.T[:, :3, :3])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    @property
    def stamps_ns(self) -> np.ndarray:
        """(N,) int64 nanosecond stamps: the exact ones read from a file, else ``round(t * 1e9)``."""
        if self.ns is not None:
            return self.ns
        return np.round(self.t * 1e9).astype(np.int64)

    def repeated(self) -> int:
        """How many poses repeat the stamp of the pose before them."""
        return int(np.count_nonzero(np.diff(self.t) == 0)) if len(self) > 1 else 0

    def unique(self) -> Trajectory:
        """One pose per stamp: of repeated stamps the first pose is kept (evo's choice too
        when it associates against the longer trajectory)."""
        if not self.repeated():
            return self
        return self.select(np.concatenate([[True], np.diff(self.t) > 0]))

    def slice(self, t0: float | None = None, t1: float | None = None) -> Trajectory:
        """Poses with ``t0 <= t <= t1`` (either bound may be None)."""
        m = np.ones(len(self), dtype=bool)
        if t0 is not None:
            m &= self.t >= t0
        if t1 is not None:
            m &= self.t <= t1
        return self.select(m)

    def select(self, index: np.ndarray) -> Trajectory:
        """Poses at an index array or boolean mask."""
        return Trajectory(self.t[index], self.T[index], None if self.ns is None else self.ns[index])

    def cumulative_distance(self) -> np.ndarray:
        """(N,) distance travelled along the positions up to each pose (m), starting at 0."""
        if len(self) == 0:
            return np.zeros(0)
        steps = np.linalg.norm(np.diff(self.T[:, :3, 3], axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(steps)])

    def path_length(self, t_end: float | None = None) -> float:
        """Length of the position path (m), up to ``t_end`` (linearly interpolated) if given."""
        if len(self) < 2:
            return 0.0
        cd = self.cumulative_distance()
        if t_end is None:
            return float(cd[-1])
        return float(np.interp(t_end, self.t, cd))

    def transform(self, left: np.ndarray | None = None, right: np.ndarray | None = None) -> Trajectory:
        """``left @ T_i @ right`` for every pose (change world and/or body frame)."""
        T = self.T
        if left is not None:
            T = np.asarray(left, dtype=np.float64) @ T
        if right is not None:
            T = T @ np.asarray(right, dtype=np.float64)
        return Trajectory(self.t, T, self.ns)

    def interpolate(self, times: np.ndarray) -> Trajectory:
        """Poses at ``times`` (inside [t0, tN]): linear in position, slerp in rotation.

        This is interpolation on SE(3) taken as R^3 x SO(3): the position moves on the
        straight line between the two samples and the rotation on the geodesic between
        theirs. (The screw-motion geodesic of SE(3) would move the position on a helix that
        depends on where the frame's origin sits; for a body's track between samples a few
        tens of ms apart the straight line is the better guess.) Of repeated stamps the
        first pose is used.
        """
        times = np.asarray(times, dtype=np.float64).reshape(-1)
        if self.repeated():
            return self.unique().interpolate(times)
        if len(self) < 2:
            raise TrajectoryError("need at least two poses to interpolate")
        if times.size and (times.min() < self.t[0] - 1e-12 or times.max() > self.t[-1] + 1e-12):
            raise TrajectoryError(
                f"interpolation times [{times.min():.6f}, {times.max():.6f}] leave the "
                f"trajectory span [{self.t[0]:.6f}, {self.t[-1]:.6f}]"
            )
        times_c = np.clip(times, self.t[0], self.t[-1])
        p = np.stack([np.interp(times_c, self.t, self.T[:, i, 3]) for i in range(3)], axis=1)
        from scipy.spatial.transform import Slerp

        R = Slerp(self.t, self.rotations)(times_c).as_matrix()
        T = np.zeros((times.size, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return Trajectory(times, T)

    def __repr__(self) -> str:
        if not len(self):
            return "Trajectory(empty)"
        return f"Trajectory(n={len(self)}, t=[{self.t[0]:.3f}, {self.t[-1]:.3f}] s)"
