"""The trajectory reader's and the statistics' fast paths give what the slow ones gave."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vio_gym.errors import TrajectoryError
from vio_gym.metrics.statistics import ErrorStats
from vio_gym.trajectory_formats import read_trajectory


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 11, 1000, 1001])
def test_the_median_is_numpys_to_the_bit(n):
    rng = np.random.default_rng(n)
    for _ in range(30):
        e = rng.exponential(size=n) * rng.uniform(1e-3, 1e3)
        assert ErrorStats.of(e).median == float(np.median(e))
    assert np.isnan(ErrorStats.of(np.array([1.0, np.nan, 2.0])).median)


def _tum_lines(n, t0=100.0):
    return [f"{t0 + 0.1 * k:.6f} {k * 0.01:.4f} 0 0 0 0 0 1" for k in range(n)]


def test_a_comment_or_blank_line_among_the_poses_keeps_every_pose_and_line_number(tmp_path):
    lines = ["# timestamp tx ty tz qx qy qz qw", *_tum_lines(3), "", "# a comment", *_tum_lines(3, 200.0)]
    f = tmp_path / "t.txt"
    f.write_text("\n".join(lines) + "\n")
    tr = read_trajectory(f)
    assert len(tr) == 6 and tr.t[3] == pytest.approx(200.0)
    bad = lines.copy()
    bad[7] = "200.1 0 0 x 0 0 0 1"  # line 8 of the file
    f.write_text("\n".join(bad) + "\n")
    with pytest.raises(TrajectoryError, match=r"t\.txt:8: not a number"):
        read_trajectory(f)


def test_a_clean_file_and_the_same_with_a_comment_read_alike(tmp_path):
    rows = _tum_lines(500)
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("\n".join(rows) + "\n")
    b.write_text("\n".join(rows[:250] + ["% comment"] + rows[250:]) + "\n")
    ta, tb = read_trajectory(a), read_trajectory(b)
    assert np.array_equal(ta.t, tb.t) and np.array_equal(ta.T, tb.T)


def test_nanosecond_stamps_are_told_from_the_whole_column(tmp_path):
    rows = [f"{1403636579763555584 + 50_000_000 * k},{k * 0.01},0,0,1,0,0,0" for k in range(100)]
    f = tmp_path / "e.csv"
    f.write_text("#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z\n" + "\n".join(rows) + "\n")
    tr = read_trajectory(f)
    assert tr.t[1] - tr.t[0] == pytest.approx(0.05, abs=1e-6)  # float seconds near 1.4e9
    rows[40] = rows[40].replace("584,", "584.5,", 1)
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(TrajectoryError, match="fraction"):
        read_trajectory(f, time_unit="ns")


def test_eval_imports_no_numpy_ma(tmp_path):
    f = tmp_path / "t.txt"
    f.write_text("\n".join(f"{k * 0.1:.1f} {np.cos(k / 5):.6f} {np.sin(k / 5):.6f} 0 0 0 0 1"
                           for k in range(50)) + "\n")
    code = ("import sys; from vio_gym.cli import main; rc = main(['eval', sys.argv[1], sys.argv[1]]); "
            "print('ma' if 'numpy.ma' in sys.modules else 'no-ma', rc)")
    out = subprocess.run([sys.executable, "-c", code, str(f)], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "no-ma 0"
