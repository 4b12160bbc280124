"""Bags as users have them: 16-bit images of a 12-bit camera, ground truth in an unstated
frame (issue 26). Bags written with rosbags."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import cv2
import numpy as np
import pytest
from data_helpers import FRAME_NS, IMU_NS, T0_NS, H, W, calibration, image_msg, write_raw_bag

from vio_gym.data.rosbag import BagSequence
from vio_gym.data.rosbag.messages import MessageFactory
from vio_gym.errors import BagError, DataWarning

CAM = "/alphasense_driver_ros/cam{}"
IMU = "/alphasense_driver_ros/imu"


def twelve_bit_bag(path, *, compressed: bool = False, n: int = 6, gt: bool = False):
    """A stereo bag of 12-bit data stored as mono16 (0..4095), as a 12-bit camera driver writes."""
    fac = MessageFactory(1)
    rng = np.random.default_rng(7)
    frames, msgs = [], []
    for i in range(n):
        ns = T0_NS + i * FRAME_NS
        pair = []
        for s in (0, 1):
            img = rng.integers(0, 4096, (H, W), dtype=np.uint16)
            img[i, s] = 4095
            pair.append(img)
            if compressed:
                ok, buf = cv2.imencode(".png", img)
                assert ok
                msg = fac._Compressed(header=fac.header(ns, "cam"), format="mono16; png compressed mono16",
                                      data=buf.reshape(-1))
                msgs.append((CAM.format(s) + "/compressed", "sensor_msgs/msg/CompressedImage", ns + s, msg))
            else:
                msgs.append((CAM.format(s), "sensor_msgs/msg/Image", ns + s, image_msg(fac, img, ns, "mono16")))
        frames.append(pair)
        for j in range(10):
            ins = ns + j * IMU_NS
            msgs.append((IMU, "sensor_msgs/msg/Imu", ins + 2, fac.imu(np.r_[0.0, np.ones(6)], ins, "imu")))
        if gt:
            msgs.append(("/ground_truth", "geometry_msgs/msg/PoseStamped", ns + 3,
                         fac.pose(np.array([0.1 * i, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]), ns, "world")))
    msgs.sort(key=lambda m: m[2])
    write_raw_bag(path, msgs)
    return frames


def opened(*args, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = BagSequence(*args, **kw)
    return seq, [str(w.message) for w in caught if issubclass(w.category, DataWarning)]


@pytest.mark.parametrize("compressed", [False, True], ids=["mono16", "png16"])
def test_12_bit_data_in_mono16_is_read_with_its_bit_depth(tmp_path, compressed):
    frames = twelve_bit_bag(tmp_path / "b.bag", compressed=compressed)
    seq, notes = opened(tmp_path / "b.bag", calibration=calibration(), cache=False)
    for i in range(len(seq)):
        a, b = seq.images(i)
        np.testing.assert_array_equal(a, (frames[i][0] >> 4).astype(np.uint8))
        np.testing.assert_array_equal(b, (frames[i][1] >> 4).astype(np.uint8))
    assert seq.images(0)[0].max() == 255  # not near black (>> 8 leaves at most 15)
    assert any("largest value in the first 12 frame(s) is 4095, so 12-bit data is assumed (>> 4" in n
               for n in notes), notes
    asked, notes = opened(tmp_path / "b.bag", calibration=calibration(), cache=False, mono16_shift=8)
    np.testing.assert_array_equal(asked.images(2)[0], (frames[2][0] >> 8).astype(np.uint8))
    assert not any("bit depth" in n for n in notes)


def test_the_detected_bit_depth_reaches_the_frame_cache(tmp_path):
    frames = twelve_bit_bag(tmp_path / "c.bag")
    cold, _ = opened(tmp_path / "c.bag", calibration=calibration())  # decodes into the cache
    warm, notes = opened(tmp_path / "c.bag", calibration=calibration())
    for seq in (cold, warm):
        np.testing.assert_array_equal(seq.images(3)[1], (frames[3][1] >> 4).astype(np.uint8))
    assert any("12-bit data is assumed" in n for n in notes)  # said on every open, warm or cold
    other, _ = opened(tmp_path / "c.bag", calibration=calibration(), mono16_shift=8)
    np.testing.assert_array_equal(other.images(3)[1], (frames[3][1] >> 8).astype(np.uint8))


def test_mono16_shift_out_of_range_is_refused(tmp_path):
    twelve_bit_bag(tmp_path / "d.bag")
    with pytest.raises(BagError, match="mono16_shift: must be an integer 0..8"):
        BagSequence(tmp_path / "d.bag", calibration=calibration(), mono16_shift=-1)


def test_inspect_shows_the_bit_depth_of_16_bit_topics(tmp_path):
    twelve_bit_bag(tmp_path / "e.bag")
    out = subprocess.run([sys.executable, "-m", "vio_gym.cli", "inspect", str(tmp_path / "e.bag"), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rows = {r["topic"]: r for r in json.loads(out.stdout)["topics"]}
    assert rows[CAM.format(0)]["bits"].startswith("12-bit")
    assert "bits" not in rows[IMU]


def test_a_calibration_without_a_ground_truth_frame_warns_that_identity_is_assumed(tmp_path):
    twelve_bit_bag(tmp_path / "g.bag", gt=True)
    topics = {"cam0": CAM.format(0), "cam1": CAM.format(1), "imu": IMU, "ground_truth": "/ground_truth"}
    d = calibration().to_dict()
    del d["T_B_G"]  # as a Kalibr camchain: cameras and IMU, no ground-truth frame
    seq, notes = opened(tmp_path / "g.bag", calibration=d, topics=topics, cache=False, mono16_shift=4)
    assert seq.calibration.T_B_G_assumed and len(seq.ground_truth) == 6
    assert any("T_B_G: the calibration gives no ground-truth frame: T_B_G = identity assumed" in n
               for n in notes), notes
    given, notes = opened(tmp_path / "g.bag", calibration=d, topics=topics, cache=False, mono16_shift=4,
                          T_B_G=calibration().T_B_G)
    assert not given.calibration.T_B_G_assumed and notes == []
    no_truth, notes = opened(tmp_path / "g.bag", calibration=d, cache=False, mono16_shift=4,
                             topics={**topics, "ground_truth": None})
    assert notes == []  # nothing is compared: nothing assumed


def test_inspect_of_a_text_file_named_bag_says_it_is_text(tmp_path):
    f = tmp_path / "trajectory.bag"
    f.write_text("".join(f"{100 + 0.05 * k:.6f} {0.1 * k} 0 0 0 0 0 1\n" for k in range(50)))
    out = subprocess.run([sys.executable, "-m", "vio_gym.cli", "inspect", str(f)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr == f"vio-gym: error: {f}: not a ROS bag: the file holds text, not a bag header " \
                         "(a trajectory file? vio-gym eval reads those)\n"


def test_a_bag_whose_imu_covers_part_of_the_frames_says_so(tmp_path):
    from data_helpers import stereo_messages

    fac = MessageFactory(1)
    msgs = [m for m in stereo_messages(fac, n=12)
            if m[1] != "sensor_msgs/msg/Imu" or m[2] >= T0_NS + 6 * FRAME_NS]  # IMU from frame 6 on
    write_raw_bag(tmp_path / "half.bag", msgs)
    seq, notes = opened(tmp_path / "half.bag", calibration=calibration(), cache=False)
    assert len(seq) == 12
    assert any(f"{IMU}: the IMU covers only 6 of the 12 frames" in n for n in notes), notes
    write_raw_bag(tmp_path / "full.bag", stereo_messages(fac, n=12))
    _, notes = opened(tmp_path / "full.bag", calibration=calibration(), cache=False)
    assert not any("covers only" in n for n in notes), notes
