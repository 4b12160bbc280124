"""Playing one episode: an estimator (agent) through a VioEnv, scored online and final.

``run_episode`` drives the loop ``obs -> estimator.step(obs) -> env.step(action)`` and
never lets an estimator's exception escape: a crash is a failed episode with the
exception recorded. Scoring uses :mod:`vio_gym.metrics` (the one ATE of the project).
"""

from __future__ import annotations

import errno
import math
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np

from vio_gym.env.failure import Failure
from vio_gym.env.record import EpisodeRecord
from vio_gym.errors import ActionError, SequenceError, TrajectoryError, VioGymError
from vio_gym.estimator import Estimate, diagnostics_of, final_trajectory_of
from vio_gym.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class EpisodeResult:
    """The outcome of one episode.

    Attributes:
        sequence: ``Sequence.describe()`` of the sequence played.
        estimator: the estimator's class name.
        seed: the seed given to ``env.reset`` and ``estimator.reset``.
        record: the environment's :class:`~vio_gym.env.EpisodeRecord` (statuses, online
            poses, per-frame agent time — here the time spent in ``estimator.step`` —,
            diagnostics, failure).
        online: the online trajectory (OK estimates, body poses ``T_W_B``).
        final: the estimator's re-optimised trajectory, or None if it gives none.
        exception: the formatted traceback if the estimator raised, else None.
        metrics: ``ate_rmse`` (online, SE(3)-aligned, m), ``ate_rot_rmse`` (deg),
            ``ate_pct_path`` (``ate_rmse`` as a percentage of ``path_length``, the true
            path length (m) the ATE was measured over), ``coverage``, ``penalised_rmse``
            (m), ``final_ate_rmse`` and ``final_ate_pct_path`` (the final trajectory's
            ATE, or the online one when there is none), ``failed``, ``failure_time``,
            ``failure_reason``, ``silent_divergence`` (True if an OK estimate's error
            passed the failure rule's fraction of the distance travelled) and
            ``silent_divergence_time`` (s, or None), ``diverged`` (a declared or silent
            divergence), ``track_held`` (a track held: see ``FailureRule.hold_frames``;
            a failed run whose track never held has coverage 0 and is penalised from the
            mission start), the final trajectory's span (``final_span_start`` /
            ``final_span_end`` (s), ``final_poses``, ``final_pose_fraction`` of the
            frames from the first valid online pose to the mission end, and
            ``final_span_coverage`` of that true path, ``final_partial`` when that is
            below 0.9, ``final_penalised_rmse``: its ATE with the uncovered parts of that
            stretch charged at the drift rate), ``frames`` (answered),
            ``frames_ok``, ``frames_dropped``, ``mission_start``, ``mission_end``,
            ``agent_time_mean``/``_max``/``_total`` (s), ``realtime_factor``
            (mission duration / agent time), ``cost_mean``/``_max``/``_total`` (CPU s of
            the steps, see :mod:`vio_gym.run.realtime`), under a real-time playback
            ``cpu_scale``, ``realtime_policy``, ``frames_missed`` (frames skipped while
            busy), ``missed_fraction`` (of the frames that arrived) and
            ``latency_mean``/``_max`` (s), and how the ground truth was paired:
            ``gt_association`` (``nearest`` or ``interpolate``), ``gt_interpolated``,
            ``gt_max_gap`` / ``gt_max_diff`` (s, the bound used).
        notes: why a metric is NaN (no pose tracked, degenerate alignment, ...).
        wall_time: seconds the whole episode took.
        events: one dict per scheduled event of the wrapper stack (the
            :class:`~vio_gym.wrappers.schedule.Event`'s fields and its metrics, see
            :mod:`vio_gym.metrics.events`); empty without a schedule.
    """

    sequence: dict[str, Any]
    estimator: str
    seed: int | None
    record: EpisodeRecord
    online: Trajectory
    final: Trajectory | None
    exception: str | None
    metrics: dict[str, Any]
    notes: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    diagnostics_summary: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)  # issue 29: event metrics

    @property
    def failed(self) -> bool:
        return self.record.failed

    @property
    def failure(self) -> Failure | None:
        return self.record.failure

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form (trajectories as TUM rows ``t x y z qx qy qz qw``)."""
        from vio_gym.geometry import pq_from_T

        def rows(tr: Trajectory | None):
            if tr is None:
                return None
            if not len(tr):
                return []
            p, q = pq_from_T(tr.T)
            return np.column_stack([tr.t, p, q]).tolist()

        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            return v

        return {
            "sequence": self.sequence,
            "estimator": self.estimator,
            "seed": self.seed,
            "metrics": {k: clean(v) for k, v in self.metrics.items()},
            "notes": list(self.notes),
            "exception": self.exception,
            "wall_time": self.wall_time,
            "diagnostics_summary": self.diagnostics_summary,
            "events": [dict(e) for e in self.events],
            "record": self.record.to_dict(),
            "online": rows(self.online),
            "final": rows(self.final),
        }

    def __repr__(self) -> str:
        m = self.metrics
        how = f"failed: {self.failure.reason} at {self.failure.time:.2f} s" if self.failed else "ok"
        return (
            f"EpisodeResult({self.sequence.get('id')!r}, {self.estimator}, {how}, "
            f"ate_rmse={m.get('ate_rmse', math.nan):.4g} m, coverage={m.get('coverage', math.nan):.3f})"
        )


#: Fewest frames (in the played mission) and ground-truth poses a run can be judged on:
#: the failure rule, the ATE and the coverage all need a motion, so two of each.
MIN_FRAMES = 2
MIN_TRUTH_POSES = 2


def too_short_to_judge(env: gymnasium.Env) -> str | None:
    """Why ``env``'s episode is too short to judge (None if it is not): fewer than
    :data:`MIN_FRAMES` frames in the mission or :data:`MIN_TRUTH_POSES` ground-truth poses.
    Such a run is invalid input, not an estimator's failure."""
    base = env.unwrapped
    seq = getattr(base, "sequence", None)
    times = getattr(base, "frame_times", None)
    if seq is None or times is None:
        return None
    frames = len(times)
    limits = [x for x in (getattr(base, "max_steps", None), _wrapper_steps(env)) if x is not None]
    if limits:
        frames = min(frames, *limits)
    gt = getattr(seq, "ground_truth", None)
    poses = None if gt is None else len(gt.t)
    if frames >= MIN_FRAMES and (poses is None or poses >= MIN_TRUTH_POSES):
        return None
    span = float(times[min(frames, len(times)) - 1] - times[0]) if frames else 0.0
    what = f"{frames} frame{'s' if frames != 1 else ''} over {span:g} s"
    if poses is not None:
        what += f" and {poses} ground-truth pose{'s' if poses != 1 else ''}"
    return (f"sequence {getattr(seq, 'id', '?')} has {what}: too short to judge (a run needs at least "
            f"{MIN_FRAMES} frames and {MIN_TRUTH_POSES} ground-truth poses)")


