"""Ground truth at any rate: scored by interpolation where it has no sample at the frames.

CERBERUS's ground truth is a TUM file at the LiDAR point-cloud times, 10 Hz and off the
20 Hz camera frames. Scoring must give the same ATE as against frame-aligned ground
truth (to 1 %), by default, in ``run_episode``, ``vio-gym run``, sweeps and searches;
where ground truth and frames share stamps (the synthetic tunnel, EuRoC) nothing changes.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.cli import main
from vio_gym.data.memory import ArraySequence
from vio_gym.env import VioEnv
from vio_gym.errors import ScenarioError, TrajectoryError
from vio_gym.estimator import Estimate
from vio_gym.geometry import make_T
from vio_gym.metrics import GroundTruthAssociation, ate
from vio_gym.run import run_episode
from vio_gym.sweep import RunSpec
from vio_gym.sweep.scenario import parse_scenario
from vio_gym.trajectory import Trajectory

LIDAR = {"gt_rate": 10, "gt_offset": 0.025}  # CERBERUS-like: 10 Hz, 25 ms off the frames


def walk(t: np.ndarray) -> np.ndarray:
    """A legged walk: forward at 0.8 m/s, a slow sway, a 2 Hz gait bob of 2 cm, yawing."""
    t = np.asarray(t, dtype=np.float64)
    p = np.stack([0.8 * t, 0.3 * np.sin(0.5 * t), 0.02 * np.sin(2 * np.pi * 2.0 * t)], axis=1)
    R = Rotation.from_euler("zyx", np.stack([0.1 * t, 0.02 * np.sin(4 * np.pi * t), 0 * t], axis=1)).as_matrix()
    return make_T(R, p)


def memory_sequence(gt_times: np.ndarray, duration: float = 10.0) -> ArraySequence:
    ft = np.arange(int(duration * 20) + 1) / 20.0
    cam = CameraCalibration(32, 24, (30.0, 30.0, 16.0, 12.0), name="cam0")
    cal = Calibration(cameras=(cam, cam.replace(T_B_C=make_T(np.eye(3), [0.1, 0, 0]), name="cam1")))
    frames = np.zeros((ft.size, 2, 24, 32), dtype=np.uint8)
    imu_t = np.arange(int(duration * 200) + 1) / 200.0
    imu = np.c_[imu_t, np.zeros((imu_t.size, 6))]
    return ArraySequence(ft, frames, imu, cal, Trajectory(gt_times, walk(gt_times)), id="memory/walk")


class DriftingWalker:
    """An agent that knows the walk (not the ground-truth samples) and drifts away from it:
    a scale error of 3 % and a slow lateral drift, as a miscalibrated VIO would."""

    def reset(self, calibration, seed=None):
        pass

    def step(self, obs):
        t = float(obs["t"])
        T = walk(np.array([t]))[0]
        T[:3, 3] = T[:3, 3] * 1.03 + [0.0, 0.01 * t * t, 0.0]
        return Estimate(T)

    def close(self):
        pass


def score(seq, **kw):
    return run_episode(VioEnv(seq), DriftingWalker(), seed=0, **kw)


# -- the choice -------------------------------------------------------------------------------
def test_auto_interpolates_only_ground_truth_off_the_frames():
    frames = np.arange(201) / 20.0
    auto = GroundTruthAssociation()
    assert not auto.interpolates(np.arange(2001) / 200.0, frames)  # synthetic tunnel: 200 Hz on the grid
    ns = 1403715273262142976 + np.arange(95) * 50_000_000
    assert not auto.interpolates(ns / 1e9, ns / 1e9)  # EuRoC: ground truth at the camera stamps
    assert auto.interpolates(0.025 + np.arange(100) / 10.0, frames)  # CERBERUS: LiDAR times
    assert auto.interpolates(np.arange(101) / 10.0, frames)  # 10 Hz on the grid: every other frame
    assert GroundTruthAssociation("interpolate").interpolates(frames, frames)
    assert not GroundTruthAssociation("nearest").interpolates(0.025 + np.arange(100) / 10.0, frames)
    assert auto.ate_options(0.025 + np.arange(100) / 10.0, frames) == {"interpolate": True, "max_gap": 1.0}
    for bad, field in (({"mode": "linear"}, "ground_truth.mode"), ({"max_gap": -1}, "ground_truth.max_gap"),
                       ({"max_gap": float("nan")}, "ground_truth.max_gap"), ({"gap": 1}, "ground_truth")):
        with pytest.raises(TrajectoryError) as exc:
            GroundTruthAssociation.from_any(bad)
        assert exc.value.field == field


LIDAR_TIMES = -0.075 + np.arange(103) / 10.0  # the LiDAR runs before and after the cameras


def test_lidar_timed_ground_truth_scores_as_frame_aligned_ground_truth():
    aligned = score(memory_sequence(np.arange(201) / 20.0))
    lidar = score(memory_sequence(LIDAR_TIMES))
    for key in ("ate_rmse", "penalised_rmse", "final_ate_rmse"):
        assert aligned.metrics[key] > 0.02  # the walker's own error, not the interpolation's
        assert lidar.metrics[key] == pytest.approx(aligned.metrics[key], rel=0.01), key
    assert lidar.metrics["coverage"] == aligned.metrics["coverage"] == 1.0
    assert aligned.metrics["gt_association"] == "nearest" and not aligned.metrics["gt_interpolated"]
    assert lidar.metrics["gt_association"] == "interpolate" and lidar.metrics["gt_interpolated"]
    assert lidar.metrics["gt_max_gap"] == 1.0
    # the old behaviour, on request: nothing pairs, and the note says why
    nearest = score(memory_sequence(LIDAR_TIMES), ground_truth="nearest")
    assert np.isnan(nearest.metrics["ate_rmse"]) and not nearest.metrics["gt_interpolated"]
    assert any("sampled at other instants" in n for n in nearest.notes)


def test_interpolation_never_bridges_a_gap_longer_than_the_bound():
    gt_t = 0.025 + np.arange(100) / 10.0
    holed = gt_t[(gt_t < 4.0) | (gt_t > 6.5)]  # a 2.6 s LiDAR dropout
    seq = memory_sequence(holed)
    est = Trajectory(seq.frame_times, walk(seq.frame_times))
    inside_hole = np.count_nonzero((seq.frame_times > holed[holed < 4.0][-1]) & (seq.frame_times < holed[holed > 6.5][0]))
    full = ate(seq.ground_truth, est, interpolate=True, max_gap=5.0)
    bounded = ate(seq.ground_truth, est, interpolate=True)
    assert full.n_pairs - bounded.n_pairs == inside_hole > 40
    res = score(seq, ground_truth={"max_gap": 3.0})
    assert res.metrics["gt_max_gap"] == 3.0


def test_shared_stamps_keep_nearest_association_bit_for_bit():
    seq = memory_sequence(np.arange(201) / 20.0)
    default = score(seq)
    explicit = score(seq, ground_truth="nearest")
    assert default.metrics["ate_rmse"] == explicit.metrics["ate_rmse"]
    assert default.metrics["penalised_rmse"] == explicit.metrics["penalised_rmse"]


def test_scenario_and_run_spec_carry_the_choice():
    base = {"sequences": ["synthetic/tunnel"], "estimators": ["gt_replay"], "baseline": True,
            "protocols": {"none": {"kind": "list", "runs": [{"label": "nominal", "perturbations": []}]}}}
    plain = parse_scenario(base).expand()
    assert all("ground_truth" not in s.to_dict() for s in plain)  # ids of existing runs unchanged
    chosen = parse_scenario({**base, "ground_truth": {"mode": "interpolate", "max_gap": 0.5}}).expand()
    assert {s.run_id for s in chosen}.isdisjoint({s.run_id for s in plain})
    assert dict(chosen[0].ground_truth) == {"mode": "interpolate", "max_gap": 0.5}
    assert RunSpec.from_dict(chosen[0].to_dict()) == chosen[0]
    for bad, key in (({"mode": "spline"}, "ground_truth.mode"), ({"max_gap": 0}, "ground_truth.max_gap"),
                     ({"gap": 1}, "ground_truth")):
        with pytest.raises(ScenarioError) as exc:
            parse_scenario({**base, "ground_truth": bad})
        assert key in str(exc.value)


def test_cli_options_are_checked_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "saved"
    assert main(["run", "gt_replay", "synthetic/tunnel", "--gt-max-gap", "-1", "--save", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--gt-max-gap" in err and err.count("\n") == 1 and not out.exists()


# -- the real thing: msckf on the tunnel, through the CLI, a sweep and a search ---------------------
SLOW_OPTIONS = {"duration": 15.0}


#: what scoring against 10 Hz truth may add to an ATE: the RMS of linear interpolation of the
#: gait between 10 Hz samples (test_linear_interpolation_of_lidar_rate_truth_on_the_gait_is_
#: millimetric: 1.4 mm measured, < 2 mm asserted). |RMSE(a) - RMSE(b)| <= RMS(a - b), so the
#: two ATEs agree to this much; a wrong association (nearest sample, 25-75 ms off at ~0.75 m/s)
#: is centimetres off. A relative bound would depend on the estimator's own error (msckf v4's
#: 15 s ATE is small enough that the 1.4 mm floor is ~3 % of it).
GT_FLOOR = 0.002


def _agree(lidar: float, aligned: float) -> bool:
    assert np.isfinite(lidar) and np.isfinite(aligned) and aligned > 0.001
    return abs(lidar - aligned) <= GT_FLOOR


@pytest.mark.slow
def test_vio_gym_run_scores_lidar_timed_ground_truth_like_aligned(tmp_path, capsys):
    got = {}
    for name, opts in (("aligned", {}), ("lidar", LIDAR)):
        args = ["run", "msckf", "synthetic/tunnel", "--save", str(tmp_path / name)]
        for k, v in {**SLOW_OPTIONS, **opts}.items():
            args += ["-o", f"{k}={v}"]
        assert main(args) == 0
        out = capsys.readouterr().out
        assert "ATE        n/a" not in out
        got[name] = json.loads((tmp_path / name / "result.json").read_text())["metrics"]
    assert "interpolated" in out
    assert got["lidar"]["gt_interpolated"] and not got["aligned"]["gt_interpolated"]
    for key in ("ate_rmse", "penalised_rmse"):
        assert _agree(got["lidar"][key], got["aligned"][key]), (key, got["lidar"][key], got["aligned"][key])


@pytest.mark.slow
def test_a_sweep_scores_lidar_timed_ground_truth_like_aligned(tmp_path):
    from vio_gym.sweep import ResultStore

    scenario = tmp_path / "lidar.yaml"
    scenario.write_text(yaml.safe_dump({
        "name": "lidar", "sequences": [{"id": "synthetic/tunnel", "options": SLOW_OPTIONS},
                                       {"id": "synthetic/tunnel", "options": {**SLOW_OPTIONS, **LIDAR}}],
        "estimators": ["msckf"], "baseline": True,
        "protocols": {"none": {"kind": "list", "runs": [{"label": "nominal", "perturbations": []}]}}}))
    assert main(["sweep", str(scenario), "--out", str(tmp_path / "res"), "--workers", "2", "--quiet"]) == 0
    with ResultStore(tmp_path / "res") as store:
        recs = {("gt_rate" in r.spec.sequence_options): r for r in store.records()}
    assert {r.status for r in recs.values()} == {"ok"}
    assert recs[True].metrics["gt_interpolated"] == 1.0 and recs[False].metrics["gt_interpolated"] == 0.0
    lidar, aligned = recs[True].metrics["ate_rmse"], recs[False].metrics["ate_rmse"]
    assert _agree(lidar, aligned), (lidar, aligned)


@pytest.mark.slow
def test_a_search_scores_lidar_timed_ground_truth_like_aligned(tmp_path, capsys):
    from vio_gym.sweep import ResultStore

    ate_of = {}
    for name, opts in (("aligned", {}), ("lidar", LIDAR)):
        out = tmp_path / name
        args = ["search", "threshold", "--estimator", "msckf", "--axis", "FocalLengthError.scale",
                "--limit", "1.1", "--max-rmse", "0.0001", "--out", str(out)]  # the identity already "fails"
        for k, v in {**SLOW_OPTIONS, **opts}.items():
            args += ["-o", f"{k}={v}"]
        assert main(args) == 0
        capsys.readouterr()
        with ResultStore(out) as store:
            (rec,) = store.records()
        ate_of[name] = rec.metrics["ate_rmse"]
    assert _agree(ate_of["lidar"], ate_of["aligned"]), ate_of


def test_linear_interpolation_of_lidar_rate_truth_on_the_gait_is_millimetric():
    """The floor of the agreement above: the tunnel's legged gait (2 cm bob at ~2 Hz) between
    10 Hz samples, interpolated linearly (with slerp), against the true poses at the frames."""
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=20.0, **LIDAR)
    gt = seq.ground_truth
    ft = seq.frame_times[(seq.frame_times >= gt.t[0]) & (seq.frame_times <= gt.t[-1])]
    err = np.linalg.norm(gt.interpolate(ft).positions - seq.pose(ft)[:, :3, 3], axis=1)
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert 0.0005 < rms < 0.002 and err.max() < 0.003  # measured: 1.4 mm RMS, 2.7 mm at most
