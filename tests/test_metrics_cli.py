"""``vio-gym eval``: evo_ape's numbers and layout, every format, exit code 2 on bad input."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from _metrics_trajectories import (
    perturbed_estimate,
    run_evo,
    smooth_trajectory,
    write_euroc,
    write_kitti,
    write_ros1_bag,
)

from vio_gym.cli import main
from vio_gym.metrics import ate
from vio_gym.trajectory import Trajectory


@pytest.fixture
def files(tmp_path):
    gt = smooth_trajectory(400, seed=21)
    est = perturbed_estimate(gt, 21, scale=0.8)
    gt.to_tum(tmp_path / "gt.txt")
    est.to_tum(tmp_path / "est.txt")
    return tmp_path / "gt.txt", tmp_path / "est.txt", gt, est


def stats_of(text: str) -> dict[str, float]:
    return {k: float(v) for k, v in re.findall(r"^\s*(\w+)\t([-\d.e+]+)$", text, re.M)}


def run_cli(capsys, *argv):
    code = main(["eval", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("align,evo_flags", [("se3", ["-a"]), ("sim3", ["-as"])])
def test_eval_prints_what_evo_ape_prints(capsys, files, align, evo_flags):
    gt_f, est_f, *_ = files
    code, out, _ = run_cli(capsys, gt_f, est_f, "--align", align)
    assert code == 0
    assert out.count("rmse") == 1
    ref = run_evo("evo_ape", "tum", gt_f, est_f, *evo_flags, home=gt_f.parent)
    theirs = stats_of(ref)
    ours = stats_of(out)
    for k in ("max", "mean", "median", "min", "rmse", "sse", "std"):
        assert ours[k] == theirs[k], k                    # same 6-decimal text
    assert ref.splitlines()[:2] == out.splitlines()[:2]  # title and alignment lines


def test_eval_json_and_rotation_and_rpe(capsys, files):
    gt_f, est_f, gt, est = files
    code, out, _ = run_cli(capsys, gt_f, est_f, "--align", "sim3", "--json")
    d = json.loads(out)
    assert d["trans"]["rmse"] == pytest.approx(ate(gt, est, align="sim3").trans.rmse, rel=1e-6)
    code, out, _ = run_cli(capsys, gt_f, est_f, "--relation", "rot")
    assert code == 0 and "rotation angle in degrees" in out
    code, out, _ = run_cli(capsys, gt_f, est_f, "--rpe", "2", "--delta-unit", "m")
    assert code == 0 and out.startswith("RPE for delta = 2 (m)")


def test_eval_plot_is_written(capsys, files, tmp_path):
    gt_f, est_f, *_ = files
    png = tmp_path / "ate.png"
    assert run_cli(capsys, gt_f, est_f, "--plot", png)[0] == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a folder vio-gym may not make (outside the current one) fails before any output
    code, out, err = run_cli(capsys, gt_f, est_f, "--plot", tmp_path / "missing" / "ate.png")
    assert code == 2 and out == "" and err.count("\n") == 1 and "--plot" in err


def test_eval_reads_euroc_ground_truth_against_tum(capsys, files, tmp_path):
    _, est_f, gt, est = files
    csv = tmp_path / "data.csv"
    write_euroc(csv, gt)
    code, out, _ = run_cli(capsys, csv, est_f, "--align", "sim3")
    assert code == 0
    assert stats_of(out)["rmse"] == pytest.approx(ate(gt, est, align="sim3").trans.rmse,
                                                  abs=2e-6)


def test_eval_pairs_kitti_by_index(capsys, tmp_path):
    gt = smooth_trajectory(100, seed=2)
    T = gt.T.copy()
    T[:, :3, 3] += np.random.default_rng(0).normal(0, 0.01, (100, 3))
    write_kitti(tmp_path / "gt.txt", gt)
    write_kitti(tmp_path / "est.txt", Trajectory(gt.t, T))
    code, out, _ = run_cli(capsys, tmp_path / "gt.txt", tmp_path / "est.txt")
    assert code == 0 and "pairs\t100" in out
    write_kitti(tmp_path / "short.txt", gt.select(np.arange(90)))
    code, _, err = run_cli(capsys, tmp_path / "gt.txt", tmp_path / "short.txt")
    assert code == 2 and "pair by index" in err


def test_eval_bag_topic(capsys, tmp_path, files):
    _, est_f, gt, est = files
    bag = tmp_path / "gt.bag"
    write_ros1_bag(bag, gt)
    code, out, _ = run_cli(capsys, f"{bag}:/odom", est_f)
    assert code == 0
    assert stats_of(out)["rmse"] == pytest.approx(ate(gt, est).trans.rmse, abs=2e-6)
    code, _, err = run_cli(capsys, f"{bag}:/missing", est_f)
    assert code == 2 and "/missing" in err


def test_eval_bad_input_is_one_line_and_exit_2(capsys, tmp_path, files):
    gt_f, *_ = files
    bad = tmp_path / "bad.txt"
    bad.write_text("1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    code, out, err = run_cli(capsys, gt_f, bad)
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0 and f"{bad}:2:" in err
    far = tmp_path / "far.txt"
    g = smooth_trajectory(50, seed=1, t0=9e5)
    g.to_tum(far)
    code, _, err = run_cli(capsys, gt_f, far)
    assert code == 2 and "no estimate pose matches" in err and str(far) in err


def test_plot_type_matplotlib_cannot_write_fails_before_any_output(files, tmp_path, capsys):
    gt, est = files[:2]
    assert main(["eval", str(gt), str(est), "--plot", str(tmp_path / "fig.xyz")]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "--plot" in cap.err and "png" in cap.err
    assert not (tmp_path / "fig.xyz").exists()


def run_cli_or_exit(capsys, *argv):
    """Like run_cli, also for argparse's refusals (SystemExit)."""
    try:
        code = main(["eval", *map(str, argv)])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("opts,says", [
    (["--rpe", "inf"], "--rpe: must be a finite number > 0, got 'inf'"),
    (["--rpe", "inf", "--delta-unit", "frames"], "--rpe: must be a finite number > 0"),  # was OverflowError
    (["--rpe", "nan", "--delta-unit", "frames"], "--rpe: must be a finite number > 0"),
    (["--rpe", "1e400"], "--rpe: must be a finite number > 0"),
    (["--rpe", "-2"], "--rpe: must be a finite number > 0"),
    (["--rpe", "0"], "--rpe: must be a finite number > 0"),
    (["--rpe", "two"], "--rpe: expected a number, got 'two'"),
    (["--rpe", "1.5", "--delta-unit", "frames"], "--rpe: a window in frames is a whole number"),
    (["--n-align", "0"], "--n-align: must be >= 1"),
    (["--n-align", "2.5"], "--n-align: expected a whole number"),
    (["--max-diff", "-0.1"], "--max-diff: must be a finite number >= 0"),
    (["--max-diff", "inf"], "--max-diff: must be a finite number >= 0"),
    (["--interpolate", "--max-gap", "nan"], "--max-gap: must be a finite number >= 0"),
    (["--offset=-inf"], "--offset: must be a finite number"),
    (["--offset", "nan"], "--offset: must be a finite number"),
    (["--all-pairs"], "--all-pairs: needs --rpe DELTA"),
    (["--delta-unit", "frames"], "--delta-unit: needs --rpe DELTA"),
    (["--max-gap", "2"], "--max-gap: needs --interpolate"),
    (["--interpolate", "--max-diff", "0.02"], "--max-diff: would be ignored with --interpolate"),
    (["--align", "se4"], "--align: invalid choice"),
])
def test_every_bad_option_is_one_line_exit_2_before_any_file_is_read(capsys, tmp_path, opts, says):
    missing = tmp_path / "not_there.txt"  # reading it would be another error: options go first
    code, out, err = run_cli_or_exit(capsys, missing, missing, *opts)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("vio-gym: error: ") and says in err, err
    assert "Traceback" not in err and "not_there" not in err


