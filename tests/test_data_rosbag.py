"""ROS bag source: round trips through rosbags-written bags, pairing, windows, decoding, truth."""

from __future__ import annotations

import numpy as np
import pytest
from data_helpers import (
    FRAME_NS,
    T0_NS,
    H,
    W,
    calibration,
    image_msg,
    stereo_messages,
    tiny_sequence,
    write_raw_bag,
)

from vio_gym.data import open_sequence
from vio_gym.data.export import Frame, export_bag, frames_of
from vio_gym.data.rosbag import BagSequence, TopicMap
from vio_gym.data.rosbag.messages import MessageFactory
from vio_gym.geometry import make_T

CERBERUS = TopicMap("/alphasense_driver_ros/cam0", "/alphasense_driver_ros/cam1", "/alphasense_driver_ros/imu")


def assert_same_sequence(a, b, *, images_exact=True, atol_img=0):
    assert len(a) == len(b)
    np.testing.assert_array_equal(a.frame_times, b.frame_times)
    for i in range(len(a)):
        for x, y in zip(a.images(i), b.images(i)):
            assert x.dtype == np.uint8 and x.shape == y.shape
            if images_exact:
                np.testing.assert_array_equal(x, y)
            else:
                assert np.abs(x.astype(int) - y.astype(int)).mean() <= atol_img
    lo, hi = b.frame_times[0] - 1.0, b.frame_times[-1] + 1.0
    m = (a.imu[:, 0] >= lo) & (a.imu[:, 0] <= hi)
    np.testing.assert_array_equal(b.imu, a.imu[m])
    g = a.ground_truth.slice(lo, hi)
    np.testing.assert_array_equal(b.ground_truth.t, g.t)
    np.testing.assert_array_equal(b.ground_truth.positions, g.positions)  # positions: bit for bit
    np.testing.assert_allclose(b.ground_truth.T, g.T, atol=1e-15)  # R -> q -> R: last-ulp rounding


@pytest.mark.parametrize("kw", [
    dict(ros_version=1),
    dict(ros_version=1, image_format="png"),
    dict(ros_version=1, compression="lz4"),
    dict(ros_version=1, compression="bz2", image_format="png"),
    dict(ros_version=2, storage="mcap"),
    dict(ros_version=2, storage="mcap", image_format="png"),
    dict(ros_version=2, storage="sqlite3"),
])
@pytest.mark.parametrize("cache", [True, False])
def test_bag_round_trip_is_bit_exact(tmp_path, kw, cache):
    seq = tiny_sequence()
    path = tmp_path / ("b.bag" if kw["ros_version"] == 1 else "b")
    export_bag(seq, path, **kw)
    back = open_sequence(f"bag:{path}", cache=cache)  # sidecar supplies calibration and topics
    assert back.topics.cam0.startswith(CERBERUS.cam0)
    assert back.calibration == seq.calibration
    assert_same_sequence(seq, back)
    back.close()


def test_jpeg_bag_reads_within_jpeg_tolerance(tmp_path):
    seq = tiny_sequence()
    # random noise is the worst case for jpeg; smooth the images so the check is meaningful
    import cv2

    frames = np.stack([[cv2.GaussianBlur(seq.images(i)[s], (7, 7), 2.0) for s in (0, 1)] for i in range(len(seq))])
    from vio_gym.data.memory import ArraySequence

    smooth = ArraySequence(seq.frame_times, frames, seq.imu, seq.calibration, seq.ground_truth)
    export_bag(smooth, tmp_path / "j.bag", image_format="jpeg", jpeg_quality=95)
    back = open_sequence(f"bag:{tmp_path / 'j.bag'}")
    assert_same_sequence(smooth, back, images_exact=False, atol_img=2.0)
    assert any(not np.array_equal(back.images(i)[0], frames[i, 0]) for i in range(len(back)))  # it is lossy


