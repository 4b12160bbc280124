"""Issue 27, a run's score: divergence ends the track, a track that never holds is no
track, and a partial final trajectory is scored with its span (scripted estimators, exact)."""

from __future__ import annotations

import numpy as np
import pytest
from test_env_support import TinySequence

from vio_gym.env import VioEnv
from vio_gym.estimator import Estimate, Status
from vio_gym.estimators import make_estimator
from vio_gym.geometry import inv_T
from vio_gym.run import run_episode
from vio_gym.trajectory import Trajectory
from vio_gym.wrappers.testing import tiny_sequence


def twenty_seconds(**rule) -> VioEnv:
    """20 s of a rig walking straight at 0.5 m/s, 20 Hz frames."""
    return VioEnv(tiny_sequence(frames=401, width=32, height=24), **rule)


class Replay:
    """The truth (body poses) at each frame, OK where ``ok(k)`` (k: frame count), else
    LOST/NOT_INITIALIZED alternately; ``frozen``: every OK pose is the first OK pose;
    ``final``: the frames (indices into the OK poses) its final trajectory keeps."""

    def __init__(self, ok=lambda k: True, frozen: bool = False, final: slice | None = None) -> None:
        self.ok, self.frozen, self.final = ok, frozen, final

    def bind_ground_truth(self, ground_truth, calibration) -> None:
        self.truth = ground_truth.transform(right=inv_T(calibration.T_B_G))

    def reset(self, calibration, seed=None) -> None:
        self.k, self.first, self.t, self.T = 0, None, [], []

    def step(self, observation) -> Estimate:
        k, self.k = self.k, self.k + 1
        if not self.ok(k):
            return Estimate.lost() if k % 2 else Estimate.not_initialized()
        T = self.truth.interpolate(np.array([float(observation["t"])])).T[0]
        if self.frozen:
            self.first = T if self.first is None else self.first
            T = self.first
        self.t.append(float(observation["t"]))
        self.T.append(T)
        return Estimate(T, Status.OK)

    def final_trajectory(self):
        if self.final is None:
            return None
        return Trajectory(np.array(self.t)[self.final], np.array(self.T)[self.final])

    def close(self) -> None:
        pass


def never_initialised() -> dict:
    return run_episode(twenty_seconds(), make_estimator("gt_replay", init_time=100.0), seed=0).metrics


def test_cycling_ok_lost_not_initialised_never_holds_a_track():
    # OK every third frame (never two OK in a row), LOST / NOT_INITIALIZED between
    res = run_episode(twenty_seconds(), Replay(ok=lambda k: k % 3 == 0), seed=0)
    m = res.metrics
    assert m["failed"] and m["failure_reason"] == "init_timeout" and m["track_held"] is False
    assert m["frames_ok"] > 60 and "no track held" in res.failure.detail
    assert m["coverage"] == 0.0
    # scored as the run that never initialised: penalised from the mission start
    assert m["penalised_rmse"] == pytest.approx(never_initialised()["penalised_rmse"], rel=1e-12)


def test_ok_poses_standing_still_while_the_truth_moves_are_no_track():
    m = run_episode(twenty_seconds(), Replay(frozen=True), seed=0).metrics
    # its track never held; the silent-divergence test ends it after 1 m of error
    assert m["failed"] and m["track_held"] is False and m["coverage"] == 0.0
    assert m["failure_reason"] == "silent_divergence" and m["diverged"] is True
    held = run_episode(twenty_seconds(silent_divergence_fails=False), Replay(frozen=True), seed=0).metrics
    assert held["failure_reason"] == "init_timeout" and held["coverage"] == 0.0
    assert m["penalised_rmse"] == pytest.approx(never_initialised()["penalised_rmse"], rel=1e-12)


def test_the_old_rule_is_reachable_hold_frames_1():
    res = run_episode(twenty_seconds(hold_frames=1), Replay(ok=lambda k: k % 3 == 0), seed=0)
    assert not res.failed and res.metrics["coverage"] == 1.0
    assert res.record.rule.to_dict()["hold_frames"] == 1.0


def test_a_track_that_holds_after_a_lost_stretch_recovers():
    # lost for 0.5 s from frame 100, then tracking again: a held track, no failure
    res = run_episode(twenty_seconds(), Replay(ok=lambda k: not 100 <= k < 110), seed=0)
    assert not res.failed and res.metrics["track_held"] is True and res.metrics["coverage"] == 1.0


