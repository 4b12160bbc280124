"""``vio-gym inspect``: topics, types, counts, rates and a proposed topic map."""

from __future__ import annotations

import json
import subprocess
import sys

from data_helpers import tiny_sequence

from vio_gym.data.export import export_bag
from vio_gym.data.rosbag.topics import propose_topic_map


def test_inspect_lists_topics_and_proposes_cerberus_map(tmp_path):
    export_bag(tiny_sequence(n=20), tmp_path / "a.bag", image_format="png")
    out = subprocess.run([sys.executable, "-m", "vio_gym.cli", "inspect", str(tmp_path / "a.bag"), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rep = json.loads(out.stdout)
    rows = {r["topic"]: r for r in rep["topics"]}
    cam0 = rows["/alphasense_driver_ros/cam0/compressed"]
    assert cam0["type"] == "sensor_msgs/msg/CompressedImage" and cam0["count"] == 20 and cam0["size"] == "64x48"
    assert rows["/alphasense_driver_ros/imu"]["rate_hz"] > 150
    assert rep["proposed"]["cam0"] == "/alphasense_driver_ros/cam0/compressed"
    assert rep["proposed"]["cam1"] == "/alphasense_driver_ros/cam1/compressed"
    assert rep["proposed"]["ground_truth"] == "/ground_truth"
    table = subprocess.run([sys.executable, "-m", "vio_gym.cli", "inspect", str(tmp_path / "a.bag")],
                           capture_output=True, text=True, timeout=120)
    assert "proposed topic map" in table.stdout and "sensor_msgs/Imu" in table.stdout


def test_propose_topic_map_fuzzy_names():
    topics = {
        "/stereo/left/image_raw": "sensor_msgs/msg/Image",
        "/stereo/left/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/stereo/right/image_raw": "sensor_msgs/msg/Image",
        "/stereo/depth": "sensor_msgs/msg/Image",
        "/imu/data": "sensor_msgs/msg/Imu",
        "/vectornav/imu": "sensor_msgs/msg/Imu",
        "/leica/pose": "geometry_msgs/msg/PoseStamped",
    }
    tm, notes = propose_topic_map(topics)
    assert (tm.cam0, tm.cam1) == ("/stereo/left/image_raw", "/stereo/right/image_raw")
    assert tm.imu in ("/imu/data", "/vectornav/imu") and any("IMU topics" in n for n in notes)
    assert tm.ground_truth == "/leica/pose"
    assert propose_topic_map({"/x": "std_msgs/msg/String"})[0] is None


def test_rates_come_from_the_message_stamps_in_every_storage_format(tmp_path):
    """A ROS 2 bag's duration spans every topic (here the ground truth starts earlier and the
    IMU ends later than the frames): a rate of count / duration is wrong there; the stamps
    of the topic's own messages are not."""
    import pytest

    from vio_gym.cli.inspect import inspect_bag

    seq = tiny_sequence(n=40)
    for name, kw in (("r1.bag", {"ros_version": 1}), ("r2_sqlite", {"ros_version": 2, "storage": "sqlite3"}),
                     ("r2_mcap", {"ros_version": 2, "storage": "mcap"})):
        path = export_bag(seq, tmp_path / name, **kw)
        rates = {r["topic"]: r["rate_hz"] for r in inspect_bag([str(path)])["topics"]}
        assert rates["/alphasense_driver_ros/cam0"] == pytest.approx(20.0, abs=1e-6), name
        assert rates["/alphasense_driver_ros/cam1"] == pytest.approx(20.0, abs=1e-6), name
        assert rates["/alphasense_driver_ros/imu"] == pytest.approx(200.0, abs=1e-6), name
        assert rates["/ground_truth"] == pytest.approx(1e9 / 7_000_000, abs=0.01), name  # 7 ms steps
