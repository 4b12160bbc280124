"""Trajectory files as users have them: read right, or refused in one line (issue 26).

A UTF-8 byte-order mark, a TUM text file named ``.bag``, a bag not named ``.bag``,
``--time-unit ns`` on stamps with fractions, ``--format kitti`` on a file with fewer
columns, and integer stamps without a unit (an assumption, so a warning).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _metrics_trajectories import smooth_trajectory

from vio_gym.cli import main
from vio_gym.errors import BagError, DataWarning, TrajectoryError
from vio_gym.trajectory_formats import detect_layout, read_trajectory


def tum_text(tr, fmt: str = "{:.6f}") -> str:
    return "".join(" ".join([fmt.format(t)] + [f"{v:.9f}" for v in (*p, *q)]) + "\n"
                   for t, p, q in zip(tr.t, tr.positions, tr.quaternions))


@pytest.fixture
def gt():
    return smooth_trajectory(60, rate=20.0, seed=3, t0=1403715273.262143)


def eval_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main(["eval", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def quiet_read(*args, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr = read_trajectory(*args, **kw)
    return tr, [str(w.message) for w in caught if issubclass(w.category, DataWarning)]


# -- byte-order mark -------------------------------------------------------------------
def test_a_byte_order_mark_keeps_the_first_pose(tmp_path, gt):
    plain, bom = tmp_path / "plain.txt", tmp_path / "bom.txt"
    plain.write_text(tum_text(gt), encoding="utf-8")
    bom.write_text(tum_text(gt), encoding="utf-8-sig")  # what Windows editors save
    a, b = read_trajectory(plain), read_trajectory(bom)
    assert len(b) == len(a) == 60
    np.testing.assert_array_equal(b.t, a.t)
    np.testing.assert_array_equal(b.T, a.T)


def test_a_byte_order_mark_before_a_euroc_header_keeps_its_names_and_unit(tmp_path, gt):
    ns = np.round(gt.t * 1e9).astype(np.int64)
    rows = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"]
    for n, p, q in zip(ns, gt.positions, gt.quaternions):
        rows.append(",".join([str(n), *(f"{v:.9f}" for v in p), *(f"{v:.9f}" for v in (q[3], q[0], q[1], q[2]))]))
    f = tmp_path / "data.csv"
    f.write_text("\n".join(rows) + "\n", encoding="utf-8-sig")
    tr, notes = quiet_read(f)
    assert detect_layout(f).format == "euroc" and notes == []  # read by its header's names
    assert len(tr) == 60
    np.testing.assert_array_equal(tr.ns, ns)
    np.testing.assert_allclose(tr.quaternions, gt.quaternions * np.sign(tr.quaternions[:, 3:] * gt.quaternions[:, 3:]),
                               atol=1e-8)


# -- content, not the name ---------------------------------------------------------------
def test_a_tum_file_named_bag_is_read_as_tum_with_a_warning(tmp_path, gt):
    f = tmp_path / "groundtruth.bag"
    f.write_text(tum_text(gt))
    assert detect_layout(f).format == "tum"
    with pytest.warns(DataWarning, match=r"groundtruth\.bag: named \.bag but holds no bag header"):
        tr = read_trajectory(f)
    assert len(tr) == 60


def test_a_tum_file_named_bag_scores_on_the_command_line(capsys, tmp_path, gt):
    txt, bag = tmp_path / "gt.txt", tmp_path / "est.bag"
    txt.write_text(tum_text(gt))
    bag.write_text(tum_text(gt))
    code, out, err = eval_cli(capsys, txt, bag)
    assert code == 0, err
    assert "rmse\t0.000000" in out
    assert "named .bag but holds no bag header" in err and "Traceback" not in err


def test_a_binary_file_named_bag_without_a_bag_header_is_one_error(tmp_path):
    f = tmp_path / "broken.bag"
    f.write_bytes(b"\x00\x01garbage\x00" * 8)
    with pytest.raises(BagError, match=r"broken\.bag: not a ROS bag"):
        read_trajectory(f)


def test_a_ros1_bag_not_named_bag_is_read_as_a_bag(tmp_path, gt):
    from _metrics_trajectories import write_ros1_bag

    write_ros1_bag(tmp_path / "poses.bag", gt)
    renamed = tmp_path / "poses.dat"
    (tmp_path / "poses.bag").rename(renamed)
    assert detect_layout(f"{renamed}:/pose").format == "bag"
    tr = read_trajectory(f"{renamed}:/pose")
    assert len(tr) == 60
    assert detect_layout(renamed).format == "bag"


# -- time unit -----------------------------------------------------------------------------
def test_time_unit_ns_on_fractional_stamps_is_refused_naming_the_line(tmp_path, gt):
    f = tmp_path / "seconds.txt"
    f.write_text(tum_text(gt))
    with pytest.raises(TrajectoryError, match=r"seconds\.txt:1: time_unit: .*has a fraction"):
        read_trajectory(f, time_unit="ns")
    with pytest.raises(TrajectoryError, match="has a fraction"):
        detect_layout(f, time_unit="ns")
    assert len(read_trajectory(f, time_unit="s")) == 60


def test_time_unit_ns_on_fractional_stamps_is_exit_2_in_one_line(capsys, tmp_path, gt):
    f = tmp_path / "seconds.txt"
    f.write_text(tum_text(gt))
    code, out, err = eval_cli(capsys, f, f, "--time-unit", "ns")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "has a fraction" in err, err


def test_time_unit_s_on_nanosecond_stamps_is_refused_naming_the_line(tmp_path, gt):
    f = tmp_path / "ns.txt"
    ns = np.round(gt.t * 1e9).astype(np.int64)
    f.write_text("".join(f"{n} {p[0]} {p[1]} {p[2]} 0 0 0 1\n" for n, p in zip(ns, gt.positions)))
    with pytest.raises(TrajectoryError, match=r"ns\.txt:1: time_unit: time unit s asked for.*beyond 1e14 s"):
        read_trajectory(f, time_unit="s")
    np.testing.assert_array_equal(read_trajectory(f, time_unit="ns").ns, ns)


def test_integer_stamps_without_a_unit_say_which_unit_was_assumed(tmp_path, gt):
    secs = tmp_path / "whole_seconds.txt"
    secs.write_text("".join(f"{k} {p[0]} {p[1]} {p[2]} 0 0 0 1\n" for k, p in enumerate(gt.positions)))
    tr, notes = quiet_read(secs)
    assert tr.t[1] - tr.t[0] == 1.0
    assert any("integer stamps without a unit: read as seconds" in n for n in notes), notes
    micro = tmp_path / "relative_ns.txt"  # nanoseconds from the start: small integers, steps of 5e7
    micro.write_text("".join(f"{k * 50_000_000} {p[0]} {p[1]} {p[2]} 0 0 0 1\n"
                             for k, p in enumerate(gt.positions)))
    tr, notes = quiet_read(micro)
    assert tr.t[1] - tr.t[0] == pytest.approx(0.05)
    assert any("read as nanoseconds" in n for n in notes), notes
    epoch = tmp_path / "epoch_ns.txt"  # beyond 1e14: nanoseconds for certain, no warning
    epoch.write_text("".join(f"{1403715273262142976 + k * 50_000_000} {p[0]} {p[1]} {p[2]} 0 0 0 1\n"
                             for k, p in enumerate(gt.positions)))
    tr, notes = quiet_read(epoch)
    assert notes == [] and tr.ns[0] == 1403715273262142976


# -- forced layouts on the wrong file -------------------------------------------------------
def test_format_kitti_on_a_file_with_fewer_columns_is_one_error(capsys, tmp_path, gt):
    f = tmp_path / "tum.txt"
    f.write_text(tum_text(gt))
    with pytest.raises(TrajectoryError, match=r"tum\.txt:1: KITTI needs 12 numbers a line.*got 8"):
        read_trajectory(f, "kitti")
    code, out, err = eval_cli(capsys, f, f, "--format", "kitti")
    assert code == 2 and err.count("\n") == 1 and "KITTI needs 12 numbers" in err, err


def test_a_kitti_file_cut_short_in_its_last_line_is_one_error(tmp_path):
    rows = ["1 0 0 %.3f 0 1 0 0 0 0 1 0" % (0.1 * k) for k in range(5)] + ["1 0 0 0.5 0 1 0"]
    f = tmp_path / "cut.txt"
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(TrajectoryError, match=r"cut\.txt:6: expected 12 columns, got 7"):
        read_trajectory(f, "kitti")