def test_frame_cache_is_shared_reused_and_read_only(tmp_path):
    seq = tiny_sequence()
    export_bag(seq, tmp_path / "c.bag", compression="lz4")  # compressed: frames decoded into the cache
    a = BagSequence(tmp_path / "c.bag")
    entry = a._cache.dir
    assert (entry / "index.npz").is_file() and (entry / "data.bin").is_file()
    stamp = (entry / "index.npz").stat().st_mtime_ns
    b = BagSequence(tmp_path / "c.bag")  # a second reader: same entry, nothing decoded again
    assert b._cache.dir == entry and (entry / "index.npz").stat().st_mtime_ns == stamp
    img = b.images(3)[0]
    assert not img.flags.writeable
    np.testing.assert_array_equal(img, seq.images(3)[0])
    assert a.fingerprint() == b.fingerprint()
    # an entry without its index (a reader killed mid-scan) is filled again, not trusted
    (entry / "index.npz").unlink()
    c = BagSequence(tmp_path / "c.bag")
    np.testing.assert_array_equal(c.images(11)[1], seq.images(11)[1])
    assert (entry / "index.npz").is_file()
    # another window of the same bag is another entry
    d = BagSequence(tmp_path / "c.bag", start=seq.frame_times[2])
    assert d._cache.dir != entry and len(d) == len(seq) - 2


@pytest.mark.parametrize("kw", [dict(ros_version=1), dict(ros_version=2, storage="mcap")])
def test_uncompressed_frames_are_zero_copy_views_of_the_bag(tmp_path, kw):
    seq = tiny_sequence()
    path = tmp_path / ("p.bag" if kw["ros_version"] == 1 else "p")
    export_bag(seq, path, **kw)
    a = BagSequence(path)
    assert a._direct is not None and a._cache is None  # no second copy of the pixels on disk
    img = a.images(4)[1]
    assert not img.flags.writeable
    np.testing.assert_array_equal(img, seq.images(4)[1])
    b = BagSequence(path)  # index reused from the cache
    assert b._direct is not None
    assert_same_sequence(seq, b)
    a.close()
    b.close()
    w = BagSequence(path, start=seq.frame_times[3], end=seq.frame_times[8], cache=True)
    assert w._direct is not None
    np.testing.assert_array_equal(w.images(0)[0], seq.images(3)[0])
    assert len(w) == 6


def test_split_bags_read_as_one(tmp_path):
    seq = tiny_sequence(n=12)
    from vio_gym.data.memory import ArraySequence

    cut = seq.frame_times[6] - 0.001
    fr = np.stack([np.stack(seq.images(i)) for i in range(12)])
    im = seq.imu
    first = ArraySequence(seq.frame_times[:6], fr[:6], im[im[:, 0] < cut], seq.calibration, seq.ground_truth.slice(None, cut))
    second = ArraySequence(seq.frame_times[6:], fr[6:], im[im[:, 0] >= cut], seq.calibration, seq.ground_truth.slice(cut, None))
    (tmp_path / "split").mkdir()
    export_bag(first, tmp_path / "split" / "rec_0.bag", sidecar=False)
    export_bag(second, tmp_path / "split" / "rec_1.bag", sidecar=False)
    for spec in (str(tmp_path / "split"), str(tmp_path / "split" / "rec_*.bag"),
                 [tmp_path / "split" / "rec_0.bag", tmp_path / "split" / "rec_1.bag"]):
        back = BagSequence(spec, calibration=seq.calibration, topics={**CERBERUS.to_dict(), "ground_truth": "/ground_truth"})
        assert_same_sequence(seq, back)


def test_stereo_pairs_match_by_stamp_within_tolerance(tmp_path):
    fac = MessageFactory(1)
    msgs = stereo_messages(fac, n=8, jitter_ns=1_500_000)
    # drop one cam1 message: its cam0 partner must be left out, the rest paired
    msgs = [m for m in msgs if not (m[0].endswith("cam1") and m[2] == T0_NS + 3 * FRAME_NS + 1)]
    write_raw_bag(tmp_path / "j.bag", msgs)
    seq = BagSequence(tmp_path / "j.bag", calibration=calibration(), stereo_tolerance=0.002)
    assert len(seq) == 7
    expected = (T0_NS + np.array([0, 1, 2, 4, 5, 6, 7]) * FRAME_NS) / 1e9
    np.testing.assert_array_equal(seq.frame_times, expected)
    with pytest.raises(Exception, match="no stereo pairs within tolerance 1.0 ms"):
        BagSequence(tmp_path / "j.bag", calibration=calibration(), stereo_tolerance=0.001)