def disk_full(exc: BaseException) -> bool:
    """True for an ``OSError`` of a full disk or quota (ENOSPC, EDQUOT), itself or as the
    cause of ``exc``: wherever it is raised, the machine's fault, never an estimator's."""
    for e in (exc, exc.__cause__):
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
    return False


def run_episode(
    env: gymnasium.Env,
    estimator: Any,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    ate_options: dict[str, Any] | None = None,
    ground_truth: Any = None,
    realtime: Any = None,
) -> EpisodeResult:
    """Play one episode of ``env`` with ``estimator`` and score it.

    The estimator follows :class:`vio_gym.estimator.Estimator`. If it defines
    ``bind_ground_truth(ground_truth, calibration)`` (test instruments such as the
    ground-truth replay), it is called first with the sequence's truth. ``reset`` receives
    the calibration from the environment's reset info (what belief wrappers hand out) and
    ``seed``. An exception from ``reset``, ``step``, ``diagnostics`` or
    ``final_trajectory`` ends the episode as failed (reason ``estimator_error``) with the
    traceback in :attr:`EpisodeResult.exception`; ``close`` is always called.

    Args:
        env: a :class:`~vio_gym.env.VioEnv`, possibly wrapped.
        estimator: the agent.
        seed: seeds ``env.reset`` and ``estimator.reset``.
        options: ``env.reset`` options.
        ate_options: extra keyword options for :func:`vio_gym.metrics.ate` (they win
            over the ``ground_truth`` choice).
        ground_truth: how ATE, coverage and the drift penalty pair the ground truth:
            a :class:`~vio_gym.metrics.GroundTruthAssociation`, a mode (``auto``,
            ``nearest``, ``interpolate``) or a mapping of its fields; None is ``auto``:
            nearest stamp where the ground truth has a sample at every frame, else
            interpolated (never across a gap longer than ``max_gap``).
        realtime: play at the sensor clock (:class:`~vio_gym.run.realtime.RealTime`, a
            ``cpu_scale``, or a mapping ``{cpu_scale:, policy:}``): frames that arrive
            while the estimator is busy with an earlier one are missed; None waits for
            the estimator. Each step's CPU cost is recorded either way
            (``record.cost``); :meth:`RealTime.replay` of a record replays its costs.

    An estimator that cannot answer frame by frame (an external process that reads a whole
    recording) defines ``play(env, seed=, options=) -> EpisodeResult``; it is called
    instead, so sweeps, searches and the command line run such systems too.

    Raises:
        SequenceError: the episode is too short to judge (:func:`too_short_to_judge`):
            invalid input, not the estimator's failure.
        OSError: a full disk (:func:`disk_full`), even inside the estimator's calls;
            and whatever the environment raises (its data, its perturbations).
    """
    short = too_short_to_judge(env)
    if short is not None:
        raise SequenceError(short, field="duration")
    from vio_gym.env.vio_env import frame_dropped
    from vio_gym.run.realtime import RealTime, cpu_clock, merge_imu

    rt = RealTime.from_any(realtime)
    play = getattr(estimator, "play", None)
    if callable(play):
        if rt is not None:
            raise VioGymError(f"{type(estimator).__name__} plays a whole recording at once, so it cannot be "
                              "played in real time", field="realtime")
        from vio_gym.metrics.events import with_events

        return with_events(env, play(env, seed=seed, options=options))
    base = env.unwrapped
    seq = base.sequence
    started = time.perf_counter()
    exception: str | None = None
    agent_time: list[float] = []
    costs: list[float] = []  # CPU s of each answered frame (replayed ones under a replay)
    player = None if rt is None else rt.player(base.frame_times)
    final: Trajectory | None = None
    info: dict[str, Any] = {}

    def crashed(where: str, exc: BaseException) -> None:
        nonlocal exception
        if disk_full(exc):
            raise exc  # the machine's disk, not the estimator: the harness's error
        exception = traceback.format_exc(limit=20)
        base.fail("estimator_error", f"{where}: {type(exc).__name__}: {exc}")

    obs, reset_info = env.reset(seed=seed, options=options)
    try:
        try:
            bind = getattr(estimator, "bind_ground_truth", None)
            if bind is not None:
                bind(seq.ground_truth, seq.calibration)
            estimator.reset(reset_info["calibration"], seed)
        except Exception as exc:
            agent_time.append(0.0)
            costs.append(0.0)
            crashed("reset", exc)
        else:
            while True:
                t0 = time.perf_counter()
                c0 = cpu_clock(estimator)
                try:
                    est = estimator.step(obs)
                    diag = diagnostics_of(estimator)
                except Exception as exc:
                    agent_time.append(time.perf_counter() - t0)
                    costs.append(cpu_clock(estimator) - c0)
                    crashed("step", exc)
                    break
                # agent time: the estimator's step and diagnostics, not the conversion below
                agent_time.append(time.perf_counter() - t0)
                cost = cpu_clock(estimator) - c0
                if player is not None:
                    cost = player.cost(cost)
                    player.answered(base.frame_index, cost)
                costs.append(cost)
                try:
                    if not isinstance(est, Estimate):
                        est = Estimate.from_action(est)
                    action = est.to_action()
                except Exception as exc:  # an invalid estimate is the estimator's failure
                    crashed("step", exc)
                    break
                if diag is not None:
                    action["diagnostics"] = diag
                try:
                    obs, _, terminated, truncated, info = env.step(action)
                except ActionError as exc:  # the environment refused the estimator's action
                    crashed("step", exc)  # (a pose diverged beyond the bound): its failure
                    break
                if terminated or truncated:
                    break
                if player is not None:  # frames that arrive while the estimator is busy
                    skipped = []
                    while player.misses(base.frame_index):
                        skipped.append(obs)
                        obs, _, terminated, truncated, info = env.step(frame_dropped())
                        if terminated or truncated:
                            break
                    if terminated or truncated:
                        break
                    obs = merge_imu(skipped, obs)
            if exception is None:
                try:
                    final = final_trajectory_of(estimator)
                except Exception as exc:
                    if disk_full(exc):
                        raise
                    exception = traceback.format_exc(limit=20)
                    final = None
                    base.fail("estimator_error", f"final_trajectory: {type(exc).__name__}: {exc}")
    finally:
        try:
            estimator.close()
        except Exception:
            if exception is None:
                exception = traceback.format_exc(limit=20)

    if not base.ended:
        # a wrapper (e.g. gymnasium's TimeLimit) truncated the episode
        base.finish("truncated")
    record = base.record
    if len(agent_time) == len(record):
        record = record.with_agent_time(np.array(agent_time))
    if len(costs) == len(record):
        record = record.replace(cost=np.array(costs))
    if player is not None:
        lat = player.latency + [math.nan] * (len(record) - len(player.latency))
        record = record.replace(latency=np.array(lat[: len(record)]), missed=np.array(player.missed, dtype=np.int64),
                                realtime=rt.to_dict())
    metrics, notes, summary = score(base, record, final, ate_options=ate_options, max_steps=_wrapper_steps(env),
                                    ground_truth=ground_truth)
    if player is not None and player.measured:
        notes.append(f"realtime: the replay held {len(rt.costs)} costs; {player.measured} later frames "
                     "were measured")
    why = getattr(estimator, "final_note", None)  # an estimator may say why it has no final trajectory
    if final is None and exception is None and isinstance(why, str) and why:
        notes.append(f"final: no trajectory ({why})")
    return EpisodeResult(
        sequence=seq.describe(),
        estimator=type(estimator).__name__,
        seed=seed,
        record=record,
        online=record.online_trajectory(),
        final=final,
        exception=exception,
        metrics=metrics,
        notes=notes,
        wall_time=time.perf_counter() - started,
        diagnostics_summary=summary,
        events=_scored_events(env, record),
    )


