"""Trajectory files: TUM, EuRoC CSV, KITTI, bag topics; detection; one clear error per bad file."""

from __future__ import annotations

import numpy as np
import pytest
from _metrics_trajectories import (
    smooth_trajectory,
    stamp_msg,
    write_euroc,
    write_kitti,
    write_ros1_bag,
)

from vio_gym.errors import BagError, TrajectoryError
from vio_gym.trajectory_formats import (
    detect_format,
    read_bag_topic,
    read_trajectory,
    split_bag_spec,
)


@pytest.fixture
def traj():
    return smooth_trajectory(60, seed=4, t0=1403636579.763555)


def test_euroc_csv_is_detected_and_read(tmp_path, traj):
    f = tmp_path / "data.csv"
    write_euroc(f, traj)
    assert detect_format(f) == "euroc"
    got = read_trajectory(f)
    np.testing.assert_allclose(got.t, traj.t, atol=1e-6)
    np.testing.assert_allclose(got.T, traj.T, atol=1e-8)


def test_kitti_is_detected_and_indexed(tmp_path, traj):
    f = tmp_path / "poses.txt"
    write_kitti(f, traj)
    assert detect_format(f) == "kitti"
    got = read_trajectory(f)
    np.testing.assert_array_equal(got.t, np.arange(len(traj)))
    np.testing.assert_allclose(got.T, traj.T, atol=1e-8)


def test_tum_with_nanosecond_stamps_is_converted(tmp_path, traj):
    f = tmp_path / "orb.txt"
    p, q = traj.positions, traj.quaternions
    f.write_text("".join(f"{ti * 1e9:.0f} " + " ".join(f"{v:.9f}" for v in (*pi, *qi)) + "\n"
                         for ti, pi, qi in zip(traj.t, p, q)))
    assert detect_format(f) == "tum"
    np.testing.assert_allclose(read_trajectory(f).t, traj.t, atol=1e-6)


@pytest.mark.parametrize("content,line,match", [
    ("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", 2, "expected 8 columns"),
    ("1 0 0 0 0 0 0 1\n2 0 0 nan 0 0 0 1\n", 2, "NaN"),
    ("# c\n1 0 0 0 0 0 0 1\n3 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n", 4, "does not increase"),
    ("#timestamp,x\n1000,0,0,0,1,0,0,0\n2000,0,0,0,1,0,0\n", 3, "at least 8 columns"),
    ("1000,0,0,0,1,0,0,0\n900,0,0,0,1,0,0,0\n", 2, "does not increase"),
    ("1000,0,0,0,1,0,0,0\n2000,0,0,0,0,0,0,0\n", 2, "zero quaternion"),
    ("1 0 0 0 1 0 0 0 1 0 0 0\n1 0 0 0 1 0 0 0 1 0 0\n", 2, "expected 12 columns"),
    ("1 2 3\n", 1, "cannot tell the format"),
])
def test_bad_files_name_file_and_line(tmp_path, content, line, match):
    f = tmp_path / "bad.txt"
    f.write_text(content)
    with pytest.raises(TrajectoryError, match=match) as exc:
        read_trajectory(f)
    assert exc.value.file == str(f) and exc.value.line == line
    assert str(exc.value).startswith(f"{f}:{line}: ")


def test_empty_and_missing_files(tmp_path):
    f = tmp_path / "empty.txt"
    f.write_text("# nothing\n")
    with pytest.raises(TrajectoryError, match="no poses"):
        read_trajectory(f)
    with pytest.raises(TrajectoryError, match="not found"):
        read_trajectory(tmp_path / "nope.txt", "tum")


# ---- bags -----------------------------------------------------------------------------

@pytest.fixture
def bag(tmp_path, traj):
    path = tmp_path / "run.bag"
    write_ros1_bag(path, traj)
    return path


@pytest.mark.parametrize("topic,child,dz", [("/pose", None, 0.0), ("/odom", None, 0.0),
                                            ("/tf", "base", 0.0), ("/tf", "camera", 1.0)])
def test_bag_topics_read_by_header_stamp(bag, traj, topic, child, dz):
    spec = f"{bag}:{topic}" + (f":{child}" if child else "")
    assert detect_format(spec) == "bag"
    assert split_bag_spec(spec) == (bag, topic, child)
    got = read_trajectory(spec)
    np.testing.assert_allclose(got.t, traj.t, atol=2e-9 * traj.t[0])
    expect = traj.positions + [0.0, 0.0, dz]
    np.testing.assert_allclose(got.positions, expect, atol=1e-9)


def test_bag_errors_name_the_topic(bag):
    with pytest.raises(BagError, match="no topic '/nope'"):
        read_bag_topic(bag, "/nope")
    with pytest.raises(BagError, match="several child frames"):
        read_bag_topic(bag, "/tf")
    with pytest.raises(BagError, match="no poses"):
        read_bag_topic(bag, "/tf", "ghost")


def test_truncated_bag_is_a_bag_error(tmp_path, bag):
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:3000])
    with pytest.raises(BagError, match="cannot (open|read) bag"):
        read_trajectory(f"{cut}:/pose")


def test_ros2_mcap_pose_topic(tmp_path, traj):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    ty = ts.types
    path = tmp_path / "run2"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        for ti, pi, qi in zip(traj.t, traj.positions, traj.quaternions):
            msg = ty["geometry_msgs/msg/PoseStamped"](
                header=ty["std_msgs/msg/Header"](stamp=stamp_msg(ts, ti), frame_id="w"),
                pose=ty["geometry_msgs/msg/Pose"](
                    position=ty["geometry_msgs/msg/Point"](x=pi[0], y=pi[1], z=pi[2]),
                    orientation=ty["geometry_msgs/msg/Quaternion"](x=qi[0], y=qi[1], z=qi[2],
                                                                   w=qi[3])))
            w.write(c, int(ti * 1e9), ts.serialize_cdr(msg, c.msgtype))
    got = read_trajectory(f"{path}:/pose")
    np.testing.assert_allclose(got.positions, traj.positions, atol=1e-9)


def test_euroc_header_without_hash_and_nan_in_first_row(tmp_path, traj):
    f = tmp_path / "plain.csv"
    write_euroc(f, traj, extra=False)
    f.write_text(f.read_text().lstrip("#"))
    np.testing.assert_allclose(read_trajectory(f).t, traj.t, atol=1e-6)
    g = tmp_path / "nan.csv"
    g.write_text("1000,nan,0,0,1,0,0,0\n2000,0,0,0,1,0,0,0\n")
    with pytest.raises(TrajectoryError, match="NaN") as exc:
        read_trajectory(g)
    assert exc.value.line == 1