def test_single_ok_frames_after_a_loss_do_not_end_the_lost_stretch():
    # tracks 5 s, then OK only every other frame: lost 1 s after the first invalid frame
    res = run_episode(twenty_seconds(), Replay(ok=lambda k: k < 100 or k % 2 == 0), seed=0)
    assert res.failed and res.failure.reason == "lost"
    t0 = res.metrics["mission_start"]
    assert res.failure.time - t0 == pytest.approx(101 * 0.05 + 1.0, abs=1e-9)
    assert 0.2 < res.metrics["coverage"] < 0.35


def test_partial_final_trajectory_is_scored_with_its_span():
    full = run_episode(VioEnv(TinySequence(duration=20.0)), Replay(final=slice(None)), seed=0).metrics
    n = full["frames"]
    assert full["final_partial"] is False and full["final_span_coverage"] == pytest.approx(1.0)
    assert full["final_poses"] == n and full["final_pose_fraction"] == 1.0
    assert full["final_penalised_rmse"] == pytest.approx(full["final_ate_rmse"], abs=1e-9)
    res = run_episode(VioEnv(TinySequence(duration=20.0)), Replay(final=slice(-5, None)), seed=0)
    m = res.metrics
    assert m["final_partial"] is True and m["final_poses"] == 5
    assert m["final_pose_fraction"] == pytest.approx(5 / n)
    assert m["final_span_coverage"] == pytest.approx(4 / (n - 1), rel=1e-3)
    assert m["final_span_end"] == pytest.approx(m["mission_end"])
    assert m["final_ate_rmse"] < 1e-6  # exact over its 5 poses...
    # ... and charged 0.025 m/s for the 19.8 s it does not cover
    assert 0.1 < m["final_penalised_rmse"] < 0.3
    assert any("covers 5 poses" in n for n in res.notes)
    # a late start is no partial map: the span is measured on what the run tracked
    late = run_episode(VioEnv(TinySequence(duration=20.0)), Replay(ok=lambda k: k >= 60, final=slice(None)),
                       seed=0).metrics
    assert not late["failed"] and late["final_partial"] is False
    assert late["final_penalised_rmse"] == pytest.approx(late["final_ate_rmse"], abs=1e-9)


def test_the_narrow_table_shows_a_partial_final_with_its_span():
    from vio_gym.report.table import format_narrow

    row = {"run_id": "r1", "status": "ok", "final_ate_rmse": 0.499, "final_partial": True,
           "final_poses": 5, "final_span_coverage": 0.03, "final_penalised_rmse": 2.5,
           "diverged": True}
    text = format_narrow(["run_id", "status", "final_ate_rmse", "diverged"], [row])
    assert "0.499 (5 poses, 3 % of path; pen. 2.5)" in text and "DIVERGED" in text
    full = dict(row, final_partial=False, diverged=False)
    text = format_narrow(["run_id", "status", "final_ate_rmse", "diverged"], [full])
    assert "poses" not in text and "DIVERGED" not in text


def test_the_occlusion_heatmap_marks_diverged_cells():
    from vio_gym.report import analysis
    from vio_gym.report.figures import heatmap_figure_of

    def cell(p, d, **kw):
        return {"run_id": f"r{p}-{d}", "label": "msckf", "sequence": "synthetic/tunnel", "protocol": "occ",
                "parameter": None, "level": None, "seed": 0, "status": "ok", "penalised_rmse": 0.1,
                "ate_rmse": 0.1, "coverage": 1.0, "frames_ok": 10, "axes": {"rate": p, "dynamics": d}, **kw}

    rows = [cell(30, 5), cell(60, 5, status="failed", reason="silent_divergence: error 9.9 m", diverged=True,
                              silent_divergence=True, coverage=0.4)]
    (hm,) = analysis.heatmaps(rows, "occ", "penalised_rmse", [("rate", [30, 60]), ("dynamics", [5])])
    assert hm.silent.tolist() == [[0], [1]]
    ax = next(a for a in heatmap_figure_of([hm], metric="penalised_rmse").axes if a.images)
    texts = [t.get_text() for t in ax.texts if t.get_gid() == "cell"]
    assert any("⚠ 1/1 diverged" in t for t in texts) and not any("diverged" in t for t in texts[:1])
    assert sum(p.get_gid() == "silent-cell" for p in ax.patches) == 1
    assert sum(p.get_gid() == "failed-cell" for p in ax.patches) == 1