def _scored_events(env: gymnasium.Env, record: EpisodeRecord) -> list[dict[str, Any]]:
    """The metrics of the stack's scheduled events (:func:`vio_gym.metrics.events.episode_events`)."""
    from vio_gym.metrics.events import episode_events

    return episode_events(env, record)


_NO_SPAN = {"final_span_start": None, "final_span_end": None, "final_poses": 0,
            "final_pose_fraction": 0.0, "final_span_coverage": 0.0, "final_partial": None,
            "final_penalised_rmse": math.nan}


def _final_span(gt: Trajectory, tr: Trajectory, t_start: float, t_end: float, mission: np.ndarray,
                kw: dict[str, Any], rmse: float, notes: list[str]) -> dict[str, Any]:
    """The final trajectory's span and penalised ATE (:func:`vio_gym.metrics.failure.trajectory_span`)."""
    from vio_gym.metrics.failure import trajectory_span

    if not len(tr) or not math.isfinite(rmse):
        return dict(_NO_SPAN)
    try:
        sp = trajectory_span(gt, tr, t_start=t_start, t_end=t_end, times=mission, **kw)
    except TrajectoryError as exc:
        notes.append(f"final span: {exc}")
        return dict(_NO_SPAN)
    if sp.partial:
        notes.append(f"final ATE {rmse:.4g} m covers {sp.poses} poses, {sp.t_first:.2f}"
                     f"-{sp.t_last:.2f} s, {100 * sp.coverage:.0f} % of the path tracked from "
                     f"{t_start:.2f} s (penalised for the rest: {sp.penalised_rmse:.4g} m)")
    return {"final_span_start": sp.t_first, "final_span_end": sp.t_last, "final_poses": sp.poses,
            "final_pose_fraction": sp.pose_fraction, "final_span_coverage": sp.coverage,
            "final_partial": sp.partial, "final_penalised_rmse": sp.penalised_rmse}


