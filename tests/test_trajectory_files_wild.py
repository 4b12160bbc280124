"""Trajectory files as they come from other tools, scored as evo scores them.

Every file is written here in the layout its tool writes (TUM RGB-D ground truth with a
repeated stamp, a ROS 1 bag with slash-less topics, KITTI with few digits, OpenVINS's
``#time(ns)`` CSV, a TUM file named ``.csv``, comma-separated TUM, EuRoC CSV in seconds);
``evo_ape`` / ``evo_rpe`` run on the same files are the oracle.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from _metrics_trajectories import perturbed_estimate, run_evo, smooth_trajectory, stamp_msg

from vio_gym.cli import main
from vio_gym.errors import BagError, DataWarning, TrajectoryError
from vio_gym.metrics import ate
from vio_gym.trajectory import Trajectory
from vio_gym.trajectory_formats import detect_format, detect_layout, read_trajectory


def stats(text: str) -> dict[str, float]:
    return {k: float(v) for k, v in re.findall(r"^\s*(\w+)\t([-\d.e+]+)$", text, re.M)}


def eval_cli(capsys, *argv) -> tuple[int, str, str]:
    code = main(["eval", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def assert_same_numbers(ours: str, theirs: str) -> None:
    a, b = stats(ours), stats(theirs)
    assert a and set(a) >= set(b) - {"pairs"}
    for k in ("max", "mean", "median", "min", "rmse", "sse", "std"):
        assert a[k] == b[k], (k, a[k], b[k])  # evo's 6-decimal text, digit for digit


def tum_lines(tr: Trajectory, sep: str = " ") -> list[str]:
    return [sep.join([f"{t:.6f}"] + [f"{v:.7f}" for v in (*p, *q)])
            for t, p, q in zip(tr.t, tr.positions, tr.quaternions)]


@pytest.fixture
def pair():
    gt = smooth_trajectory(300, rate=30.0, seed=11, t0=1311868164.363181)
    return gt, perturbed_estimate(gt, 11, drop=0.2)


# -- repeated timestamps --------------------------------------------------------------------
def test_repeated_ground_truth_stamps_score_as_evo_scores_them(capsys, tmp_path, pair):
    """TUM RGB-D's fr2_desk ground truth repeats a stamp (line 10863) with another pose;
    evo keeps both and its association takes the first: so does vio-gym eval."""
    gt, est = pair
    lines = tum_lines(gt)
    for k in (40, 41, 200):  # the repeated stamp carries a different pose, as in fr2_desk
        t, rest = lines[k].split(" ", 1)
        moved = [float(v) for v in rest.split()]
        moved[0] += 0.05
        lines.insert(k + 1, " ".join([t] + [f"{v:.7f}" for v in moved]))
    gt_f = tmp_path / "groundtruth.txt"
    gt_f.write_text("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n" + "\n".join(lines) + "\n")
    est_f = tmp_path / "orb.txt"
    est_f.write_text("\n".join(tum_lines(est)) + "\n")
    code, out, err = eval_cli(capsys, gt_f, est_f)
    assert code == 0
    assert_same_numbers(out, run_evo("evo_ape", "tum", gt_f, est_f, "-a", home=tmp_path))
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and str(gt_f) in warnings[0] and "3 repeated timestamps" in warnings[0]


def test_repeated_stamps_in_the_shorter_trajectory_pair_twice_as_in_evo(capsys, tmp_path, pair):
    gt, est = pair
    lines = tum_lines(est)
    for k in (10, 60):
        t, rest = lines[k].split(" ", 1)
        moved = [float(v) for v in rest.split()]
        moved[1] -= 0.03
        lines.insert(k + 1, " ".join([t] + [f"{v:.7f}" for v in moved]))
    est_f = tmp_path / "est.txt"
    est_f.write_text("\n".join(lines) + "\n")
    gt_f = tmp_path / "gt.txt"
    gt_f.write_text("\n".join(tum_lines(gt)) + "\n")
    code, out, _ = eval_cli(capsys, gt_f, est_f, "--align", "sim3")
    assert code == 0
    assert_same_numbers(out, run_evo("evo_ape", "tum", gt_f, est_f, "-as", home=tmp_path))
    assert read_trajectory(est_f).repeated() == 2


def test_decreasing_stamps_stay_an_error_naming_the_line(tmp_path):
    f = tmp_path / "bad.txt"
    f.write_text("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryError, match="does not increase") as exc:
        read_trajectory(f)
    assert exc.value.line == 3


def test_ground_truth_of_a_sequence_keeps_the_first_of_repeated_stamps(tmp_path, pair):
    from vio_gym.data.groundtruth import read_ground_truth

    gt, _ = pair
    lines = tum_lines(gt)
    lines.insert(6, lines[5].split(" ", 1)[0] + " 9 9 9 0 0 0 1")
    f = tmp_path / "gt.tum"
    f.write_text("\n".join(lines) + "\n")
    with pytest.warns(DataWarning, match="1 repeated timestamp .*kept the first pose"):
        got = read_ground_truth(f)
    assert len(got) == len(gt) and not got.repeated()
    np.testing.assert_allclose(got.positions, gt.positions, atol=1e-6)


# -- bags with slash-less topics ----------------------------------------------------------
def write_pose_bag(path, topics: dict[str, Trajectory]):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ty = ts.types
    with Writer(path) as w:
        for name, tr in topics.items():
            c = w.add_connection(name, "geometry_msgs/msg/PoseStamped", typestore=ts)
            for k, (ti, pi, qi) in enumerate(zip(tr.t, tr.positions, tr.quaternions)):
                msg = ty["geometry_msgs/msg/PoseStamped"](
                    header=ty["std_msgs/msg/Header"](seq=k, stamp=stamp_msg(ts, ti), frame_id="world"),
                    pose=ty["geometry_msgs/msg/Pose"](
                        position=ty["geometry_msgs/msg/Point"](x=pi[0], y=pi[1], z=pi[2]),
                        orientation=ty["geometry_msgs/msg/Quaternion"](x=qi[0], y=qi[1], z=qi[2], w=qi[3])))
                w.write(c, int(round(ti * 1e9)), ts.serialize_ros1(msg, c.msgtype))
    return path


def test_slash_less_ros1_topics_score_as_evo_scores_them(capsys, tmp_path, pair):
    """ROS 1 bags written by common tools hold topics like ``groundtruth`` and ``ORB-SLAM``."""
    gt, est = pair
    bag = write_pose_bag(tmp_path / "orb_slam.bag", {"groundtruth": gt, "ORB-SLAM": est})
    theirs = run_evo("evo_ape", "bag", bag, "groundtruth", "ORB-SLAM", "-a", home=tmp_path)
    for g, e in (("groundtruth", "ORB-SLAM"), ("/groundtruth", "/ORB-SLAM")):
        code, out, _ = eval_cli(capsys, f"{bag}:{g}", f"{bag}:{e}")
        assert code == 0
        assert_same_numbers(out, theirs)


def test_a_topic_not_in_the_bag_names_the_topics_that_are(capsys, tmp_path, pair):
    gt, est = pair
    bag = write_pose_bag(tmp_path / "run.bag", {"groundtruth": gt, "ORB-SLAM": est})
    code, out, err = eval_cli(capsys, f"{bag}:/ground_truth", f"{bag}:ORB-SLAM")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert str(bag) in err and "'/ground_truth'" in err and "groundtruth [geometry_msgs/PoseStamped]" in err
    with pytest.raises(BagError, match="pose topics in the bag: .*ORB-SLAM.*groundtruth"):
        read_trajectory(bag)  # two pose topics: which one must be said


def test_a_bag_with_one_pose_topic_needs_no_topic(tmp_path, pair):
    gt, _ = pair
    bag = write_pose_bag(tmp_path / "gt_ros1.bag", {"/ground_truth/pose": gt})
    got = read_trajectory(bag)
    assert detect_format(bag) == "bag"
    np.testing.assert_allclose(got.positions, gt.positions, atol=1e-9)
    assert got.ns is not None and got.ns.dtype == np.int64


# -- KITTI as stored -----------------------------------------------------------------------
def test_kitti_rotations_are_scored_as_stored_like_evo(capsys, tmp_path):
    """KITTI files print rotations with few digits: not quite orthonormal. evo scores the
    blocks as they are; so does vio-gym (projecting onto SO(3) only on request)."""
    gt = smooth_trajectory(120, seed=5)
    est = perturbed_estimate(gt, 5, drop=0.0, time_jitter=0.0)
    files = []
    for name, tr in (("gt_kitti.txt", gt), ("est_kitti.txt", est)):
        f = tmp_path / name
        f.write_text("\n".join(" ".join(f"{v:.4f}" for v in T[:3, :].reshape(-1)) for T in tr.T) + "\n")
        files.append(f)
    R = read_trajectory(files[0]).T[:, :3, :3]
    assert np.max(np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3))) > 1e-6  # not projected
    code, out, _ = eval_cli(capsys, *files, "--rpe", "1", "--delta-unit", "frames", "--align", "none")
    assert code == 0
    # the translation part of RPE goes through R_i^T: it is where a projection would show
    assert_same_numbers(out, run_evo("evo_rpe", "kitti", *files, "-d", "1", "-u", "f", home=tmp_path))
    import json

    full = [json.loads(eval_cli(capsys, *files, "--rpe", "1", "--delta-unit", "frames", "--align", "none",
                                "--json", *extra)[1])["trans"]["rmse"] for extra in ((), ("--kitti-project",))]
    assert f"{full[0]:.6f}" == f"{stats(out)['rmse']:.6f}" and full[1] != full[0]


# -- format by content -------------------------------------------------------------------------
def openvins_csv(tr: Trajectory) -> str:
    """OpenVINS's ground-truth layout (ov_data): ``#time(ns),px,py,pz,qw,qx,qy,qz,...``."""
    rows = ["#time(ns),px,py,pz,qw,qx,qy,qz,vx,vy,vz,bwx,bwy,bwz,bax,bay,baz"]
    for t, p, q in zip(tr.t, tr.positions, tr.quaternions):
        rows.append(",".join([str(int(round(t * 1e9)))] + [f"{v:.9f}" for v in (*p, q[3], q[0], q[1], q[2])]
                             + ["0"] * 9))
    return "\n".join(rows) + "\n"


