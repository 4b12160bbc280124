"""Scoring that cannot be fooled: a run that never initialises is penalised from the
mission start, ATE is also a percentage of the path, and an estimator that diverges while
reporting OK is flagged (and, on request, failed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_env_support import TinySequence

from vio_gym.env import VioEnv
from vio_gym.estimator import Estimate, Status
from vio_gym.estimators import make_estimator
from vio_gym.geometry import inv_T, make_T, so3_exp
from vio_gym.metrics import ate
from vio_gym.run import run_episode
from vio_gym.wrappers.testing import tiny_sequence

SECONDS = 20.0


def twenty_seconds(**rule):
    """20 s of a rig walking straight at 0.5 m/s, 20 Hz frames (small images: scoring, not vision)."""
    return VioEnv(tiny_sequence(frames=int(SECONDS * 20) + 1, width=32, height=24), **rule)


def circle(duration: float = SECONDS) -> VioEnv:
    """A rig walking a 2 m circle at 0.5 m/s (not collinear: the ATE alignment is defined)."""
    return VioEnv(TinySequence(duration=duration))


def penalised(replay: dict, perturbations: list | None = None) -> float:
    """Penalised RMSE of the scripted estimator (a replay of the truth that loses track
    past known bounds, or at scripted times) on 20 s of the circle."""
    from vio_gym.testing.scripted import ScriptedReplay
    from vio_gym.wrappers import perturb

    env = circle()
    if perturbations:
        env = perturb(env, perturbations)
    return run_episode(env, ScriptedReplay(**replay), seed=0).metrics["penalised_rmse"]


#: runs that track (perhaps late, noisily, only for a while, or until a calibration error
#: makes them lose track) with a bounded error
TRACKING = [
    ({}, None),
    ({"position_noise": 0.05}, None),
    ({"position_noise": 0.1}, None),
    ({"init_time": 9.5}, None),
    ({"init_time": 9.5, "position_noise": 0.05}, None),
    ({"failure_time": 2.0}, None),
    ({"failure_time": 10.0, "position_noise": 0.05}, None),
    ({"init_time": 9.5, "failure_time": 10.0}, None),
    ({"init_time": 9.0, "failure_time": 9.5, "position_noise": 0.02}, None),
    ({"failure_time": 5.0, "recover_time": 5.5}, None),
    ({"max_rotation_deg": 0.5, "bias_window": 0.5}, [{"name": "ExtrinsicRotationError", "angle": 1.0}]),
    ({"max_focal_ratio": 0.01, "bias_window": 3.0, "position_noise": 0.03},
     [{"name": "FocalLengthError", "scale": 1.05}]),
]


def test_a_run_that_never_initialises_is_penalised_from_the_mission_start():
    never = run_episode(circle(), make_estimator("gt_replay", init_time=1e6), seed=0)
    m = never.metrics
    assert m["failure_reason"] == "init_timeout" and m["failure_time"] == pytest.approx(10.0)
    assert m["frames_ok"] == 0 and m["coverage"] == 0.0
    # the drift line from t = 0 over all 401 frames, not from the 10 s init timeout
    t = np.arange(401) / 20.0
    assert m["penalised_rmse"] == pytest.approx(math.sqrt(np.mean((0.025 * t) ** 2)), rel=1e-9)
    assert m["penalised_rmse"] == pytest.approx(0.5 / math.sqrt(3.0), rel=0.01)


@pytest.mark.parametrize(("replay", "perturbations"), TRACKING, ids=[str(r) for r in TRACKING])
def test_a_never_initialising_run_scores_worse_than_any_tracking_run(replay, perturbations):
    never = penalised({"init_time": 1e6})
    assert never == pytest.approx(0.5 / math.sqrt(3.0), rel=0.01)
    assert penalised(replay, perturbations) < never


def test_the_data_ending_before_initialisation_is_penalised_too():
    short = circle(5.0)  # shorter than the 10 s init timeout
    result = run_episode(short, make_estimator("gt_replay", init_time=1e6), seed=0)
    assert result.metrics["failure_reason"] == "not_initialized"
    assert result.metrics["penalised_rmse"] == pytest.approx(
        math.sqrt(np.mean((0.025 * np.arange(101) / 20.0) ** 2)), rel=1e-9)


def test_ate_pct_path_is_ate_over_the_path_it_was_measured_on():
    env = circle()
    result = run_episode(env, make_estimator("gt_replay", position_noise=0.03, failure_time=12.0), seed=1)
    m = result.metrics
    gt = env.sequence.ground_truth
    res = ate(gt, result.online, T_B_G=env.sequence.calibration.T_B_G)
    path = gt.path_length(float(res.t[-1])) - gt.path_length(float(res.t[0]))
    assert path == pytest.approx(0.5 * 12.0, rel=0.01)  # walked 0.5 m/s until the loss at 12 s
    assert m["path_length"] == pytest.approx(path, rel=1e-12)
    assert m["ate_pct_path"] == pytest.approx(100.0 * m["ate_rmse"] / path, rel=1e-12)
    assert m["final_ate_pct_path"] == m["ate_pct_path"]  # no final trajectory: the online one


class DriftingReplay:
    """Reports OK with the true attitude and a displacement scaled by ``scale`` (so its
    error grows as ``|scale - 1|`` times the distance travelled), in its own world frame."""

    def __init__(self, scale: float, world_yaw: float = 0.7) -> None:
        self.scale = scale
        self.world = make_T(so3_exp([0.0, 0.0, world_yaw]), [3.0, -2.0, 1.0])

    def bind_ground_truth(self, ground_truth, calibration) -> None:
        self.truth = ground_truth.transform(right=inv_T(calibration.T_B_G))

    def reset(self, calibration, seed=None) -> None:
        self.p0 = None

    def step(self, observation) -> Estimate:
        T = self.truth.interpolate(np.array([float(observation["t"])])).T[0].copy()
        if self.p0 is None:
            self.p0 = T[:3, 3].copy()
        T[:3, 3] = self.p0 + self.scale * (T[:3, 3] - self.p0)
        return Estimate(self.world @ T, Status.OK)

    def close(self) -> None:
        pass


def test_with_the_old_rule_a_silent_divergence_is_flagged_but_not_failed():
    result = run_episode(twenty_seconds(silent_divergence_fails=False), DriftingReplay(scale=1.5), seed=0)
    m = result.metrics
    sd = result.record.silent_divergence
    assert not m["failed"] and m["silent_divergence"] is True and m["diverged"] is True
    assert m["coverage"] == 1.0 and result.record.rule.to_dict()["silent_divergence_fails"] is False
    # error = 0.5 * distance: past 0.3 of the distance at once, past 1 m after 2 m (t = 4 s)
    assert sd.time == pytest.approx(4.05, abs=1e-9) and sd.error == pytest.approx(0.5 * sd.travelled)
    assert m["silent_divergence_time"] == sd.time
    assert result.record.to_dict()["silent_divergence"]["frame_index"] == 81


@pytest.mark.parametrize("scale", [1.0, 1.02, 0.95])
def test_a_tracking_estimator_in_its_own_world_frame_is_not_flagged(scale):
    result = run_episode(twenty_seconds(), DriftingReplay(scale=scale), seed=0)
    assert result.metrics["silent_divergence"] is False and result.record.silent_divergence is None


def test_by_default_a_silent_divergence_ends_the_track():
    env = twenty_seconds()
    result = run_episode(env, DriftingReplay(scale=1.5), seed=0)
    f = result.failure
    assert f.reason == "silent_divergence" and f.time == pytest.approx(4.05, abs=1e-9)
    assert "while reporting OK" in f.detail
    assert result.record.rule.silent_divergence_fails is True
    assert result.metrics["coverage"] == pytest.approx(4.05 / 20.0, rel=0.01)


def test_the_fraction_and_floor_are_configurable():
    lax = run_episode(twenty_seconds(silent_divergence=0.6), DriftingReplay(scale=1.5), seed=0)
    assert lax.metrics["silent_divergence"] is False
    strict = run_episode(twenty_seconds(silent_divergence_min_error=3.0), DriftingReplay(scale=1.5), seed=0)
    assert strict.record.silent_divergence.time == pytest.approx(12.05, abs=1e-9)  # 3 m of error after 6 m


@pytest.mark.slow
def test_msckf_under_textured_occlusion_diverges_silently():
    from vio_gym.env.factory import make_env
    from vio_gym.wrappers import perturb

    # msckf v3 (robust initialiser, FEJ) holds 30 % at d = 5; at 60 % and d = 10 it drifts
    # off (11.5 m on 12 s) while it keeps saying OK, and the failure rule never fires
    env = perturb(make_env("synthetic/tunnel", duration=12.0),
                  [{"name": "Occlusion", "rate": "60 %", "dynamics": 10, "style": "textured"}])
    result = run_episode(env, make_estimator("msckf"), seed=0)
    env.close()
    m = result.metrics
    sd = result.record.silent_divergence
    assert m["silent_divergence"] is True and sd is not None
    assert sd.error > 0.3 * sd.travelled and sd.error > 1.0
    ok_at = result.record.status[result.record.t == sd.time]
    assert ok_at.tolist() == [int(Status.OK)]  # it said OK while this far off
    assert m["ate_pct_path"] == pytest.approx(100.0 * m["ate_rmse"] / m["path_length"], rel=1e-12)
    assert m["ate_pct_path"] > 10.0
    # silent: only the divergence check tells, and it ends the track there
    assert m["failed"] and m["failure_reason"] == "silent_divergence" and m["coverage"] < 1.0


def test_silent_divergence_reaches_the_sweep_table_and_the_report(tmp_path, monkeypatch):
    import os
    from pathlib import Path

    from vio_gym.report.page import write_report
    from vio_gym.report.table import results_table
    from vio_gym.sweep import ResultStore, parse_scenario, run_sweep

    here = str(Path(__file__).resolve().parent)  # run processes import DriftingReplay from here
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]))
    scenario = parse_scenario({
        "name": "silent",
        "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 3.0}}],
        "estimators": [{"name": "test_run_honest_scores:DriftingReplay", "config": {"scale": 3.0},
                        "label": "drifting"}, "gt_replay"],
        "baseline": False,
        "protocols": {"none": {"kind": "list", "runs": [{"label": "plain", "perturbations": []}]}},
    }, allow_import=True)  # the test's own estimator, by import path: the user's explicit permission
    run_sweep(scenario, tmp_path / "out", workers=2, progress=False)
    with ResultStore(tmp_path / "out") as store:
        columns, rows = results_table(store)
        page = write_report(store).read_text()
    by_label = {r["label"]: r for r in rows}
    assert {"silent_divergence", "ate_pct_path"} <= set(columns)
    # the divergence ends its track: failed, and marked diverged in the table
    assert by_label["drifting"]["silent_divergence"] is True and by_label["drifting"]["status"] == "failed"
    assert by_label["drifting"]["diverged"] is True and by_label["gt_replay"]["diverged"] is False
    assert by_label["gt_replay"]["silent_divergence"] is False
    assert by_label["drifting"]["silent_divergence_time"] > 0
    assert "1 silently diverged" in page and "Silent divergence: runs that reported OK while diverging" in page


@pytest.mark.slow
def test_msckf_tracking_cleanly_is_not_flagged():
    from vio_gym.env.factory import make_env
    from vio_gym.geometry import T_from_pq

    env = make_env("synthetic/tunnel", duration=20.0)
    result = run_episode(env, make_estimator("msckf"), seed=0)
    env.close()
    rec = result.record
    assert result.metrics["silent_divergence"] is False and not result.failed
    # its drift since the first OK frame stays a small fraction of the distance travelled
    ok = np.flatnonzero(rec.valid)
    first, last = ok[0], ok[-1]
    assert np.all(np.diff(ok) == 1)  # one tracking segment
    truth = env.unwrapped._truth
    E0, E1 = (T_from_pq(rec.pose[i, :3], rec.pose[i, 3:]) for i in (first, last))
    G0, G1 = (truth.G[rec.frame_index[i]] for i in (first, last))
    drift = np.linalg.norm((inv_T(E0) @ E1)[:3, 3] - (inv_T(G0) @ G1)[:3, 3])
    travelled = truth.path[rec.frame_index[last]] - truth.path[rec.frame_index[first]]
    assert travelled > 10.0 and drift < 0.02 * travelled
