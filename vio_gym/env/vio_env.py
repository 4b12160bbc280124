"""VioEnv: a sequence as a Gymnasium environment, one stereo frame per step."""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium
import numpy as np

from vio_gym.data.sequence import Sequence
from vio_gym.env.failure import Failure, FailureMonitor, FailureRule
from vio_gym.env.record import EpisodeRecord
from vio_gym.env.spaces import POSITION_BOUND, action_space, observation_space
from vio_gym.errors import ActionError, SequenceError, VioGymError
from vio_gym.estimator import Estimate, Status
from vio_gym.geometry import T_from_pq, inv_T, pq_from_T, rotation_angle
from vio_gym.trajectory import Trajectory

#: Reward rate (m/s) charged while no pair of valid estimates exists: the drift rate of
#: the paper's drift-penalised RMSE.
DEFAULT_PENALTY_RATE = 0.025


class VioEnv(gymnasium.Env):
    """A visual-inertial sequence as an environment; the agent is an odometry estimator.

    Each step hands the agent one stereo frame and the IMU samples since the previous
    frame; the agent answers with its estimate for that frame.

    Observation (``Dict``):
        ``cam0``, ``cam1``: uint8 (H, W) images at time ``t`` (fresh copies every step);
        ``imu``: float64 (n, 7) rows ``[t, wx, wy, wz, ax, ay, az]`` with
        ``t_prev < t_i <= t``; for the first frame ``t_prev = t - dt`` with ``dt`` the
        nominal frame interval, so every observation carries about one interval;
        ``t``: 0-d float64 frame time (s).

    ``reset()`` info: ``calibration`` (the :class:`~vio_gym.calibration.Calibration` the
    agent is to believe; belief wrappers replace it), ``sequence_id``, ``frame_index``.

    Action: ``Estimate.to_action()``, i.e. ``{"pose": float64[7] x y z qx qy qz qw,
    "status": int}`` — the body pose ``T_W_B`` of the frame last observed, in the agent's
    own world frame, and its status (OK, NOT_INITIALIZED, LOST). An optional key
    ``"diagnostics"`` (a dict) is stored in the episode record. A malformed action
    (wrong shape, non-finite pose, bad status) raises :class:`~vio_gym.errors.ActionError`.
    :func:`frame_dropped` (``{"frame_dropped": True}``) is the step of a frame the agent
    never saw (:class:`~vio_gym.wrappers.FrameDrop`): the environment moves on to the next
    frame and records nothing for this one -- no pose, no error, no reward, no status for
    the failure rule; its index is in the record's ``dropped``.

    Reward (alignment-free): with ``E_k`` the estimate and ``G_k = T_W_G(t_k) T_B_G^-1``
    the true body pose of frame k, the step error is the relative-pose error of the motion
    between the last two frames, ``D_k = (G_{k-1}^-1 G_k)^-1 (E_{k-1}^-1 E_k)``;
    ``reward = -||trans(D_k)||`` (m) when frames k-1 and k both have OK estimates and truth;
    ``reward = -penalty_rate * (t_k - t_{k-1})`` when either estimate is not OK (the
    drift charged by the paper's penalised RMSE); 0 for the first frame or without truth.
    Here k-1 is the frame answered before k: dropped frames in between are skipped over.
    The rotation part of ``D_k`` (degrees) is in the episode record (``error_rotation``).

    Termination: ``terminated`` when the run fails by the :class:`FailureRule`
    (``lost_timeout``, ``init_timeout``, ``divergence``); ``truncated`` when the data ends
    or after ``max_steps`` steps. The final ``info`` holds ``episode_record`` (an
    :class:`EpisodeRecord`) and ``failure`` (dict or None).

    Args:
        sequence: a :class:`~vio_gym.data.Sequence`, or an id for
            :func:`vio_gym.data.open_sequence` (``"synthetic/tunnel"``, ``"bag:PATH"``).
        sequence_options: keyword options for ``open_sequence`` (e.g. ``duration``).
        lost_timeout, init_timeout, divergence, silent_divergence,
        silent_divergence_min_error, silent_divergence_fails, hold_frames, hold_motion: the
            failure rule (see :class:`~vio_gym.env.failure.FailureRule` for defaults and
            meaning; a silent divergence -- an OK estimate whose error passes a fraction of
            the distance travelled -- is always recorded and, by default, ends the track:
            the run fails there; only a track that holds initialises the run).
        max_steps: truncate after this many steps (None: the whole sequence).
        render_mode: None or ``"rgb_array"`` (stereo pair beside a top-down view of the
            estimated and true paths).
        penalty_rate: m/s charged per step while not tracking.

    Example:
        >>> import gymnasium, vio_gym
        >>> env = gymnasium.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": 1.0})
        >>> obs, info = env.reset(seed=0)
        >>> sorted(obs), info["sequence_id"]
        (['cam0', 'cam1', 'imu', 't'], 'synthetic/tunnel')
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        sequence: Sequence | str,
        *,
        sequence_options: dict[str, Any] | None = None,
        lost_timeout: float = FailureRule.lost_timeout,
        init_timeout: float = FailureRule.init_timeout,
        divergence: float = FailureRule.divergence,
        silent_divergence: float = FailureRule.silent_divergence,
        silent_divergence_min_error: float = FailureRule.silent_divergence_min_error,
        silent_divergence_fails: bool = FailureRule.silent_divergence_fails,
        hold_frames: float = FailureRule.hold_frames,
        hold_motion: float = FailureRule.hold_motion,
        max_steps: int | None = None,
        render_mode: str | None = None,
        penalty_rate: float = DEFAULT_PENALTY_RATE,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise VioGymError(
                f"unknown render_mode {render_mode!r}; expected None or 'rgb_array'",
                field="render_mode",
            )
        if max_steps is not None and (int(max_steps) != max_steps or max_steps < 1):
            raise VioGymError(f"must be a positive integer, got {max_steps!r}", field="max_steps")
        self.rule = FailureRule(lost_timeout, init_timeout, divergence, silent_divergence,
                                silent_divergence_min_error, silent_divergence_fails, hold_frames,
                                hold_motion)
        self.max_steps = None if max_steps is None else int(max_steps)
        self.render_mode = render_mode
        self.penalty_rate = float(penalty_rate)
        if isinstance(sequence, Sequence):
            if sequence_options:
                raise VioGymError(
                    "sequence_options only apply to a sequence given by id", field="sequence_options"
                )
            self._owns_sequence = False
            self._sequence = sequence
        elif isinstance(sequence, str):
            from vio_gym.data import open_sequence

            self._owns_sequence = True
            self._sequence = open_sequence(sequence, **dict(sequence_options or {}))
        else:
            raise VioGymError(
                f"expected a Sequence or a sequence id, got {type(sequence).__name__}", field="sequence"
            )
        seq = self._sequence
        self._times = np.array(seq.frame_times, dtype=np.float64).reshape(-1)
        if self._times.size == 0:
            raise SequenceError(f"sequence {seq.id!r} has no frames", field="frame_times")
        self._n = int(self._times.size)
        self._times_list: list[float] = self._times.tolist()  # fast scalar access per step
        dts = np.diff(self._times)
        self._dt = float(np.median(dts)) if dts.size else 0.05
        self._calibration = seq.calibration
        # IMU rows of frame k are imu[bounds[k]:bounds[k+1]], i.e. t in (t_{k-1}, t_k], with
        # t_{-1} = t_0 - dt: the same rows as seq.imu_between, found once for all frames
        self._imu = np.asarray(seq.imu, dtype=np.float64).reshape(-1, 7)
        edges = np.concatenate([[self._times[0] - self._dt], self._times])
        self._imu_bounds: list[int] = np.searchsorted(self._imu[:, 0], edges, side="right").tolist()
        self._truth = _TruthAtFrames(seq.ground_truth, self._calibration.T_B_G, self._times)
        # an assumed T_B_G leaves the truth's orientation unknown: the silent-divergence test
        # compares motions in the body frame, so a rotated truth frame would fake a divergence
        self._silent_test = not (getattr(self._calibration, "T_B_G_assumed", False) and any(self._truth.has_list))
        if not self._silent_test:
            from vio_gym.errors import warn_data

            warn_data(f"assumed identity for {seq.id}, so the silent-divergence test, which compares "
                      "motions in the ground truth's frame, is skipped; give T_B_G to run it", field="T_B_G")
        self.observation_space = observation_space(self._calibration, self._times[0], self._times[-1])
        self.action_space = action_space()
        fps = 1.0 / self._dt if self._dt > 0 else 20.0
        self.metadata = {**type(self).metadata, "render_fps": round(fps)}
        self._renderer = None
        self._done = True
        self._k = 0
        self._begin_episode()

    # -- public -------------------------------------------------------------------
    @property
    def sequence(self) -> Sequence:
        """The sequence being played (for wrappers needing truth)."""
        return self._sequence

    @property
    def frame_times(self) -> np.ndarray:
        """(N,) frame times (a copy)."""
        return self._times.copy()

    @property
    def frame_index(self) -> int:
        """Index of the frame last observed."""
        return self._k

    @property
    def record(self) -> EpisodeRecord:
        """The episode record so far (final once the episode has ended)."""
        return self._make_record()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start at the first frame. ``options`` takes no keys yet (``{}`` or None)."""
        super().reset(seed=seed)
        if options:
            raise VioGymError(f"unknown reset option(s) {sorted(options)}", field="options")
        self._begin_episode()
        self._done = False
        obs = self._observation(0)
        info = {
            # frozen, with read-only arrays: safe to hand out; belief wrappers replace it
            "calibration": self._calibration,
            "sequence_id": self._sequence.id,
            "frame_index": 0,
        }
        self._returned_at = time.perf_counter()
        return obs, info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        answered = time.perf_counter()
        if self._done:
            raise VioGymError("the episode has ended; call reset() first", field="step")
        if type(action) is dict and action.get(DROPPED) is True:
            return self._drop()
        status, pose, T = _parse_action(action)
        diagnostics = action.get("diagnostics") if isinstance(action, dict) else None
        k = self._k
        times = self._times_list
        t = times[k]
        valid = status == Status.OK
        err_t = math.nan
        err_R = None
        truth = self._truth
        has = truth.has_list
        prev = self._prev_T
        j = self._last_k  # the frame answered before this one (dropped frames skipped)
        if j < 0:
            reward = 0.0
        elif valid and prev is not None:
            if has[k] and has[j]:
                # D = (G_j^-1 G_k)^-1 (E_j^-1 E_k), written out for 4x4 rigid poses
                R0t = prev[:3, :3].T
                dR = R0t @ T[:3, :3]
                dp = R0t @ (T[:3, 3] - prev[:3, 3])
                Rgt, tgt = truth.delta(j, k)
                e = Rgt @ (dp - tgt)
                err_t = math.sqrt(float(e @ e))
                err_R = Rgt @ dR
                reward = -err_t
            else:
                reward = 0.0
        else:
            reward = -self.penalty_rate * (t - times[j])
        failure = self._monitor.update(
            t, k, valid, None if T is None else T[:3, 3], truth.path_list[k] if has[k] else None,
            T, truth.G[k] if has[k] and self._silent_test else None,
        )
        self._rows.append((
            k, t, int(status), _NAN7 if pose is None else pose, err_t, err_R, reward,
            answered - self._returned_at, None if diagnostics is None else dict(diagnostics),
            self._view_position(k, valid, T),
        ))
        self._prev_T = T if valid else None
        self._last_k = k
        self._steps += 1
        info: dict[str, Any] = {
            "frame_index": k,
            "t": t,
            "status": int(status),
            "error_translation": None if math.isnan(err_t) else err_t,
        }
        return self._advance(k, t, failure, float(reward), info)

    def _drop(self) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Step past frame k unanswered: nothing is recorded for it but its index."""
        k = self._k
        self._dropped.append(k)
        self._steps += 1
        info: dict[str, Any] = {"frame_index": k, "t": self._times_list[k], "status": None,
                                "error_translation": None, "dropped": True}
        return self._advance(k, self._times_list[k], None, 0.0, info)

    def _advance(
        self, k: int, t: float, failure: Failure | None, reward: float, info: dict[str, Any]
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """End the episode (failure, data end, ``max_steps``) or move to frame k + 1."""
        terminated = truncated = False
        if failure is None and (k == self._n - 1 or (self.max_steps and self._steps >= self.max_steps)):
            failure = self._monitor.at_end(t, k)
            if failure is None:
                truncated = True
                self._end = "data_end" if k == self._n - 1 else "max_steps"
        if failure is not None:
            terminated = True
            self._failure = failure
            self._end = "failure"
        if terminated or truncated:
            self._done = True
            obs = self._observation(k, terminal=True)
            info["episode_record"] = self._make_record()
            info["failure"] = None if self._failure is None else self._failure.to_dict()
        else:
            self._k = k + 1
            obs = self._observation(k + 1)
            info["frame_index"] = k + 1
        self._returned_at = time.perf_counter()
        return obs, reward, terminated, truncated, info

    @property
    def ended(self) -> bool:
        """True once the episode has terminated, been truncated or been failed."""
        return self._done

    def fail(self, reason: str = "estimator_error", detail: str = "") -> EpisodeRecord:
        """Fail the episode at the frame last observed (the agent gave no answer for it).

        The episode runner calls this when the estimator raises: the frame is recorded as
        LOST and the episode ends. On an episode that already ended without failure
        (an estimator raising afterwards, in ``final_trajectory``), the failure is set at
        its last frame. Returns the final record.
        """
        k = self._k
        t = float(self._times[k])
        if not self._done:
            self._rows.append((
                k, t, int(Status.LOST), _NAN7, math.nan, None, 0.0,
                time.perf_counter() - self._returned_at, None, _NO_VIEW,
            ))
            self._steps += 1
            self._failure = Failure(t, reason, k, detail)
        elif self._failure is None:
            if self._rows:
                k, t = self._rows[-1][0], self._rows[-1][1]
            self._failure = Failure(t, reason, k, detail)
        self._end = "failure"
        self._done = True
        return self._make_record()

    def finish(self, end: str = "truncated") -> EpisodeRecord:
        """End an open episode from outside (a wrapper truncated it): applies the
        end-of-data part of the failure rule (never initialised = failed)."""
        if not self._done:
            k = self._rows[-1][0] if self._rows else 0
            failure = self._monitor.at_end(float(self._times[k]), k)
            self._failure = failure
            self._end = "failure" if failure is not None else end
            self._done = True
        return self._make_record()

    def render(self) -> np.ndarray | None:
        """The frame last observed beside the top-down paths (see :meth:`render_frame`).

        Perturbation wrappers draw the observation *they* returned instead (what the agent
        saw), with their occluders outlined."""
        return self.render_frame()

    def render_frame(
        self,
        cam0: np.ndarray | None = None,
        cam1: np.ndarray | None = None,
        outlines: tuple | list = (),
    ) -> np.ndarray | None:
        """An ``rgb_array`` frame: ``(H, W0 + W1 + H, 3)`` uint8.

        Args:
            cam0, cam1: the images to show for the frame last observed (default: the
                sequence's, which is what the agent sees without perturbations).
            outlines: :class:`~vio_gym.env.render.Outline` s to draw on them.

        The top-down panel holds the true and estimated paths and a timeline of the
        frames (answered, dropped, to come); see :mod:`vio_gym.env.render`.
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from vio_gym.env.render import DROPPED as DROPPED_CODE
        from vio_gym.env.render import FUTURE, TopDownRenderer

        if self._renderer is None:
            self._renderer = TopDownRenderer(self._truth.xy())
        if cam0 is None or cam1 is None:
            cam0, cam1 = self._sequence.images(self._k)
        status = self._rows[-1][2] if self._rows else int(Status.NOT_INITIALIZED)
        view = np.array([r[9] for r in self._rows], dtype=np.float64).reshape(-1, 2)
        timeline = np.full(self._n, FUTURE, dtype=np.int64)
        if self._rows:
            timeline[[r[0] for r in self._rows]] = [r[2] for r in self._rows]
        if self._dropped:
            timeline[self._dropped] = DROPPED_CODE
        return self._renderer.draw(
            cam0, cam1, view, self._k, float(self._times[self._k]),
            Status(status), self._failure, outlines=outlines, timeline=timeline,
        )

    def close(self) -> None:
        if getattr(self, "_owns_sequence", False) and self._sequence is not None:
            self._sequence.close()
            self._owns_sequence = False
        super().close()

    # -- internals ------------------------------------------------------------------
    def _begin_episode(self) -> None:
        self._k = 0
        self._steps = 0
        self._prev_T: np.ndarray | None = None
        self._last_k = -1  # the frame last answered (-1: none yet)
        self._dropped: list[int] = []  # frames stepped past unanswered
        self._monitor = FailureMonitor(self.rule, float(self._times[0]))
        self._failure: Failure | None = None
        self._end = "open"
        # one tuple per answered frame: (index, t, status, pose7, error_translation,
        # rotation of D_k or None (angles computed at the end), reward, agent_time,
        # diagnostics, display position xy)
        self._rows: list[tuple] = []
        self._anchor: np.ndarray | None = None
        self._returned_at = time.perf_counter()

    def _observation(self, k: int, terminal: bool = False) -> dict[str, np.ndarray]:
        """Fresh arrays for frame k: IMU rows in (t_{k-1}, t_k] (none for the terminal one)."""
        cam0, cam1 = self._sequence.images(k)
        i0, i1 = self._imu_bounds[k], self._imu_bounds[k + 1]
        imu = self._imu[i0:i1].copy() if not terminal else np.zeros((0, 7))
        return {
            "cam0": np.array(cam0, dtype=np.uint8, copy=True),
            "cam1": np.array(cam1, dtype=np.uint8, copy=True),
            "imu": imu,
            "t": np.array(self._times_list[k]),
        }

    def _view_position(self, k: int, valid: bool, T: np.ndarray | None) -> tuple[float, float]:
        """Top-down display position: each tracking segment anchored to the truth at its start."""
        if not valid:
            self._anchor = None
            return _NO_VIEW
        if not self._truth.has_list[k]:
            return _NO_VIEW
        if self._anchor is None:
            self._anchor = self._truth.G[k] @ inv_T(T)
        p = self._anchor[:3, :3] @ T[:3, 3] + self._anchor[:3, 3]
        return (float(p[0]), float(p[1]))

    def _make_record(self) -> EpisodeRecord:
        rows = self._rows
        n = len(rows)
        cols = list(zip(*rows)) if rows else [()] * 10
        return EpisodeRecord(
            sequence_id=self._sequence.id,
            frame_index=np.array(cols[0], dtype=np.int64),
            t=np.array(cols[1], dtype=np.float64),
            status=np.array(cols[2], dtype=np.int64),
            pose=np.array(cols[3], dtype=np.float64).reshape(n, 7),
            error_translation=np.array(cols[4], dtype=np.float64),
            error_rotation=_angles_deg(list(cols[5])),
            reward=np.array(cols[6], dtype=np.float64),
            agent_time=np.array(cols[7], dtype=np.float64),
            diagnostics=list(cols[8]),
            failure=self._failure,
            end=self._end,
            rule=self.rule,
            init_time=self._monitor.init_time,
            dropped=np.array(self._dropped, dtype=np.int64),
            silent_divergence=self._monitor.silent,
        )


#: The action key of a frame the agent never saw (see :func:`frame_dropped`).
DROPPED = "frame_dropped"


def frame_dropped() -> dict[str, bool]:
    """The action that steps past a frame the agent never saw: nothing is recorded for it.

    :class:`~vio_gym.wrappers.FrameDrop` sends it down the stack, so every wrapper inside
    still sees (and perturbs) the dropped frame's data, and the environment keeps no
    answer for it: a perfect estimator scores zero error at any drop rate.
    """
    return {DROPPED: True}


_NAN7 = np.full(7, np.nan)
_NAN7.setflags(write=False)
_NO_VIEW = (math.nan, math.nan)
_STATUSES = tuple(Status)
_N_STATUS = len(_STATUSES)


def _parse_action(action: Any) -> tuple[Status, np.ndarray | None, np.ndarray | None]:
    """(status, pose7 with unit quaternion or None, T_W_B or None); ActionError if malformed.

    Well-formed dict actions take a fast path; anything else goes through
    :meth:`Estimate.from_action`, which raises the precise error.
    """
    if type(action) is dict and "pose" in action and "status" in action:
        pose = action["pose"]
        if type(pose) is not np.ndarray or pose.dtype != np.float64:
            try:
                pose = np.asarray(pose, dtype=np.float64)
            except (TypeError, ValueError):
                pose = None
        try:
            code = int(action["status"])
        except (TypeError, ValueError):
            code = -1
        if pose is not None and pose.shape == (7,) and 0 <= code < _N_STATUS:
            if code:
                return _STATUSES[code], None, None
            q = pose[3:]
            qn = math.sqrt(float(q @ q))
            if 0.5 < qn < 1.5 and bool(np.all(np.abs(pose[:3]) <= POSITION_BOUND)):
                pose7 = pose.copy()
                pose7[3:] /= qn
                return Status.OK, pose7, T_from_pq(pose7[:3], pose7[3:])
    est = Estimate.from_action(action)
    if est.status != Status.OK:
        return est.status, None, None
    T = est.T_W_B
    if np.any(np.abs(T[:3, 3]) > POSITION_BOUND):
        raise ActionError(f"pose position {T[:3, 3]} is beyond {POSITION_BOUND:g} m", field="action.pose")
    p, q = pq_from_T(T)
    return est.status, np.concatenate([p, q]), T


def _angles_deg(rotations: list[np.ndarray | None]) -> np.ndarray:
    out = np.full(len(rotations), np.nan)
    idx = [i for i, R in enumerate(rotations) if R is not None]
    if idx:
        out[idx] = np.degrees(rotation_angle(np.stack([rotations[i] for i in idx])))
    return out


class _TruthAtFrames:
    """Ground-truth body poses ``G_k = T_W_G(t_k) T_B_G^-1`` at the frame times."""

    def __init__(self, gt: Trajectory, T_B_G: np.ndarray, times: np.ndarray) -> None:
        n = times.size
        self.has = np.zeros(n, dtype=bool)
        self.G = np.full((n, 4, 4), np.nan)
        self.path = np.full(n, np.nan)
        self.delta_Rt = np.full((n, 3, 3), np.nan)  # R^T of G_{k-1}^-1 G_k
        self.delta_t = np.full((n, 3), np.nan)  # translation of G_{k-1}^-1 G_k
        if len(gt) >= 2:
            self.has = (times >= gt.t[0]) & (times <= gt.t[-1])
            if np.any(self.has):
                G = gt.interpolate(times[self.has]).T @ inv_T(T_B_G)
                self.G[self.has] = G
                steps = np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)
                self.path[self.has] = np.concatenate([[0.0], np.cumsum(steps)])
                both = self.has[1:] & self.has[:-1]
                idx = np.flatnonzero(both) + 1
                delta = inv_T(self.G[idx - 1]) @ self.G[idx]
                self.delta_Rt[idx] = np.swapaxes(delta[:, :3, :3], 1, 2)
                self.delta_t[idx] = delta[:, :3, 3]
        for a in (self.has, self.G, self.path, self.delta_Rt, self.delta_t):
            a.setflags(write=False)
        self.has_list: list[bool] = self.has.tolist()
        self.path_list: list[float] = self.path.tolist()

    def delta(self, j: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(R^T, t)`` of the true motion ``G_j^-1 G_k`` (both frames with truth)."""
        if j == k - 1:
            return self.delta_Rt[k], self.delta_t[k]
        Rj = self.G[j, :3, :3]
        R = Rj.T @ self.G[k, :3, :3]
        return R.T, Rj.T @ (self.G[k, :3, 3] - self.G[j, :3, 3])

    def xy(self) -> np.ndarray:
        return self.G[self.has][:, :2, 3]