def euroc_seconds_csv(tr: Trajectory) -> str:
    rows = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"]
    for t, p, q in zip(tr.t, tr.positions, tr.quaternions):
        rows.append(",".join([f"{t:.9f}"] + [f"{v:.9f}" for v in (*p, q[3], q[0], q[1], q[2])]))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("name,writer,layout,noted", [
    ("tum_named.csv", lambda tr: "# timestamp tx ty tz qx qy qz qw\n" + "\n".join(tum_lines(tr)) + "\n",
     "tum", False),
    ("ov_gt.csv", openvins_csv, "euroc", False),
    ("tum_commas.csv", lambda tr: "\n".join(tum_lines(tr, ",")) + "\n", "tum", True),
    ("euroc_seconds.csv", euroc_seconds_csv, "euroc", False),
    ("rostopic.csv", lambda tr: "%time,field.header.seq,field.header.stamp,field.header.frame_id,"
     "field.pose.position.x,field.pose.position.y,field.pose.position.z,field.pose.orientation.x,"
     "field.pose.orientation.y,field.pose.orientation.z,field.pose.orientation.w\n" + "\n".join(
         f"{int(round(t * 1e9)) + 3000},{k},{int(round(t * 1e9))},world," + ",".join(f"{v:.9f}" for v in (*p, *q))
         for k, (t, p, q) in enumerate(zip(tr.t, tr.positions, tr.quaternions))) + "\n", "csv", False),
])
def test_layouts_are_told_from_the_content(capsys, tmp_path, pair, name, writer, layout, noted):
    gt, est = pair
    f = tmp_path / name
    f.write_text(writer(gt))
    assert detect_format(f) == layout
    assert bool(detect_layout(f).notes) == noted
    got = read_trajectory(f)
    np.testing.assert_allclose(got.t, gt.t, atol=2e-6)
    np.testing.assert_allclose(got.positions, gt.positions, atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(got.quaternions * gt.quaternions, axis=1)), 1.0, atol=1e-6)
    # scored against a TUM estimate exactly as evo scores the TUM version of the same truth
    est_f, ref_f = tmp_path / "est.txt", tmp_path / "ref.txt"
    est_f.write_text("\n".join(tum_lines(est)) + "\n")
    ref_f.write_text("\n".join(tum_lines(gt)) + "\n")
    code, out, err = eval_cli(capsys, f, est_f)
    assert code == 0
    notes = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(notes) == (1 if noted else 0)
    if noted:
        assert str(f) in notes[0] and "--format" in notes[0]
    assert stats(out)["rmse"] == pytest.approx(stats(run_evo("evo_ape", "tum", ref_f, est_f, "-a",
                                                             home=tmp_path))["rmse"], abs=2e-6)