def _wrapper_steps(env: gymnasium.Env) -> int | None:
    spec = getattr(env, "spec", None)
    return None if spec is None else spec.max_episode_steps


def score(
    base: Any,
    record: EpisodeRecord,
    final: Trajectory | None,
    *,
    ate_options: dict[str, Any] | None = None,
    max_steps: int | None = None,
    ground_truth: Any = None,
) -> tuple[dict[str, Any], list[str], dict[str, Any] | None]:
    """Metrics of an episode record (see :class:`EpisodeResult`); (metrics, notes, diag summary)."""
    from vio_gym.metrics import (
        GroundTruthAssociation,
        ate,
        coverage_ratio,
        path_percent,
        penalised_rmse,
        summarize_diagnostics,
    )

    seq = base.sequence
    times = base.frame_times
    limit = min(x for x in (len(times), base.max_steps, max_steps) if x is not None)
    mission = times[:limit]
    t_start, t_end = float(mission[0]), float(mission[-1])
    gt = seq.ground_truth
    T_B_G = seq.calibration.T_B_G
    assoc = GroundTruthAssociation.from_any(ground_truth)
    kw = {"align": "se3", "T_B_G": T_B_G, **assoc.ate_options(gt.t, mission), **dict(ate_options or {})}
    failure = record.failure
    tf = None if failure is None else failure.time
    online = record.online_trajectory()
    notes: list[str] = []
    m: dict[str, Any] = {
        "failed": failure is not None,
        "failure_time": tf,
        "failure_reason": None if failure is None else failure.reason,
        "frames": len(record),
        "frames_ok": int(np.count_nonzero(record.valid)),
        "frames_dropped": int(record.dropped.size),
        "mission_start": t_start,
        "mission_end": t_end,
        "gt_association": "interpolate" if kw.get("interpolate") else "nearest",
        "gt_interpolated": bool(kw.get("interpolate")),
        "gt_max_gap": float(kw.get("max_gap", assoc.max_gap)),
        "gt_max_diff": float(kw.get("max_diff", assoc.max_diff)),
    }
    silent = record.silent_divergence
    m["silent_divergence"] = silent is not None
    m["silent_divergence_time"] = None if silent is None else silent.time

    def ate_of(tr: Trajectory, label: str) -> tuple[float, float, float, float]:
        """(translation RMSE, rotation RMSE, % of path, path length)."""
        if len(tr) == 0:
            notes.append(f"{label}: no valid pose")
            return math.nan, math.nan, math.nan, math.nan
        try:
            r = ate(gt, tr, **kw)
        except TrajectoryError as exc:
            notes.append(f"{label}: {exc}")
            return math.nan, math.nan, math.nan, math.nan
        pct, length = path_percent(r, gt)
        return float(r.trans.rmse), float(r.rot.rmse), pct, length

    # a divergence, declared or silent (recorded even when the rule lets the run go on)
    m["diverged"] = bool(silent is not None or (failure is not None and failure.reason in
                                                 ("divergence", "silent_divergence")))
    # A run that fails without a track that ever held (no valid pose, or valid poses that
    # re-initialise every frame or stand still: FailureRule.hold_frames / hold_motion)
    # tracked nothing: its coverage is 0 and its drift penalty grows from the mission start.
    never_held = failure is not None and (m["frames_ok"] == 0 or record.init_time is None)
    m["track_held"] = record.init_time is not None
    scored = online.slice(None, t_start - 1.0) if never_held else online
    m["ate_rmse"], m["ate_rot_rmse"], m["ate_pct_path"], m["path_length"] = ate_of(online, "online ATE")
    if final is not None:
        m["final_ate_rmse"], m["final_ate_rot_rmse"], m["final_ate_pct_path"], _ = ate_of(final, "final ATE")
        m["final_source"] = "estimator"
    else:
        m["final_ate_rmse"], m["final_ate_rot_rmse"] = m["ate_rmse"], m["ate_rot_rmse"]
        m["final_ate_pct_path"] = m["ate_pct_path"]
        m["final_source"] = "online"
    # the span is measured on what the run tracked: from its first valid pose to the end
    t_track = float(online.t[0]) if len(online) and not never_held else t_start
    m.update(_final_span(gt, online if final is None else final, max(t_start, t_track), t_end,
                         mission[mission >= t_track - 1e-9], kw, m["final_ate_rmse"], notes))
    tf_cov = t_start if never_held else tf
    try:
        m["coverage"] = coverage_ratio(gt, tf_cov, t_start=t_start, t_end=t_end) if t_end > t_start else math.nan
    except TrajectoryError as exc:
        notes.append(f"coverage: {exc}")
        m["coverage"] = math.nan
    try:
        m["penalised_rmse"] = float(penalised_rmse(gt, scored, tf, t_start=t_start, t_end=t_end,
                                                   times=mission, **kw))
    except TrajectoryError as exc:
        notes.append(f"penalised RMSE: {exc}")
        m["penalised_rmse"] = math.nan
    at = record.agent_time
    m["agent_time_total"] = float(at.sum()) if at.size else 0.0
    m["agent_time_mean"] = float(at.mean()) if at.size else math.nan
    m["agent_time_max"] = float(at.max()) if at.size else math.nan
    played = float(record.t[-1] - record.t[0]) if len(record) > 1 else 0.0
    m["realtime_factor"] = played / m["agent_time_total"] if m["agent_time_total"] > 0 else math.nan
    cost = record.cost[np.isfinite(record.cost)]
    m["cost_total"] = float(cost.sum()) if cost.size else math.nan
    m["cost_mean"] = float(cost.mean()) if cost.size else math.nan
    m["cost_max"] = float(cost.max()) if cost.size else math.nan
    if record.realtime is not None:
        m["cpu_scale"] = float(record.realtime["cpu_scale"])
        m["realtime_policy"] = str(record.realtime["policy"])
        m["frames_missed"] = int(record.missed.size)
        arrived = len(record) + int(record.missed.size)
        m["missed_fraction"] = record.missed.size / arrived if arrived else 0.0
        lat = record.latency[np.isfinite(record.latency)]
        m["latency_mean"] = float(lat.mean()) if lat.size else math.nan
        m["latency_max"] = float(lat.max()) if lat.size else math.nan
    summary = None
    if any(d for d in record.diagnostics):
        try:
            summary = summarize_diagnostics(record.diagnostics)
        except (VioGymError, ValueError, TypeError) as exc:
            notes.append(f"diagnostics: {exc}")
    return m, notes, summary