def test_time_window_keeps_frames_and_imu_inside(tmp_path):
    seq = tiny_sequence(n=20)
    export_bag(seq, tmp_path / "w.bag")
    t = seq.frame_times
    back = open_sequence(f"bag:{tmp_path / 'w.bag'}", start=t[5], end=t[14], imu_margin=0.0)
    np.testing.assert_array_equal(back.frame_times, t[5:15])
    np.testing.assert_array_equal(back.images(0)[1], seq.images(5)[1])
    assert back.imu[0, 0] >= t[5] and back.imu[-1, 0] <= t[14]
    d = open_sequence(f"bag:{tmp_path / 'w.bag'}", start=t[2], duration=0.2, cache=False)
    np.testing.assert_array_equal(d.frame_times, t[2:7])


@pytest.mark.parametrize("encoding", ["mono16", "bgr8", "rgb8"])
def test_image_encodings_become_gray(tmp_path, encoding):
    import cv2

    fac = MessageFactory(1)
    rng = np.random.default_rng(3)
    if encoding == "mono16":
        img = rng.integers(0, 65536, (H, W), dtype=np.uint16)
        want = (img >> 8).astype(np.uint8)
    else:
        img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        want = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if encoding == "bgr8" else cv2.COLOR_RGB2GRAY)
    msgs = []
    for i in range(3):
        ns = T0_NS + i * FRAME_NS
        for s in (0, 1):
            msgs.append((f"/alphasense_driver_ros/cam{s}", "sensor_msgs/msg/Image", ns + s,
                         image_msg(fac, img, ns, encoding, bigendian=(encoding == "mono16" and i == 1))))
        msgs.append(("/alphasense_driver_ros/imu", "sensor_msgs/msg/Imu", ns + 2, fac.imu(np.r_[0, np.ones(6)], ns, "imu")))
    write_raw_bag(tmp_path / "e.bag", msgs)
    seq = BagSequence(tmp_path / "e.bag", calibration=calibration())
    for i in range(3):
        np.testing.assert_array_equal(seq.images(i)[0], want)


def test_ground_truth_from_odometry_and_tf_topics(tmp_path):
    fac = MessageFactory(2)
    ts = fac.typestore
    types = ts.types
    msgs = stereo_messages(fac, n=4)
    Pose, Point, Quat = types["geometry_msgs/msg/Pose"], types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"]
    Cov, Twist, TwistC, Vec = (types["geometry_msgs/msg/PoseWithCovariance"], types["geometry_msgs/msg/Twist"],
                               types["geometry_msgs/msg/TwistWithCovariance"], types["geometry_msgs/msg/Vector3"])
    Tr, TrS, TF = types["geometry_msgs/msg/Transform"], types["geometry_msgs/msg/TransformStamped"], types["tf2_msgs/msg/TFMessage"]
    q = np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)])
    for k in range(6):
        ns = T0_NS + k * 30_000_000
        pose = Pose(position=Point(x=0.1 * k, y=1.0, z=2.0), orientation=Quat(x=q[0], y=q[1], z=q[2], w=q[3]))
        odo = types["nav_msgs/msg/Odometry"](header=fac.header(ns, "map"), child_frame_id="base",
                                            pose=Cov(pose=pose, covariance=np.zeros(36)),
                                            twist=TwistC(twist=Twist(linear=Vec(x=0, y=0, z=0), angular=Vec(x=0, y=0, z=0)),
                                                         covariance=np.zeros(36)))
        msgs.append(("/gt/odom", "nav_msgs/msg/Odometry", ns, odo))
        def tr(parent, child, x, ns=ns):
            return TrS(header=fac.header(ns, parent), child_frame_id=child,
                       transform=Tr(translation=Vec(x=x, y=1.0, z=2.0), rotation=Quat(x=q[0], y=q[1], z=q[2], w=q[3])))

        msgs.append(("/tf", "tf2_msgs/msg/TFMessage", ns, TF(transforms=[tr("odom", "base", -1.0), tr("map", "base", 0.1 * k)])))
    msgs.sort(key=lambda m: m[2])
    write_raw_bag(tmp_path / "g", msgs, ros_version=2)
    topics = {**CERBERUS.to_dict(), "ground_truth": "/gt/odom"}
    a = BagSequence(tmp_path / "g", calibration=calibration(), topics=topics)
    b = BagSequence(tmp_path / "g", calibration=calibration(), topics={**topics, "ground_truth": "/tf"},
                    gt_frames=("map", "base"))
    for seq in (a, b):
        assert len(seq.ground_truth) == 6
        np.testing.assert_allclose(seq.ground_truth.positions[:, 0], 0.1 * np.arange(6))
        np.testing.assert_allclose(seq.ground_truth.quaternions[0], q)


