"""The episode record: what an agent answered at every frame, and how the run ended."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.env.failure import Failure, FailureRule, SilentDivergence
from vio_gym.estimator import Status
from vio_gym.geometry import T_from_pq
from vio_gym.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class EpisodeRecord:
    """One episode, frame by frame (arrays of length n = frames the agent answered).

    Args:
        sequence_id: id of the sequence.
        frame_index: (n,) sequence frame indices.
        t: (n,) frame times (s).
        status: (n,) :class:`~vio_gym.estimator.Status` values.
        pose: (n,7) estimated body poses ``x y z qx qy qz qw`` in the agent's world frame;
            NaN where the status is not OK.
        error_translation: (n,) per-step relative-motion translation error (m), NaN where
            it is undefined (see :class:`~vio_gym.env.VioEnv`, reward).
        error_rotation: (n,) per-step relative-motion rotation error (degrees) or NaN.
        reward: (n,) rewards given.
        agent_time: (n,) wall time (s) between the observation being returned and the
            answer arriving (the episode runner overwrites it with the time spent in
            ``estimator.step``).
        diagnostics: per-frame diagnostics dicts (None where the agent gave none).
        failure: the :class:`Failure`, or None if the run did not fail.
        end: ``"failure"``, ``"data_end"``, ``"max_steps"`` or ``"open"`` (not ended).
        rule: the failure rule applied.
        init_time: time of the first valid pose, or None.
        dropped: sequence indices of the frames stepped past unanswered (dropped frames:
            the agent never saw them, so nothing else is recorded for them).
        silent_divergence: the first frame at which an OK estimate's error passed the
            rule's fraction of the distance travelled (:class:`SilentDivergence`), or None.
        cost: (n,) CPU seconds of each answered frame's step (this process and the
            estimator's children; the episode runner measures it, NaN where nobody did;
            see :mod:`vio_gym.run.realtime`).
        latency: (n,) s from a frame's arrival at the sensor clock to its answer under a
            real-time playback (NaN without one).
        missed: sequence indices of the frames a real-time playback skipped because the
            estimator was busy (a subset of ``dropped``).
        realtime: the real-time settings (``cpu_scale``, ``policy``, ``replay``), or None.
    """

    sequence_id: str
    frame_index: np.ndarray
    t: np.ndarray
    status: np.ndarray
    pose: np.ndarray
    error_translation: np.ndarray
    error_rotation: np.ndarray
    reward: np.ndarray
    agent_time: np.ndarray
    diagnostics: list[dict[str, Any] | None] = field(default_factory=list)
    failure: Failure | None = None
    end: str = "open"
    rule: FailureRule = field(default_factory=FailureRule)
    init_time: float | None = None
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    silent_divergence: SilentDivergence | None = None
    cost: np.ndarray | None = None
    latency: np.ndarray | None = None
    missed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    realtime: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        n = len(self)
        for name in ("cost", "latency"):
            a = getattr(self, name)
            a = np.full(n, np.nan) if a is None else np.asarray(a, dtype=np.float64).reshape(-1)
            if a.shape != (n,):
                raise ValueError(f"{name} has {a.size} entries for {n} frames")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "missed", np.asarray(self.missed, dtype=np.int64).reshape(-1))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def failed(self) -> bool:
        return self.failure is not None

    @property
    def failure_time(self) -> float | None:
        return None if self.failure is None else self.failure.time

    @property
    def valid(self) -> np.ndarray:
        """(n,) mask of frames with an OK estimate."""
        return self.status == int(Status.OK)

    def online_trajectory(self) -> Trajectory:
        """The OK estimates as a trajectory of body poses ``T_W_B`` (agent's world frame)."""
        m = self.valid
        if not np.any(m):
            return Trajectory.empty()
        return Trajectory(self.t[m], T_from_pq(self.pose[m, :3], self.pose[m, 3:]))

    def with_agent_time(self, agent_time: np.ndarray) -> EpisodeRecord:
        """A copy with the per-frame agent time replaced (length must match)."""
        a = np.asarray(agent_time, dtype=np.float64).reshape(-1)
        if a.shape != self.t.shape:
            raise ValueError(f"agent_time has {a.size} entries for {len(self)} frames")
        return self.replace(agent_time=a)

    def replace(self, **changes: Any) -> EpisodeRecord:
        """A copy with the given fields replaced (``cost``, ``latency``, ``missed``, ...)."""
        kw = {k: getattr(self, k) for k in self.__dataclass_fields__}
        kw.update(changes)
        return EpisodeRecord(**kw)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (NaN becomes None)."""

        def col(a: np.ndarray) -> list:
            return [None if (isinstance(v, float) and v != v) else v for v in a.tolist()]

        return {
            "sequence_id": self.sequence_id,
            "frames": len(self),
            "frame_index": self.frame_index.tolist(),
            "t": self.t.tolist(),
            "status": self.status.tolist(),
            "pose": [col(p) for p in self.pose],
            "error_translation": col(self.error_translation),
            "error_rotation": col(self.error_rotation),
            "reward": self.reward.tolist(),
            "agent_time": self.agent_time.tolist(),
            "diagnostics": self.diagnostics,
            "failure": None if self.failure is None else self.failure.to_dict(),
            "end": self.end,
            "rule": self.rule.to_dict(),
            "init_time": self.init_time,
            "dropped": self.dropped.tolist(),
            "silent_divergence": None if self.silent_divergence is None else self.silent_divergence.to_dict(),
            "cost": col(self.cost),
            "latency": col(self.latency),
            "missed": self.missed.tolist(),
            "realtime": None if self.realtime is None else dict(self.realtime),
        }

    def __eq__(self, other: object) -> bool:
        # Wall and CPU times differ between identical runs; they are not part of the outcome
        # (the frames a real-time playback missed are).
        if not isinstance(other, EpisodeRecord):
            return NotImplemented
        arrays = ("frame_index", "t", "status", "pose", "error_translation", "error_rotation", "reward",
                  "dropped", "missed")
        return (
            self.sequence_id == other.sequence_id
            and all(
                getattr(self, a).shape == getattr(other, a).shape
                and np.array_equal(getattr(self, a), getattr(other, a), equal_nan=True)
                for a in arrays
            )
            and _same_diagnostics(self.diagnostics, other.diagnostics)
            and self.failure == other.failure
            and self.end == other.end
            and self.rule == other.rule
            and self.init_time == other.init_time
            and self.silent_divergence == other.silent_divergence
            and _settings(self.realtime) == _settings(other.realtime)
        )

    __hash__ = object.__hash__

    def __repr__(self) -> str:
        how = f"failed ({self.failure.reason} at {self.failure.time:.3f} s)" if self.failure else self.end
        if self.silent_divergence is not None:
            how += f", silently diverged at {self.silent_divergence.time:.3f} s"
        return f"EpisodeRecord({self.sequence_id!r}, frames={len(self)}, {how})"


def _settings(realtime: dict[str, Any] | None) -> dict[str, Any] | None:
    """Real-time settings without ``replay`` (a replay equals the run it replays)."""
    return None if realtime is None else {k: v for k, v in realtime.items() if k != "replay"}


def _same_diagnostics(a: list[dict[str, Any] | None], b: list[dict[str, Any] | None]) -> bool:
    """Equal diagnostics, a NaN equal to a NaN (an undefined number in both runs)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if x == y:
            continue
        if x is None or y is None or set(x) != set(y):
            return False
        for k, v in x.items():
            w = y[k]
            if not (v == w or (isinstance(v, float) and isinstance(w, float) and v != v and w != w)):
                return False
    return True
