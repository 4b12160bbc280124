"""The agent side of the environment: the estimator protocol and its data types.

An estimator ("agent") sees one observation per camera frame and answers with an
:class:`Estimate`: the body (IMU) pose ``T_W_B`` in its own world frame and a
:class:`Status`. The environment converts estimates to actions and back with
:meth:`Estimate.to_action` / :meth:`Estimate.from_action`.

Observation (a dict, the environment's observation space):
- ``cam0``, ``cam1``: uint8 (H, W) images of the stereo pair at time ``t``;
- ``imu``: float64 (n, 7) samples ``[t, wx, wy, wz, ax, ay, az]`` (rad/s, m/s^2, IMU
  frame) with ``t_prev < t_i <= t`` (n may be 0);
- ``t``: 0-d float64 array, the frame time (s).
Estimators must not mutate observations.

Diagnostics (optional, :meth:`Estimator.diagnostics`) use these keys where they apply:
``info_rank`` and ``info_dim`` (rank and size of the information / Hessian matrix),
``jacobian_cond`` (condition number of the measurement Jacobian), ``hessian_min_eig``
(smallest eigenvalue of the Hessian; negative means indefinite).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Protocol, TypedDict, runtime_checkable

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.errors import ActionError
from vio_gym.geometry import T_from_pq, is_rigid, pq_from_T
from vio_gym.trajectory import Trajectory


class Status(IntEnum):
    """Tracking status of an estimate."""

    OK = 0
    NOT_INITIALIZED = 1
    LOST = 2


class Observation(TypedDict):
    cam0: np.ndarray
    cam1: np.ndarray
    imu: np.ndarray
    t: np.ndarray


@dataclass(frozen=True, eq=False)
class Estimate:
    """An estimator's answer for one frame.

    Args:
        T_W_B: body (IMU) pose in the estimator's world frame, 4x4. Ignored (may be
            identity) unless ``status`` is OK.
        status: OK, NOT_INITIALIZED or LOST.
    """

    T_W_B: np.ndarray
    status: Status = Status.OK

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "status", Status(int(self.status)))
        except (TypeError, ValueError):
            raise ActionError(
                f"status must be 0 (OK), 1 (NOT_INITIALIZED) or 2 (LOST), got {self.status!r}",
                field="status",
            ) from None
        T = np.array(self.T_W_B, dtype=np.float64)
        if T.shape != (4, 4):
            raise ActionError(f"T_W_B must be 4x4, got shape {T.shape}", field="T_W_B")
        if self.status == Status.OK and not is_rigid(T, tol=1e-4):
            raise ActionError("T_W_B is not a finite rigid transform", field="T_W_B")
        T.setflags(write=False)
        object.__setattr__(self, "T_W_B", T)

    @classmethod
    def not_initialized(cls) -> Estimate:
        return cls(np.eye(4), Status.NOT_INITIALIZED)

    @classmethod
    def lost(cls) -> Estimate:
        return cls(np.eye(4), Status.LOST)

    def to_action(self) -> dict[str, Any]:
        """The environment action: ``{"pose": [x y z qx qy qz qw], "status": int}``."""
        p, q = pq_from_T(self.T_W_B) if self.status == Status.OK else (np.zeros(3), np.array([0, 0, 0, 1.0]))
        return {"pose": np.concatenate([p, q]).astype(np.float64), "status": int(self.status)}

    @classmethod
    def from_action(cls, action: Any) -> Estimate:
        """Parse an environment action; a malformed one raises ActionError."""
        if isinstance(action, Estimate):
            return action
        if not isinstance(action, dict) or "pose" not in action or "status" not in action:
            raise ActionError("action must be a dict with keys 'pose' and 'status'", field="action")
        try:
            status = Status(int(action["status"]))
        except (ValueError, TypeError):
            raise ActionError(
                f"status must be 0 (OK), 1 (NOT_INITIALIZED) or 2 (LOST), got {action['status']!r}",
                field="action.status",
            ) from None
        pose = np.asarray(action["pose"], dtype=np.float64)
        if pose.shape != (7,):
            raise ActionError(f"pose must have shape (7,), got {pose.shape}", field="action.pose")
        if status != Status.OK:
            return cls(np.eye(4), status)
        if not np.all(np.isfinite(pose)):
            raise ActionError("pose is not finite", field="action.pose")
        nq = np.linalg.norm(pose[3:])
        if not (0.5 < nq < 1.5):
            raise ActionError(f"quaternion norm {nq:.3g} is not close to 1", field="action.pose")
        return cls(T_from_pq(pose[:3], pose[3:]), status)


@runtime_checkable
class Estimator(Protocol):
    """What an estimator adapter implements.

    ``diagnostics()`` and ``final_trajectory()`` are optional: the harness calls them
    when present. ``final_trajectory()`` returns body poses ``T_W_B`` the estimator
    re-optimised after the run (ORB-SLAM3's saved trajectory), or None.
    """

    def reset(self, calibration: Calibration, seed: int | None = None) -> None: ...

    def step(self, observation: Observation) -> Estimate: ...

    def close(self) -> None: ...


def diagnostics_of(estimator: Any) -> dict[str, float] | None:
    """The estimator's per-step diagnostics, or None if it gives none."""
    fn = getattr(estimator, "diagnostics", None)
    return None if fn is None else fn()


def final_trajectory_of(estimator: Any) -> Trajectory | None:
    """The estimator's re-optimised trajectory, or None if it gives none."""
    fn = getattr(estimator, "final_trajectory", None)
    return None if fn is None else fn()