def test_the_options_that_need_another_work_with_it(capsys, files):
    gt_f, est_f, *_ = files
    for opts in (["--rpe", "1", "--delta-unit", "frames", "--all-pairs"], ["--rpe", "2.5", "--delta-unit", "s"],
                 ["--interpolate", "--max-gap", "0.5"], ["--max-diff", "0.02"], ["--n-align", "50"],
                 ["--rpe", "3"]):
        code, out, err = run_cli_or_exit(capsys, gt_f, est_f, *opts)
        assert code == 0, (opts, err)
        assert out.count("rmse") == 1


def test_a_tum_file_stamped_0_1_2_is_not_taken_for_kitti(capsys, tmp_path):
    gt = smooth_trajectory(60, rate=1.0, seed=4, t0=0.0)  # stamps 0, 1, 2, ... as KITTI's
    assert np.array_equal(gt.t, np.arange(60.0))
    gt.to_tum(tmp_path / "gt.txt")
    gt.select(np.arange(0, 60, 2)).to_tum(tmp_path / "est.txt")  # 30 poses: not by index
    code, out, err = run_cli_or_exit(capsys, tmp_path / "gt.txt", tmp_path / "est.txt")
    assert code == 0, err
    assert "pairs\t30" in out and stats_of(out)["rmse"] < 1e-6
