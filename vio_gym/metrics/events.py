"""Metrics per scheduled event: error growth after onset, failure, recovery, lasting offset.

A scheduled perturbation (:mod:`vio_gym.wrappers.schedule`) starts at an onset ``t_on``
(s since the mission's first frame). Every metric here is computed on the *online*
estimates of the episode record (the OK poses the estimator answered frame by frame, the
poses the online ATE is measured on) against the true body poses at the same frames.
Definitions (also in ``docs/events.md``, section "Event metrics"):

- **Anchor.** The last OK frame ``a`` at or before the onset (within one
  :attr:`EventRule.hold` of it). The estimate is aligned on that one pose: rotated by
  ``R_Ga R_Ea^T`` (its orientation onto the true one, whatever its world frame) and
  shifted so the positions coincide there. No pose after the onset enters the
  alignment, so a bump cannot be hidden by it (an SE(3) alignment over the whole run
  spreads a late jump over the run), and the error before the onset is not charged to
  the event.
- **Error since onset** ``e(t) = || p_G(t) - (R_Ga R_Ea^T (p_E(t) - p_E(a)) + p_G(a)) ||``
  (m), i.e. ``|| R_Ga^T (p_G(t) - p_Ga) - R_Ea^T (p_E(t) - p_Ea) ||``, the error of the
  motion since the anchor in the anchor's body frame, at every OK frame of the anchor's
  tracking segment (consecutive OK frames): 0 at the anchor. ``growth_Ws`` is ``e`` at the OK frame nearest ``t_on + W`` (within
  :attr:`EventRule.tolerance`), ``rmse_Ws`` the RMSE of ``e`` over the OK frames in
  ``[t_on, t_on + W]``; None where the segment ended (lost, re-initialised, failed) or
  the run did before ``t_on + W``.
- **Error rate** ``r_j`` (m/s) at OK frame ``j``: the translation error of the motion
  over the next ``rate_window`` seconds, from ``j`` to the OK frame ``k`` of the same
  segment nearest ``t_j + rate_window``, each motion in its own body frame at ``j``
  (``|| R_Gj^T (p_Gk - p_Gj) - R_Ej^T (p_Ek - p_Ej) ||``), over ``t_k - t_j`` (undefined
  when less than half the window is left in the segment). Looking ahead, ``r_j`` falls
  under the bound from the moment the error stops growing, not a window later. It is
  alignment-free, so it survives a re-initialisation, and an estimator that tracks again
  with a lasting heading offset has its rate back down (the offset is reported apart).
  The **bound** is ``max(rate_factor * median pre-onset rate, rate_floor)``, the pre-onset
  rate taken at the frames of ``[t_on - pre_window - rate_window, t_on - rate_window]``
  (windows that end before the onset).
- **Disturbed**: after the onset the rate exceeded the bound, or a frame was not OK.
  **Recovery time**: from the onset to the first frame, after the first disturbed one, from
  which the run is OK with a defined rate under the bound for :attr:`EventRule.hold`
  seconds; 0 for an undisturbed event; None ("does not recover") if that never happens
  before the run ends (its last half ``rate_window`` has no rate and is not judged).
  **Re-initialisations**: non-OK to OK transitions after the onset
  (up to the recovery, or the end).
- **Failure**: ``failure_after`` = failure time - onset for a failure (declared, or a
  silent divergence that ended the run) at or after the onset; ``silent_divergence_after``
  the same for a silent divergence recorded without ending the run.
- **Lasting offset** (recovered events whose anchor segment still runs): the median of
  ``e`` and of the heading error (deg, about the true gravity axis, 0 at the anchor) over the ``hold`` seconds
  from the recovery on; None after a re-initialisation (the estimator's world restarted,
  its offset to the old one is arbitrary).

A run with several events judges each up to the next onset (a later one's): a failure
after it is the later event's.

Each event's outcome is one of ``not reached`` (the run ended before the onset),
``not tracking`` (no OK pose at the onset), ``unaffected``, ``recovered``,
``does not recover`` and ``failed``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from vio_gym.errors import TrajectoryError, VioGymError
from vio_gym.trajectory import Trajectory

#: Outcomes of an event, in order of severity.
OUTCOMES = ("unaffected", "recovered", "does not recover", "failed", "not tracking", "not reached")

#: Keys of an event's metrics that are also columns of a sweep's results table
#: (``event<i>_<key>``, i counting the run's events from 0, inner wrapper first).
COLUMNS = ("outcome", "start", "growth_2s", "growth_5s", "failure_after", "failure_reason", "recovery_time",
           "reinitialisations", "offset_position", "offset_heading")


@dataclass(frozen=True)
class EventRule:
    """Parameters of the event metrics (see the module docstring).

    Args:
        windows: seconds after the onset at which the error growth is read (and over
            which its RMSE is taken).
        rate_window: seconds of motion the error rate is measured over.
        rate_factor: the bound is this multiple of the median pre-onset rate ...
        rate_floor: ... and at least this (m/s), so a perfect pre-onset run does not make
            every noise a disturbance.
        hold: seconds the rate must stay under the bound (all frames OK) to count as
            recovered; also the span the lasting offset is the median over.
        pre_window: seconds before the onset the pre-onset rate is measured over.
        tolerance: seconds a growth window may miss its OK frame by.
    """

    windows: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0)
    rate_window: float = 1.0
    rate_factor: float = 3.0
    rate_floor: float = 0.01
    hold: float = 1.0
    pre_window: float = 5.0
    tolerance: float = 0.25

    def __post_init__(self) -> None:
        for name in ("rate_window", "rate_factor", "hold", "pre_window"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TrajectoryError(f"must be a finite number > 0, not {v!r}", field=name)
        for name in ("rate_floor", "tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise TrajectoryError(f"must be a finite number >= 0, not {v!r}", field=name)
        w = tuple(float(x) for x in self.windows)
        if not all(math.isfinite(x) and x > 0 for x in w):
            raise TrajectoryError(f"must be finite seconds > 0, not {self.windows!r}", field="windows")
        object.__setattr__(self, "windows", w)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["windows"] = list(self.windows)
        return d


def _window_key(w: float) -> str:
    return f"{w:g}s"


def _yaw(R: np.ndarray) -> np.ndarray:
    """Heading (rad) about the world z axis of rotations (..., 3, 3)."""
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class OnlineTrack:
    """The OK frames of an episode paired with the truth (arrays over those frames).

    Attributes:
        t: (n,) frame times, s since the mission's first frame.
        est: (n,4,4) estimated body poses (the estimator's world).
        truth: (n,4,4) true body poses.
        segment: (n,) tracking segment number of each frame (a new one after every
            frame that was not OK).
        status_t, status: every answered frame's time (s since the first frame) and
            status (the record's, OK = 0).
        end: time the run ended (its last answered frame, s since the first frame).
    """

    t: np.ndarray
    est: np.ndarray
    truth: np.ndarray
    segment: np.ndarray
    status_t: np.ndarray
    status: np.ndarray
    end: float


def online_track(record: Any, truth: Trajectory, origin: float) -> OnlineTrack:
    """Pair ``record``'s OK frames with ``truth`` (true body poses ``T_W_B``, interpolated
    at the frame times; frames outside its span are left out). ``origin`` is the time of
    the mission's first frame (the schedules' time zero)."""
    from vio_gym.estimator import Status
    from vio_gym.geometry import T_from_pq

    t_all = np.asarray(record.t, dtype=np.float64)
    status = np.asarray(record.status)
    ok = status == int(Status.OK)
    # a new segment starts at every OK frame that follows a frame that is not OK
    starts = ok & np.concatenate([[True], ~ok[:-1]]) if ok.size else ok
    seg_all = np.cumsum(starts)
    pose = np.asarray(record.pose, dtype=np.float64)
    inside = ok & np.all(np.isfinite(pose), axis=1)
    if len(truth) >= 2:
        inside &= (t_all >= truth.t[0] - 1e-9) & (t_all <= truth.t[-1] + 1e-9)
    else:
        inside &= False
    idx = np.flatnonzero(inside)
    if idx.size:
        est = T_from_pq(pose[idx, :3], pose[idx, 3:])
        tr = truth.interpolate(np.clip(t_all[idx], truth.t[0], truth.t[-1])).T
    else:
        est = np.zeros((0, 4, 4))
        tr = np.zeros((0, 4, 4))
    end = float(t_all[-1] - origin) if t_all.size else 0.0
    return OnlineTrack(t_all[idx] - origin, est, np.asarray(tr), seg_all[idx], t_all - origin,
                       status, end)


def error_rate(track: OnlineTrack, window: float) -> np.ndarray:
    """(n,) error rate (m/s) over the next ``window`` seconds at every OK frame of ``track``
    (NaN where undefined); see the module docstring."""
    n = track.t.size
    rate = np.full(n, np.nan)
    if n < 2:
        return rate
    for seg in np.unique(track.segment):
        idx = np.flatnonzero(track.segment == seg)
        if idx.size < 2:
            continue
        ts = track.t[idx]
        target = ts + window
        j = np.clip(np.searchsorted(ts, target), 0, idx.size - 1)  # first frame at or after
        prev = np.clip(j - 1, 0, idx.size - 1)
        j = np.where(np.abs(ts[prev] - target) < np.abs(ts[j] - target), prev, j)  # the nearest
        dt = ts[j] - ts
        good = dt >= window / 2
        if not np.any(good):
            continue
        jj, k = idx[good], idx[j[good]]
        G, E = track.truth, track.est
        dG = np.einsum("nji,nj->ni", G[jj, :3, :3], G[k, :3, 3] - G[jj, :3, 3])
        dE = np.einsum("nji,nj->ni", E[jj, :3, :3], E[k, :3, 3] - E[jj, :3, 3])
        rate[jj] = np.linalg.norm(dG - dE, axis=1) / dt[good]
    return rate


def anchored_error(track: OnlineTrack, anchor: int) -> tuple[np.ndarray, np.ndarray]:
    """(position error (m), heading error change (deg)) of every OK frame of the anchor's
    segment with the estimate aligned on the anchor frame (NaN on other segments)."""
    n = track.t.size
    pos = np.full(n, np.nan)
    head = np.full(n, np.nan)
    G, E = track.truth, track.est
    # the rotation taking the estimate's anchor orientation onto the true one: no assumption
    # on the estimator's world frame (ORB-SLAM3's is not z-up)
    R = G[anchor, :3, :3] @ E[anchor, :3, :3].T
    same = np.flatnonzero(track.segment == track.segment[anchor])
    p = (E[same, :3, 3] - E[anchor, :3, 3]) @ R.T + G[anchor, :3, 3]
    pos[same] = np.linalg.norm(G[same, :3, 3] - p, axis=1)
    dR = G[same, :3, :3] @ np.transpose(R @ E[same, :3, :3], (0, 2, 1))
    head[same] = np.degrees(_wrap(_yaw(dR)))  # about the true world's z (gravity): 0 at the anchor
    return pos, head


def _event_fields(event: Any) -> dict[str, Any]:
    if hasattr(event, "to_dict"):
        return dict(event.to_dict())
    return dict(event)


def score_event(track: OnlineTrack, event: Any, record: Any, origin: float,
                rule: EventRule | None = None, rate: np.ndarray | None = None,
                horizon: float | None = None) -> dict[str, Any]:
    """The metrics of one scheduled event (an :class:`~vio_gym.wrappers.schedule.Event` or
    its dict) on ``track``: the event's fields plus the metrics of the module docstring.
    ``horizon`` (s since the first frame): the onset of the run's next event; the event is
    judged up to it (a failure after it is the next event's)."""
    rule = rule or EventRule()
    out = _event_fields(event)
    t_on = float(out["start"])
    limit = math.inf if horizon is None else float(horizon)
    end = out.get("end")
    m: dict[str, Any] = {"outcome": None, "tracking_at_onset": False, "anchor_time": None}
    for w in rule.windows:
        m[f"growth_{_window_key(w)}"] = None
        m[f"rmse_{_window_key(w)}"] = None
    m.update({"failure_after": None, "failure_reason": None, "silent_divergence_after": None,
              "pre_rate": None, "rate_bound": None, "peak_rate": None, "disturbed": None,
              "recovered": None, "recovery_time": None, "reinitialisations": 0,
              "frames_not_ok": 0, "offset_position": None, "offset_heading": None})
    notes: list[str] = []
    failure = record.failure
    tf = None if failure is None else float(failure.time) - origin
    if failure is not None and tf is not None and tf >= t_on - 1e-9:
        if tf < limit - 1e-9:
            m["failure_after"] = tf - t_on
            m["failure_reason"] = failure.reason
        else:
            notes.append(f"the run failed ({failure.reason}) at {tf:.2f} s, after the next event's onset")
    silent = record.silent_divergence
    if silent is not None and float(silent.time) - origin >= t_on - 1e-9:
        m["silent_divergence_after"] = float(silent.time) - origin - t_on
    if track.end < t_on - 1e-9 or (tf is not None and tf < t_on - 1e-9):
        m["outcome"] = "not reached"
        notes.append(f"the run ended at {track.end if tf is None else tf:.2f} s, before the onset")
        return {**out, **m, "notes": notes}
    before = np.flatnonzero((track.t <= t_on + 1e-9) & (track.t >= t_on - rule.hold - 1e-9))
    if not before.size:
        m["outcome"] = "failed" if m["failure_after"] is not None else "not tracking"
        notes.append("no OK pose at the onset: nothing to measure the event against")
        return {**out, **m, "notes": notes}
    a = int(before[-1])
    m["tracking_at_onset"] = True
    m["anchor_time"] = float(track.t[a])
    rate = error_rate(track, rule.rate_window) if rate is None else rate
    pos, head = anchored_error(track, a)
    seg = track.segment[a]
    for w in rule.windows:
        target = t_on + w
        cand = np.flatnonzero((track.segment == seg) & (np.abs(track.t - target) <= rule.tolerance + 1e-9))
        if cand.size:
            k = cand[np.argmin(np.abs(track.t[cand] - target))]
            m[f"growth_{_window_key(w)}"] = float(pos[k])
            span = np.flatnonzero((track.segment == seg) & (track.t >= t_on - 1e-9) & (track.t <= target + 1e-9))
            m[f"rmse_{_window_key(w)}"] = float(np.sqrt(np.mean(pos[span] ** 2)))
    pre = rate[(track.t >= t_on - rule.pre_window - rule.rate_window - 1e-9)
               & (track.t <= t_on - rule.rate_window + 1e-9)]
    pre = pre[np.isfinite(pre)]
    pre_rate = float(np.median(pre)) if pre.size else None
    bound = max(rule.rate_factor * pre_rate, rule.rate_floor) if pre_rate is not None else rule.rate_floor
    m["pre_rate"], m["rate_bound"] = pre_rate, float(bound)
    # every answered frame after the onset: OK with a defined rate under the bound?
    # (the last half window of the run has no rate to judge: left out)
    st_after = np.flatnonzero((track.status_t >= t_on - 1e-9)
                              & (track.status_t <= track.end - rule.rate_window / 2 + 1e-9)
                              & (track.status_t < limit - 1e-9))
    ok_frames = {float(t): i for i, t in enumerate(track.t)}
    good = np.zeros(st_after.size, dtype=bool)
    for n, i in enumerate(st_after):
        k = ok_frames.get(float(track.status_t[i]))
        good[n] = k is not None and math.isfinite(rate[k]) and rate[k] <= bound
    after_rate = rate[(track.t >= t_on - 1e-9) & (track.t < limit - 1e-9)]
    after_rate = after_rate[np.isfinite(after_rate)]
    m["peak_rate"] = float(after_rate.max()) if after_rate.size else None
    st = track.status[st_after]
    m["frames_not_ok"] = int(np.count_nonzero(st != 0))
    bad = np.flatnonzero(~good)
    t_after = track.status_t[st_after]
    if not bad.size:
        m["disturbed"], m["recovered"], m["recovery_time"], t_rec = False, True, 0.0, t_on
    else:
        m["disturbed"] = True
        t_rec = None
        first_bad = bad[0]
        # the first frame after a disturbed one from which `hold` seconds are all good
        for n in range(first_bad + 1, good.size):
            if not good[n] or good[n - 1]:
                continue
            run_end = n
            while run_end < good.size and good[run_end]:
                run_end += 1
            if t_after[run_end - 1] - t_after[n] >= rule.hold - 1e-9:
                t_rec = float(t_after[n])
                break
        if t_rec is None:
            m["recovered"] = False
        else:
            m["recovered"], m["recovery_time"] = True, t_rec - t_on
    upto = t_after <= (t_rec if t_rec is not None else math.inf) + 1e-9
    ok_after = st[upto] == 0
    prev_ok = np.concatenate([[True], ok_after[:-1]])
    m["reinitialisations"] = int(np.count_nonzero(ok_after & ~prev_ok))
    if m["recovered"]:
        span = np.flatnonzero((track.segment == seg) & (track.t >= t_rec - 1e-9)
                              & (track.t <= t_rec + rule.hold + 1e-9))
        if span.size:
            m["offset_position"] = float(np.median(pos[span]))
            m["offset_heading"] = float(np.median(head[span]))
        else:
            notes.append("re-initialised since the onset: no lasting offset to the world of the onset")
    if m["failure_after"] is not None:
        m["outcome"] = "failed"
        m["recovered"] = False
    elif not m["disturbed"]:
        m["outcome"] = "unaffected"
    elif m["recovered"]:
        m["outcome"] = "recovered"
    else:
        m["outcome"] = "does not recover"
        until = f"the next event's onset at {limit:g} s" if limit < track.end else f"the run ended at {track.end:.2f} s"
        notes.append(f"the error rate did not stay under {bound:.3g} m/s for {rule.hold:g} s before {until}")
    if end is not None and m["outcome"] == "recovered" and t_rec is not None and t_rec < float(end):
        notes.append(f"back under the bound {float(end) - t_rec:.2f} s before the event ended")
    return {**out, **{k: _finite(v) for k, v in m.items()}, "notes": notes}


def _finite(v: Any) -> Any:
    """JSON-safe: a non-finite float becomes None."""
    return None if isinstance(v, float) and not math.isfinite(v) else v


def excess_rate(track: OnlineTrack, rate: np.ndarray, reference: OnlineTrack, reference_rate: np.ndarray,
                tolerance: float = 1e-6) -> np.ndarray:
    """``rate`` less the reference run's rate at the same frame time, floored at 0: the part
    of the error rate the perturbation adds. Where the reference has no rate at a frame (it
    was not OK there, or its window ran out), the frame keeps its own rate (nothing to
    subtract: the comparison stays conservative)."""
    out = np.array(rate, dtype=np.float64, copy=True)
    if not reference.t.size or not track.t.size:
        return out
    j = np.clip(np.searchsorted(reference.t, track.t), 0, reference.t.size - 1)
    prev = np.clip(j - 1, 0, reference.t.size - 1)
    j = np.where(np.abs(reference.t[prev] - track.t) < np.abs(reference.t[j] - track.t), prev, j)
    same = (np.abs(reference.t[j] - track.t) <= tolerance) & np.isfinite(reference_rate[j]) & np.isfinite(out)
    out[same] = np.maximum(out[same] - reference_rate[j][same], 0.0)
    return out


def score_events(record: Any, truth: Trajectory, events: list, origin: float,
                 rule: EventRule | None = None, reference: Any = None) -> list[dict[str, Any]]:
    """The metrics of every event of ``events`` on ``record`` (see :func:`score_event`).

    ``reference``: the episode record of the same estimator, sequence and seed without the
    perturbation (a sweep's nominal run). Given, the error rate judged is the excess over the
    reference's rate at the same frame (:func:`excess_rate`), so an estimator's own noise or
    a hard stretch of the sequence that the unperturbed run shows too is not charged to the
    event; each event says ``rate_reference: "paired"`` (else ``"pre-onset"``). Growth,
    failure and offset are unchanged (they are this run's own)."""
    if not events:
        return []
    track = online_track(record, truth, origin)
    rule = rule or EventRule()
    rate = error_rate(track, rule.rate_window)
    if reference is not None:
        ref = online_track(reference, truth, origin)
        rate = excess_rate(track, rate, ref, error_rate(ref, rule.rate_window))
    starts = [float(_event_fields(e)["start"]) for e in events]
    how = "paired" if reference is not None else "pre-onset"
    return [{**score_event(track, e, record, origin, rule, rate,
                           min((s for s in starts if s > t + 1e-9), default=None)), "rate_reference": how}
            for e, t in zip(events, starts)]


def body_truth_of(sequence: Any) -> Trajectory:
    """The sequence's ground truth as true body poses ``T_W_B`` (empty without one)."""
    from vio_gym.geometry import inv_T

    gt = getattr(sequence, "ground_truth", None)
    if gt is None or len(gt) < 2:
        return Trajectory.empty()
    return gt.transform(right=inv_T(sequence.calibration.T_B_G))


def episode_events(env: Any, record: Any, rule: EventRule | None = None) -> list[dict[str, Any]]:
    """The scored events of the wrapper stack ``env`` for its episode ``record``: what
    :func:`vio_gym.run.run_episode` stores in ``EpisodeResult.events`` ([] for a stack
    without a schedule)."""
    try:
        from vio_gym.wrappers.schedule import events_of
    except ImportError:  # pragma: no cover - schedules not installed
        return []
    events = events_of(env)
    if not events:
        return []
    base = env.unwrapped
    origin = float(base.frame_times[0])
    try:
        return score_events(record, body_truth_of(base.sequence), events, origin, rule)
    except (VioGymError, ValueError) as exc:  # the run stands; its events say why they have no metrics
        return [{**_event_fields(e), "outcome": None, "notes": [f"event metrics: {exc}"]} for e in events]


def with_events(env: Any, result: Any) -> Any:
    """``result`` (an :class:`~vio_gym.run.EpisodeResult`, e.g. of an estimator's own
    ``play``) with its ``events`` scored from ``env``'s stack, if it has none yet."""
    if getattr(result, "events", None) or getattr(result, "record", None) is None:
        return result
    events = episode_events(env, result.record)
    return replace(result, events=events) if events else result


def timeline(record: Any, truth: Trajectory, origin: float, events: list[dict[str, Any]],
             rule: EventRule | None = None, max_points: int = 600) -> dict[str, Any]:
    """A compact per-frame timeline for the report's figure: times (s since the first
    frame), status, error rate (m/s) and the error since the first tracked event's anchor
    (m, before and after it, on its segment); at most ``max_points`` frames (every k-th)."""
    rule = rule or EventRule()
    track = online_track(record, truth, origin)
    rate = error_rate(track, rule.rate_window)
    err = np.full(track.t.size, np.nan)
    anchors = [e.get("anchor_time") for e in events if e.get("anchor_time") is not None]
    if anchors:
        a = int(np.argmin(np.abs(track.t - float(anchors[0]))))
        err, _ = anchored_error(track, a)
    n = track.status_t.size
    step = max(1, math.ceil(n / max_points))
    keep = np.arange(0, n, step)
    by_t = {float(t): i for i, t in enumerate(track.t)}

    def val(arr: np.ndarray, i: int) -> float | None:
        k = by_t.get(float(track.status_t[i]))
        if k is None or not math.isfinite(arr[k]):
            return None
        return float(f"{arr[k]:.6g}")

    return {"t": [float(f"{track.status_t[i]:.6f}") for i in keep],
            "status": [int(track.status[i]) for i in keep],
            "rate": [val(rate, i) for i in keep],
            "error": [val(err, i) for i in keep],
            "rate_bound": [e.get("rate_bound") for e in events]}


def event_columns(events: list[dict[str, Any]]) -> dict[str, Any]:
    """The compact results-table columns of a run's scored events (:data:`COLUMNS`)."""
    out: dict[str, Any] = {}
    for i, e in enumerate(events):
        out[f"event{i}_label"] = event_label(e)
        for key in COLUMNS:
            v = e.get(key)
            out[f"event{i}_{key}"] = v
    return out


def event_label(e: dict[str, Any]) -> str:
    """``"ExtrinsicRotationError angle 1.5 deg at 10 s"`` of an event dict
    (:meth:`vio_gym.wrappers.schedule.Event.label`)."""
    try:
        from vio_gym.wrappers.schedule import Event

        return Event.from_dict(e).label()
    except (ImportError, VioGymError, TypeError, ValueError, KeyError):
        pass
    lvl = e.get("level")
    lvl_s = f"{lvl:g}" if isinstance(lvl, (int, float)) else str(lvl)
    when = f"at {float(e.get('start', 0.0)):g} s"
    if e.get("end") is not None:
        when += f" for {float(e['end']) - float(e['start']):g} s"
    return f"{e.get('wrapper', '?')} {e.get('argument', '')} {lvl_s} {when}".replace("  ", " ")