def test_ground_truth_from_tum_and_csv_files(tmp_path):
    seq = tiny_sequence()
    export_bag(seq, tmp_path / "t.bag", ground_truth_topic=None)
    seq.ground_truth.to_tum(tmp_path / "gt.tum")
    from vio_gym.data.groundtruth import euroc_groundtruth_csv

    (tmp_path / "gt.csv").write_text(euroc_groundtruth_csv(seq.ground_truth))
    T_B_G = make_T(np.eye(3), [0.0, 0.0, 0.5])
    for f in ("gt.tum", "gt.csv"):
        back = open_sequence(f"bag:{tmp_path / 't.bag'}", ground_truth=tmp_path / f, T_B_G=T_B_G)
        np.testing.assert_allclose(back.ground_truth.positions, seq.ground_truth.positions, atol=1e-9)
        np.testing.assert_array_equal(back.calibration.T_B_G, T_B_G)


def test_mono_bag_and_stream_export(tmp_path):
    seq = tiny_sequence(n=6)
    stream = [Frame(f.t, f.cam0, 255 - f.cam1, f.imu) for f in frames_of(seq)]  # a "perturbed" stream
    export_bag(iter(stream), tmp_path / "s", ros_version=2, calibration=seq.calibration, ground_truth=seq.ground_truth)
    back = open_sequence(f"bag:{tmp_path / 's'}")
    for i, f in enumerate(stream):
        np.testing.assert_array_equal(back.images(i)[1], f.cam1)
    np.testing.assert_array_equal(back.imu, seq.imu[seq.imu[:, 0] <= seq.frame_times[-1]])
    mono = BagSequence(tmp_path / "s", topics={"cam0": CERBERUS.cam0, "imu": CERBERUS.imu},
                       calibration=seq.calibration.replace(cameras=seq.calibration.cameras[:1]))
    a, b = mono.images(2)
    np.testing.assert_array_equal(a, stream[2].cam0)
    np.testing.assert_array_equal(b, a)


def test_iter_images_streams_in_order_without_cache(tmp_path):
    seq = tiny_sequence()
    export_bag(seq, tmp_path / "i.bag", image_format="png")
    back = BagSequence(tmp_path / "i.bag", cache=False)
    seen = [i for i, a, b in back.iter_images() if np.array_equal(a, seq.images(i)[0]) and np.array_equal(b, seq.images(i)[1])]
    assert seen == list(range(len(seq)))


@pytest.mark.parametrize("compression", [None, "lz4"])
def test_unusable_cache_folder_falls_back_to_reading_the_bag(tmp_path, monkeypatch, compression):
    seq = tiny_sequence(n=6)
    export_bag(seq, tmp_path / "f.bag", compression=compression)
    (tmp_path / "not_a_dir").write_text("")
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "not_a_dir" / "cache"))
    with pytest.warns(UserWarning, match="frame cache unavailable"):
        back = BagSequence(tmp_path / "f.bag")
    assert back._cache is None and back._direct is None
    assert_same_sequence(seq, back)


def _open_and_sum(path: str, cache_root: str) -> tuple[int, str]:
    import os

    os.environ["VIO_GYM_CACHE"] = cache_root
    seq = BagSequence(path)
    total = sum(int(seq.images(i)[s].astype(np.int64).sum()) for i in range(len(seq)) for s in (0, 1))
    return total, seq.fingerprint()


@pytest.mark.parametrize("compression", [None, "lz4"])
def test_processes_opening_one_bag_at_once_agree(tmp_path, compression):
    import multiprocessing as mp

    seq = tiny_sequence(n=30)
    export_bag(seq, tmp_path / "m.bag", compression=compression)
    want = sum(int(np.stack(seq.images(i)).astype(np.int64).sum()) for i in range(len(seq)))
    ctx = mp.get_context("spawn")
    with ctx.Pool(3) as pool:  # cold cache: all three race to fill the same entry
        got = pool.starmap(_open_and_sum, [(str(tmp_path / "m.bag"), str(tmp_path / "cache"))] * 3)
    assert {g[0] for g in got} == {want} and len({g[1] for g in got}) == 1
