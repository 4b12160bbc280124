"""Failure-aware metrics: coverage, drift penalty, relative RMSE, thresholds, diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _metrics_trajectories import random_rigid, smooth_trajectory

from vio_gym.errors import TrajectoryError
from vio_gym.geometry import make_T
from vio_gym.metrics import (
    ate,
    coverage_ratio,
    failure_threshold,
    penalised_rmse,
    relative_rmse,
    summarize_diagnostics,
)
from vio_gym.metrics.failure import penalised_errors
from vio_gym.trajectory import Trajectory


def line(n=101, rate=10.0, speed=1.0):
    """GT moving 1 m/s along a gently curving path (not collinear: alignable)."""
    t = np.arange(n) / rate
    p = np.stack([speed * t, 0.3 * np.sin(t), 0.1 * np.cos(0.5 * t)], axis=1)
    return Trajectory(t, make_T(np.tile(np.eye(3), (n, 1, 1)), p))


def in_other_frame(tr: Trajectory, seed=3) -> Trajectory:
    R, t, _ = random_rigid(seed)
    return tr.transform(left=make_T(R, t))


def test_truncated_estimate_covers_the_tracked_distance_exactly():
    gt = smooth_trajectory(500, seed=2)
    t_fail = gt.t[300]
    cd = gt.cumulative_distance()
    assert coverage_ratio(gt, t_fail) == pytest.approx(cd[300] / cd[-1], rel=1e-12)
    assert coverage_ratio(gt, None) == 1.0
    assert coverage_ratio(gt, gt.t[0] - 5) == 0.0
    assert coverage_ratio(gt, gt.t[-1] + 5) == 1.0


def test_coverage_interpolates_between_poses_and_honours_start():
    gt = line(11, rate=1.0)           # x = t, y,z small
    cd = gt.cumulative_distance()
    expect = (np.interp(4.5, gt.t, cd) - cd[2]) / (cd[-1] - cd[2])
    assert coverage_ratio(gt, 4.5, t_start=2.0) == pytest.approx(expect, rel=1e-12)


def test_coverage_of_a_standing_robot_is_the_time_fraction():
    t = np.arange(11.0)
    gt = Trajectory(t, np.tile(np.eye(4), (11, 1, 1)))
    assert coverage_ratio(gt, 2.5) == pytest.approx(0.25)


def test_penalty_example_by_hand():
    """Perfect tracking for 5 s, then lost: error grows 0.025 m/s from 0 over 5.1..10 s."""
    gt = line(101, rate=10.0)
    est = in_other_frame(gt).slice(None, 5.0)          # 51 poses, exact up to the frame
    got = penalised_rmse(gt, est, failure_time=5.0)
    tail = 0.025 * 0.1 * np.arange(1, 51)              # tau - t_f = 0.1 .. 5.0 s
    expect = math.sqrt(np.sum(tail**2) / 101)          # 51 zero errors + 50 penalties
    assert got == pytest.approx(expect, rel=1e-9)
    assert expect == pytest.approx(0.0515, abs=1e-4)


def test_penalty_starts_from_the_error_at_the_last_tracked_pose():
    gt = line(101, rate=10.0)
    T = gt.T.copy()
    T[:, 2, 3] += np.where(gt.t > 2.0, 0.4 * (gt.t - 2.0), 0.0)   # drift in z after 2 s
    est = Trajectory(gt.t, T).slice(None, 6.0)
    r = penalised_errors(gt, est, 6.0, align="none")
    assert r.error_at_failure == pytest.approx(0.4 * 4.0)
    np.testing.assert_allclose(r.errors[r.n_tracked:], 1.6 + 0.025 * (gt.t[61:] - 6.0))
    assert r.n_tracked + r.n_penalised == 101
    assert r.rmse == pytest.approx(np.sqrt(np.mean(np.asarray(r.errors) ** 2)))


def test_poses_after_failure_do_not_count_and_frame_times_set_the_sampling():
    gt = line(1001, rate=100.0)                       # dense GT
    est_full = in_other_frame(gt.select(np.arange(0, 1001, 10)))   # 10 Hz estimate
    T = est_full.T.copy()
    T[60:, :3, 3] += 50.0                              # garbage after failure at 5.5 s
    est = Trajectory(est_full.t, T)
    frames = gt.t[::10]
    got = penalised_rmse(gt, est, 5.5, times=frames)
    tail = 0.025 * (frames[frames > 5.5] - 5.5)
    expect = math.sqrt(np.sum(tail**2) / (56 + tail.size))
    assert got == pytest.approx(expect, rel=1e-6, abs=1e-9)


def test_no_failure_gives_plain_ate_and_never_tracked_is_pure_penalty():
    gt = smooth_trajectory(300, seed=5)
    from _metrics_trajectories import perturbed_estimate
    est = perturbed_estimate(gt, 5)
    assert penalised_rmse(gt, est, None) == pytest.approx(ate(gt, est).trans.rmse, rel=1e-12)
    t0 = gt.t[0]
    never = penalised_errors(gt, Trajectory.empty(), failure_time=t0)
    np.testing.assert_allclose(never.errors, 0.025 * (gt.t - t0))  # every sample, from the start


def test_a_run_that_never_tracked_is_penalised_from_the_mission_start():
    gt = line(201)  # 20 s at 10 Hz
    # the rule gave up at the init timeout (10 s): nothing was measured before it either
    never = penalised_errors(gt, Trajectory.empty(), failure_time=10.0, t_start=0.0)
    assert never.penalty_start == 0.0 and never.n_tracked == 0 and never.n_penalised == 201
    np.testing.assert_allclose(never.errors, 0.025 * gt.t)
    assert never.rmse == pytest.approx(0.5 / math.sqrt(3.0), rel=0.01)  # not the 0.145 m of 10 s


def test_estimate_in_another_clock_is_an_error_not_a_penalty():
    gt = line(101)
    est = Trajectory(gt.t + 1e6, gt.T)
    with pytest.raises(TrajectoryError):
        penalised_rmse(gt, est, failure_time=1e6 + 5)


def test_relative_rmse():
    assert relative_rmse(0.3, 0.1) == pytest.approx(3.0)
    assert relative_rmse(0.0, 0.0) == 1.0
    assert relative_rmse(1.0, 0.0) == math.inf
    assert math.isnan(relative_rmse(float("nan"), 1.0))


# Paper levels for accelerometer bias: 10^x, x in {-2.0, -1.6, ..., 2.0}, nominal x = 0.
X = np.round(np.arange(-2.0, 2.01, 0.4), 1)


def test_threshold_first_failure_on_each_side_with_brackets():
    failed = (X >= 0.8) | (X <= -2.0)
    th = failure_threshold(X, failed, nominal=0.0)
    assert th.upper == 0.8 and th.upper_bracket == (0.4, 0.8)
    assert th.lower == -2.0 and th.lower_bracket == (-1.6, -2.0)
    assert th.nearest == 0.8 and not th.nominal_failed


def test_threshold_by_relative_rmse_factor_and_no_failure_side():
    rel = np.where(X > 0, 1 + 3 * X, 1.0)             # 1.0, ..., 2.2, 3.4 at x = 0.4, 0.8
    th = failure_threshold(X, np.zeros(X.size, bool), 0.0, relative_rmse=rel, factor=3.0)
    assert th.upper == 0.8 and th.upper_bracket == (0.4, 0.8)
    assert th.lower is None and th.lower_bracket == (-2.0, None)


def test_threshold_over_seeds_and_failing_nominal():
    levels = np.repeat([0.0, 0.4, 0.8, 1.2], 3)
    failed = np.array([0, 0, 0, 0, 1, 0, 1, 1, 0, 1, 1, 1], bool)
    assert failure_threshold(levels, failed, 0.0).upper == 0.4
    assert failure_threshold(levels, failed, 0.0, aggregate="majority").upper == 0.8
    assert failure_threshold(levels, failed, 0.0, aggregate="all").upper == 1.2
    th = failure_threshold([0.0, 1.0], [True, False], 0.0)
    assert th.nominal_failed and th.upper == 0.0 and th.lower == 0.0


def test_threshold_rejects_mismatched_inputs():
    with pytest.raises(TrajectoryError):
        failure_threshold([0, 1, 2], [False, True], 0)
    with pytest.raises(TrajectoryError):
        failure_threshold([0, 1], [False, True], 0, factor=2.0)


def test_summarize_diagnostics_counts_rank_loss_conditioning_and_indefinite_hessians():
    steps = [
        None,
        {"info_rank": 15, "info_dim": 15, "jacobian_cond": 1e3, "hessian_min_eig": 1e-3},
        {"info_rank": 13, "info_dim": 15, "jacobian_cond": 1e9, "hessian_min_eig": -2e-4},
        {},
        {"info_rank": 14, "info_dim": 15, "jacobian_cond": float("inf")},
    ]
    s = summarize_diagnostics(steps)
    assert s["n_steps"] == 5 and s["n_reported"] == 3
    assert s["rank_deficient_steps"] == 2 and s["first_rank_deficient_step"] == 2
    assert s["min_rank"] == 13 and s["info_dim"] == 15
    assert s["worst_condition"] == math.inf
    assert s["indefinite_hessians"] == 1 and s["min_hessian_eig"] == -2e-4
    empty = summarize_diagnostics([])
    assert empty["n_reported"] == 0 and empty["worst_condition"] is None
