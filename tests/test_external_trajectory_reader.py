"""The adapters' trajectory files (external programs, ORB-SLAM3's SaveTrajectoryEuRoC) are read
by vio_gym.trajectory_formats, the one reader: its checks reach them."""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.external.adapter import read_trajectory
from vio_gym_adapters.orbslam3 import read_euroc_trajectory

from vio_gym.errors import EstimatorError


def test_nanoseconds_printed_as_floats_read_in_seconds(tmp_path):
    path = tmp_path / "f.txt"  # ORB-SLAM3's setprecision(6): 1.40364e+18
    path.write_text("1.40364e+18 0 0 0 0 0 0 1\n1.40365e+18 1 0 0 0 0 0 1\n")
    for tr in (read_trajectory(path, "euroc_ns"), read_euroc_trajectory(path)):
        np.testing.assert_allclose(tr.t, [1.40364e9, 1.40365e9])
        np.testing.assert_allclose(tr.positions[:, 0], [0, 1])


def test_openvins_tum_with_header_and_covariance_columns(tmp_path):
    path = tmp_path / "traj.txt"
    cov = " ".join(["0.01"] * 12)
    path.write_text(f"# timestamp(s) tx ty tz qx qy qz qw Pr11 ...\n"
                    f"0.5 1 2 3 0 0 0 1 {cov}\n0.55 1 2 4 0 0 0.7071068 0.7071068 {cov}\n")
    tr = read_trajectory(path, "tum")
    np.testing.assert_allclose(tr.t, [0.5, 0.55])
    np.testing.assert_allclose(tr.positions, [[1, 2, 3], [1, 2, 4]])


def test_a_stamp_going_back_is_one_error_naming_the_file_and_line(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n1.5 0 0 0 0 0 0 1\n")
    with pytest.raises(EstimatorError, match=r"traj\.txt:3: .*does not increase"):
        read_trajectory(path, "tum")


def test_a_zero_quaternion_is_one_error_naming_the_line(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 0\n")
    with pytest.raises(EstimatorError, match=r"traj\.txt:2: zero quaternion"):
        read_trajectory(path, "tum")


def test_an_empty_output_is_an_empty_trajectory(tmp_path):
    (tmp_path / "e.txt").write_text("\n")
    assert len(read_trajectory(tmp_path / "e.txt", "tum")) == 0
    assert len(read_euroc_trajectory(tmp_path / "absent.txt")) == 0
