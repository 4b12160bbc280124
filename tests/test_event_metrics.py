"""Event metrics on constructed trajectories whose answers are known (issue 29, item 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vio_gym.env.failure import Failure, SilentDivergence
from vio_gym.env.record import EpisodeRecord
from vio_gym.errors import TrajectoryError
from vio_gym.geometry import make_T, pq_from_T
from vio_gym.metrics.events import (
    EventRule,
    error_rate,
    event_columns,
    event_label,
    online_track,
    score_events,
    timeline,
)
from vio_gym.trajectory import Trajectory

RATE = 20.0
T0 = 1000.0  # the mission's first frame (the schedules' time zero)


def truth_path(duration: float = 30.0) -> Trajectory:
    """A curving walk at about 1 m/s, heading along the path, 20 Hz."""
    s = np.arange(int(duration * RATE) + 1) / RATE
    p = np.stack([s, 3.0 * np.sin(0.2 * s), 0.2 * np.sin(0.5 * s)], axis=1)
    yaw = np.arctan2(0.6 * np.cos(0.2 * s), 1.0)
    R = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    return Trajectory(T0 + s, make_T(R, p))


def record_of(truth: Trajectory, est_T: np.ndarray, status: np.ndarray | None = None,
              failure: Failure | None = None, silent: SilentDivergence | None = None) -> EpisodeRecord:
    n = len(truth)
    status = np.zeros(n, dtype=np.int64) if status is None else status
    p, q = pq_from_T(est_T)
    pose = np.column_stack([p, q])
    pose[status != 0] = np.nan
    nan = np.full(n, np.nan)
    return EpisodeRecord("constructed", np.arange(n), truth.t.copy(), status, pose, nan, nan,
                         np.zeros(n), np.zeros(n), failure=failure, silent_divergence=silent,
                         end="failure" if failure else "data_end")


def offset_estimate(truth: Trajectory, offset) -> np.ndarray:
    """The truth shifted by ``offset(t)`` (world frame, m) with t in s since the first frame."""
    T = truth.T.copy()
    s = truth.t - T0
    T[:, :3, 3] += np.array([offset(x) for x in s])
    return T


def event(start: float = 10.0, end: float | None = None, **kw) -> dict:
    return {"wrapper": "ExtrinsicRotationError", "position": 0, "argument": "angle", "level": 1.5,
            "kind": "step", "start": start, "end": end, "models": "world", **kw}


def ramp_then_hold(x: float) -> np.ndarray:
    """0 before 10 s, growing at 0.2 m/s along y until 12 s, then a lasting 0.4 m."""
    return np.array([0.0, 0.2 * min(max(x - 10.0, 0.0), 2.0), 0.0])


def test_step_offset_at_10_recovers_at_12_with_the_offset_that_stays():
    gt = truth_path()
    rec = record_of(gt, offset_estimate(gt, ramp_then_hold))
    (e,) = score_events(rec, gt, [event()], T0)
    assert e["outcome"] == "recovered"
    assert e["tracking_at_onset"] and e["anchor_time"] == pytest.approx(10.0)
    assert e["growth_1s"] == pytest.approx(0.2, abs=1e-9)
    assert e["growth_2s"] == pytest.approx(0.4, abs=1e-9)
    assert e["growth_5s"] == pytest.approx(0.4, abs=1e-9)
    assert e["growth_10s"] == pytest.approx(0.4, abs=1e-9)
    # RMSE over [10, 11] of 0.2 (t - 10) sampled at 20 Hz
    s = np.arange(21) / RATE
    assert e["rmse_1s"] == pytest.approx(float(np.sqrt(np.mean((0.2 * s) ** 2))), rel=1e-9)
    # the rate over the next second is under the floor (0.01 m/s) from 11.95 s on
    assert e["disturbed"] is True and e["recovered"] is True
    assert e["recovery_time"] == pytest.approx(1.95, abs=1e-6)
    assert e["peak_rate"] == pytest.approx(0.2, rel=1e-6)
    assert e["pre_rate"] == pytest.approx(0.0, abs=1e-12)
    assert e["rate_bound"] == pytest.approx(0.01)
    assert e["reinitialisations"] == 0 and e["frames_not_ok"] == 0
    assert e["offset_position"] == pytest.approx(0.4, abs=1e-9)
    assert e["offset_heading"] == pytest.approx(0.0, abs=1e-9)
    assert e["failure_after"] is None
    # the event's own fields come with its metrics
    assert e["wrapper"] == "ExtrinsicRotationError" and e["level"] == 1.5


def test_pre_onset_error_is_not_charged_to_the_event():
    """A 2 m offset and 5 deg heading error that the estimate had before the onset leave the
    growth after it at what the event added."""
    gt = truth_path()
    est = offset_estimate(gt, ramp_then_hold)
    W = make_T(Rotation.from_euler("z", 5.0, degrees=True).as_matrix(), np.array([2.0, -1.0, 0.0]))
    est = W @ est  # the estimator's world: rotated and shifted
    (e,) = score_events(record_of(gt, est), gt, [event()], T0)
    # the event's 0.4 m, as seen from the rotated world (its length is unchanged)
    assert e["growth_2s"] == pytest.approx(0.4, abs=1e-9)
    assert e["offset_heading"] == pytest.approx(0.0, abs=1e-9)
    assert e["outcome"] == "recovered"


def test_an_estimator_world_that_is_not_z_up_changes_nothing():
    """ORB-SLAM3's world is not gravity-aligned: the anchor's full rotation absorbs it."""
    gt = truth_path()
    W = make_T(Rotation.from_euler("xz", [90.0, 30.0], degrees=True).as_matrix(), np.array([1.0, 2.0, 3.0]))
    (e,) = score_events(record_of(gt, W @ offset_estimate(gt, ramp_then_hold)), gt, [event()], T0)
    assert e["growth_1s"] == pytest.approx(0.2, abs=1e-9) and e["growth_5s"] == pytest.approx(0.4, abs=1e-9)
    assert e["offset_heading"] == pytest.approx(0.0, abs=1e-9)
    assert e["recovery_time"] == pytest.approx(1.95, abs=1e-6)


def test_heading_jump_is_a_lasting_heading_offset():
    """A 3 deg heading error appearing at 10 s: the error grows with the distance but the
    rate (motion in the body frame) is back at once; the heading offset stays."""
    gt = truth_path()
    T = gt.T.copy()
    s = gt.t - T0
    after = s > 10.0 + 1e-9
    i = int(np.flatnonzero(after)[0])
    R = make_T(Rotation.from_euler("z", 3.0, degrees=True).as_matrix(), np.zeros(3))
    pivot = make_T(np.eye(3), T[i, :3, 3])
    T[after] = pivot @ R @ np.linalg.inv(pivot) @ T[after]
    (e,) = score_events(record_of(gt, T), gt, [event()], T0)
    assert e["offset_heading"] == pytest.approx(-3.0, abs=1e-6)
    assert e["growth_5s"] > 0.2  # ~5 m at 3 deg
    # only the motion over the jump is wrong: tracking is right again from the next frame
    assert e["outcome"] == "recovered"
    assert e["recovery_time"] == pytest.approx(1 / RATE, abs=1e-6)


def test_lost_then_reinitialised_counts_the_reinitialisation_and_has_no_offset():
    gt = truth_path()
    status = np.zeros(len(gt), dtype=np.int64)
    s = gt.t - T0
    status[(s > 10.0) & (s < 13.0)] = 2  # LOST 10.05 .. 12.95 s
    # after the re-initialisation the estimator's world restarts somewhere else
    est = gt.T.copy()
    later = s >= 13.0
    est[later] = make_T(Rotation.from_euler("z", 40, degrees=True).as_matrix(), np.array([5.0, 5, 0])) @ est[later]
    (e,) = score_events(record_of(gt, est, status), gt, [event(end=13.0, kind="window")], T0)
    assert e["reinitialisations"] == 1
    assert e["frames_not_ok"] == int(np.count_nonzero(status))
    assert e["recovered"] is True
    assert e["recovery_time"] == pytest.approx(3.0, abs=1e-6)  # first OK frame of the new track
    assert e["offset_position"] is None and e["offset_heading"] is None
    assert any("re-initialised" in n for n in e["notes"])
    # the growth windows that fall on the lost stretch or the new world are undefined
    assert e["growth_1s"] is None and e["growth_5s"] is None


def test_an_error_that_keeps_growing_does_not_recover():
    gt = truth_path()
    rec = record_of(gt, offset_estimate(gt, lambda x: np.array([0.05 * max(x - 10.0, 0.0), 0, 0])))
    (e,) = score_events(rec, gt, [event()], T0)
    assert e["outcome"] == "does not recover"
    assert e["recovered"] is False and e["recovery_time"] is None
    assert e["growth_10s"] == pytest.approx(0.5, abs=1e-9)


def test_failure_after_onset_and_before_it():
    gt = truth_path()
    s = gt.t - T0
    status = np.where(s > 14.0, 2, 0).astype(np.int64)
    fail = Failure(T0 + 15.0, "lost", 300)
    rec = record_of(gt, gt.T, status, failure=fail)
    (e,) = score_events(rec, gt, [event()], T0)
    assert e["outcome"] == "failed"
    assert e["failure_after"] == pytest.approx(5.0)
    assert e["failure_reason"] == "lost"
    assert e["recovered"] is False
    # an event scheduled after the failure was never reached
    (late,) = score_events(rec, gt, [event(start=20.0)], T0)
    assert late["outcome"] == "not reached"
    assert late["growth_1s"] is None


def test_silent_divergence_is_reported_after_onset():
    gt = truth_path()
    rec = record_of(gt, gt.T, silent=SilentDivergence(T0 + 12.5, 250, 1.2, 3.0))
    (e,) = score_events(rec, gt, [event()], T0)
    assert e["silent_divergence_after"] == pytest.approx(2.5)


def test_not_tracking_at_onset():
    gt = truth_path()
    s = gt.t - T0
    status = np.where((s > 8.0) & (s < 11.0), 1, 0).astype(np.int64)
    (e,) = score_events(record_of(gt, gt.T, status), gt, [event()], T0)
    assert e["outcome"] == "not tracking"
    assert not e["tracking_at_onset"]


def test_pre_onset_rate_sets_the_bound():
    """Pre-onset noise raises the bound to rate_factor times its median rate."""
    gt = truth_path()
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 0.02, (len(gt), 3))
    T = gt.T.copy()
    T[:, :3, 3] += noise
    track = online_track(record_of(gt, T), gt, T0)
    rate = error_rate(track, 1.0)
    pre = rate[(track.t >= 4.0 - 1e-9) & (track.t <= 9.0 + 1e-9)]
    (e,) = score_events(record_of(gt, T), gt, [event()], T0, EventRule(rate_factor=3.0, rate_floor=0.0))
    assert e["pre_rate"] == pytest.approx(float(np.median(pre)))
    assert e["rate_bound"] == pytest.approx(3.0 * float(np.median(pre)))


def test_rule_is_validated():
    with pytest.raises(TrajectoryError, match="rate_window"):
        EventRule(rate_window=0.0)
    with pytest.raises(TrajectoryError, match="windows"):
        EventRule(windows=(1.0, math.nan))


def test_columns_timeline_and_label():
    gt = truth_path()
    rec = record_of(gt, offset_estimate(gt, ramp_then_hold))
    events = score_events(rec, gt, [event(), event(start=20.0, end=23.0, kind="window",
                                                    wrapper="Occlusion", argument="rate", level=0.6)], T0)
    cols = event_columns(events)
    assert cols["event0_outcome"] == "recovered" and cols["event1_outcome"] == "unaffected"
    assert cols["event0_recovery_time"] == pytest.approx(1.95, abs=1e-6)
    assert cols["event1_label"] == "Occlusion rate 0.6 at 20 s for 3 s"
    assert event_label(events[0]) == "ExtrinsicRotationError angle 1.5 deg at 10 s"
    tl = timeline(rec, gt, T0, events, max_points=100)
    assert len(tl["t"]) <= 100 and len(tl["t"]) == len(tl["status"]) == len(tl["error"])
    k = tl["t"].index(min(tl["t"], key=lambda x: abs(x - 15.0)))
    assert tl["error"][k] == pytest.approx(0.4, abs=1e-6)


def test_no_events_no_metrics():
    gt = truth_path()
    assert score_events(record_of(gt, gt.T), gt, [], T0) == []


def test_a_failure_after_the_next_onset_is_the_next_events():
    gt = truth_path()
    s = gt.t - T0
    status = np.where(s > 21.0, 2, 0).astype(np.int64)
    rec = record_of(gt, gt.T, status, failure=Failure(T0 + 22.0, "lost", 440))
    first, second = score_events(rec, gt, [event(start=5.0, end=6.0, kind="window"),
                                           event(start=20.0, end=21.0, kind="window")], T0)
    assert first["outcome"] == "unaffected" and first["failure_after"] is None
    assert any("after the next event's onset" in n for n in first["notes"])
    assert second["outcome"] == "failed" and second["failure_after"] == pytest.approx(2.0)


def test_a_reference_run_takes_the_estimators_own_hard_stretch_off_the_event():
    """Both runs drift at 0.05 m/s from 20 s (a hard stretch of the sequence, not the fault).
    Judged alone, the unperturbed run "does not recover" from a virtual event at 10 s (its
    hard stretch leaves the pre-onset bound for good); paired with itself it is unaffected.
    The perturbed run's own 10-12 s error ramp counts either way: recovered at 12 s."""
    gt = truth_path()

    def hard(x: float) -> np.ndarray:
        return np.array([0.0, 0.0, 0.05 * max(x - 20.0, 0.0)])

    nominal = record_of(gt, offset_estimate(gt, hard))
    perturbed = record_of(gt, offset_estimate(gt, lambda x: hard(x) + ramp_then_hold(x)))
    (noisy,) = score_events(nominal, gt, [event()], T0)
    assert noisy["rate_reference"] == "pre-onset"
    assert noisy["outcome"] == "does not recover"
    (alone,) = score_events(perturbed, gt, [event()], T0)
    assert alone["outcome"] == "recovered"
    (paired,) = score_events(perturbed, gt, [event()], T0, reference=nominal)
    assert paired["rate_reference"] == "paired"
    assert paired["outcome"] == "recovered"
    assert paired["recovery_time"] == pytest.approx(2.0, abs=0.1)
    assert paired["growth_2s"] == alone["growth_2s"]  # the run's own error: unchanged by pairing
    (itself,) = score_events(nominal, gt, [event()], T0, reference=nominal)
    assert itself["outcome"] == "unaffected"