def test_integer_nanoseconds_are_kept_exactly(tmp_path, pair):
    gt, _ = pair
    f = tmp_path / "ov.csv"
    f.write_text(openvins_csv(gt))
    got = read_trajectory(f)
    want = np.array([int(round(t * 1e9)) for t in gt.t], dtype=np.int64)
    np.testing.assert_array_equal(got.ns, want)
    np.testing.assert_array_equal(got.t, want / 1e9)
    back = tmp_path / "back.csv"
    from vio_gym.data.groundtruth import euroc_groundtruth_csv

    back.write_text(euroc_groundtruth_csv(got))
    np.testing.assert_array_equal(read_trajectory(back).ns, want)


def test_a_time_unit_mistake_says_why_nothing_pairs(capsys, tmp_path, pair):
    gt, est = pair
    gt_f, est_f = tmp_path / "gt.txt", tmp_path / "est.txt"
    gt_f.write_text("\n".join(tum_lines(gt)) + "\n")
    est_f.write_text("\n".join(f"{int(round(t * 1e9))}," + ",".join(f"{v:.7f}" for v in (*p, q[3], q[0], q[1], q[2]))
                               for t, p, q in zip(est.t, est.positions, est.quaternions)) + "\n")
    code, _, _ = eval_cli(capsys, gt_f, est_f)  # told from the values: nanoseconds
    assert code == 0
    code, out, err = eval_cli(capsys, gt_f, est_f, "--time-unit", "s")  # forced wrong
    assert code == 2 and out == ""
    errors = [ln for ln in err.splitlines() if ln.startswith("vio-gym: error")]
    assert len(errors) == 1 and "nanoseconds read as seconds" in errors[0]
    with pytest.raises(TrajectoryError, match="sampled at other instants"):
        ate(gt.select(slice(0, None, 2)), Trajectory(gt.t[1::2][:50], gt.T[1::2][:50]), max_diff=0.001)
