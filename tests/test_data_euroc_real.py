"""A real EuRoC corpus: the first 4.75 s of V1_01_easy (``../shared/data/euroc_v1_01_micro``).

Data nobody on this project wrote: 95 stereo pairs at 20 Hz, an IMU file of the whole
145.6 s, the vicon2gt ground truth of OpenVINS, and a cam1/data.csv that lists four rows
more than cam1/data holds. Opened through the EuRoC source it must equal the files (bit
for bit, to the nanosecond), survive ROS 1, ROS 2 sqlite3 and MCAP bags unchanged, and
the estimators must meet it honestly: the reference VIOs initialise from the static start
and stay put; ORB-SLAM3's stereo-inertial mode does not initialise without motion, which
is an answer, not an error. Every test skips where the folder is absent.
"""

from __future__ import annotations

import csv
import math

import cv2
import numpy as np
import pytest
import yaml

from vio_gym.data import open_sequence
from vio_gym.data.export import export_bag
from vio_gym.data.rosbag import BagSequence
from vio_gym.env import VioEnv
from vio_gym.errors import DataWarning, SequenceError
from vio_gym.estimators import make_estimator
from vio_gym.run import run_episode


def rows(path):
    with open(path, newline="") as fh:
        return [r for r in csv.reader(fh) if r and not r[0].startswith("#")]


@pytest.fixture
def micro(shared_data):
    return shared_data / "euroc_v1_01_micro" / "mav0"


@pytest.fixture
def seq(micro):
    with pytest.warns(DataWarning, match=r"cam1/data.csv: filename: 4 of 99 rows name an image that is not in data/"):
        s = open_sequence(f"euroc:{micro.parent}")
    yield s
    s.close()


def test_frames_equal_the_files_bit_for_bit(seq, micro):
    cam0 = rows(micro / "cam0" / "data.csv")
    assert len(seq) == len(cam0) == 95
    ns = np.array([int(r[0]) for r in cam0], dtype=np.int64)
    np.testing.assert_array_equal(seq.frame_stamps_ns, ns)
    np.testing.assert_array_equal(seq.frame_times, ns / 1e9)
    for i, r in enumerate(cam0):
        a, b = seq.images(i)
        np.testing.assert_array_equal(a, cv2.imread(str(micro / "cam0" / "data" / r[1]), cv2.IMREAD_UNCHANGED))
        np.testing.assert_array_equal(b, cv2.imread(str(micro / "cam1" / "data" / r[1]), cv2.IMREAD_UNCHANGED))
    assert a.shape == (480, 752) and a.dtype == np.uint8


def test_imu_and_ground_truth_equal_the_files(seq, micro):
    imu = rows(micro / "imu0" / "data.csv")
    assert seq.imu.shape == (len(imu), 7) == (29120, 7)  # the whole 145.6 s, as the file holds it
    np.testing.assert_array_equal(seq.imu_stamps_ns, [int(r[0]) for r in imu])
    np.testing.assert_array_equal(seq.imu[:, 1:], [[float(x) for x in r[1:7]] for r in imu])
    gt = rows(micro / "state_groundtruth_estimate0" / "data.csv")
    truth = seq.ground_truth
    assert len(truth) == len(gt) == 2895
    np.testing.assert_array_equal(truth.ns, [int(r[0]) for r in gt])
    np.testing.assert_array_equal(truth.t, truth.ns / 1e9)
    np.testing.assert_array_equal(truth.positions, [[float(x) for x in r[1:4]] for r in gt])
    q_file = np.array([[float(x) for x in r[4:8]] for r in gt])[:, [1, 2, 3, 0]]  # w x y z -> x y z w
    q_file /= np.linalg.norm(q_file, axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.sum(truth.quaternions * q_file, axis=1)), 1.0, atol=1e-15)
    np.testing.assert_array_equal(seq.calibration.T_B_G, np.eye(4))  # vicon2gt gives the IMU pose


def test_calibration_equals_the_sensor_files(seq, micro):
    cal = seq.calibration
    for k, cam in enumerate(cal.cameras):
        d = yaml.safe_load((micro / f"cam{k}" / "sensor.yaml").read_text().split("\n", 1)[1])
        assert cam.resolution == tuple(d["resolution"]) == (752, 480)
        assert cam.intrinsics == tuple(d["intrinsics"])
        assert cam.distortion_model == "radtan" and cam.distortion == tuple(d["distortion_coefficients"])
        np.testing.assert_array_equal(cam.T_B_C.reshape(-1), d["T_BS"]["data"])
    d = yaml.safe_load((micro / "imu0" / "sensor.yaml").read_text().split("\n", 1)[1])
    assert (cal.imu.rate, cal.imu.gyro_noise_density, cal.imu.gyro_random_walk, cal.imu.accel_noise_density,
            cal.imu.accel_random_walk) == (d["rate_hz"], d["gyroscope_noise_density"], d["gyroscope_random_walk"],
                                           d["accelerometer_noise_density"], d["accelerometer_random_walk"])
    assert cal.baseline == pytest.approx(0.110, abs=1e-3)


def test_rows_without_a_file_are_refused_when_strict(micro):
    with pytest.raises(SequenceError) as exc:
        open_sequence(f"euroc:{micro.parent}", strict=True)
    assert exc.value.file.endswith("cam1/data.csv") and exc.value.field == "filename" and exc.value.line == 97


@pytest.mark.parametrize("ros_version, storage", [(1, None), (2, "sqlite3"), (2, "mcap")])
def test_round_trips_through_the_three_bag_flavours(seq, tmp_path, ros_version, storage):
    path = tmp_path / ("v1_01.bag" if ros_version == 1 else f"v1_01_{storage}")
    export_bag(seq, path, ros_version=ros_version, storage=storage or "mcap")
    back = BagSequence(path)
    try:
        assert len(back) == len(seq)
        np.testing.assert_array_equal(back.frame_stamps_ns, seq.frame_stamps_ns)
        np.testing.assert_array_equal(back.frame_times, seq.frame_times)
        for i in range(len(seq)):
            for a, b in zip(back.images(i), seq.images(i)):
                np.testing.assert_array_equal(a, b)
        # the bag source keeps the IMU within imu_margin (1 s) of the frames: that part, exactly
        keep = np.isin(seq.imu_stamps_ns, back.imu_stamps_ns)
        assert keep.sum() == len(back.imu) > 1100  # 4.7 s of frames, 1 s after them
        np.testing.assert_array_equal(back.imu, seq.imu[keep])
        gt_keep = np.isin(seq.ground_truth.ns, back.ground_truth.ns)
        assert gt_keep.sum() == len(back.ground_truth) > 100
        np.testing.assert_array_equal(back.ground_truth.ns, seq.ground_truth.ns[gt_keep])
        np.testing.assert_array_equal(back.ground_truth.positions, seq.ground_truth.positions[gt_keep])
        np.testing.assert_allclose(back.ground_truth.T, seq.ground_truth.T[gt_keep], atol=1e-15)  # via quaternions
        assert back.calibration == seq.calibration
    finally:
        back.close()


def test_inspect_rates_come_from_the_message_stamps(seq, tmp_path):
    from vio_gym.cli.inspect import inspect_bag

    for name, kw in (("r1.bag", {"ros_version": 1}), ("r2", {"ros_version": 2, "storage": "sqlite3"}),
                     ("r3", {"ros_version": 2, "storage": "mcap"})):
        path = export_bag(seq, tmp_path / name, **kw)
        rates = {r["topic"]: r["rate_hz"] for r in inspect_bag([str(path)])["topics"]}
        assert rates["/alphasense_driver_ros/cam0"] == pytest.approx(20.0, abs=0.05), name
        assert rates["/alphasense_driver_ros/imu"] == pytest.approx(200.0, abs=0.5), name


# -- estimators ----------------------------------------------------------------------------------
def episode(seq, name: str, **config):
    return run_episode(VioEnv(seq), make_estimator(name, **config), seed=0)


@pytest.mark.parametrize("name", ["msckf", "sliding_window"])
def test_reference_vios_initialise_from_the_static_start_and_stay_put(seq, name):
    res = episode(seq, name)
    m = res.metrics
    assert not res.failed and res.exception is None
    ok = np.flatnonzero(res.record.valid)
    assert ok.size > 60 and res.record.t[ok[0]] - seq.frame_times[0] < 2.0  # initialised early
    assert m["ate_rmse"] < 0.01  # less than 1 cm of drift over the 4.7 s
    p = res.online.positions
    assert np.linalg.norm(p[-1] - p[0]) < 0.01  # the drone is still: ~2 mm of truth


def test_baselines_run_on_real_data(seq):
    replay = episode(seq, "gt_replay")
    assert not replay.failed and replay.metrics["ate_rmse"] < 1e-9
    dead = episode(seq, "dead_reckoning")
    assert dead.exception is None and math.isfinite(dead.metrics["ate_rmse"])


def test_orbslam3_does_not_initialise_on_the_static_start_and_says_so(seq, tmp_path_factory):
    pytest.importorskip("pyorbslam3")
    from vio_gym.vocabulary import VocabularySource, build_vocabulary

    # a small vocabulary built from these very frames: plumbing, not accuracy
    voc = build_vocabulary(VocabularySource(sequences=(f"euroc:{seq._mav.parent}",), seeds=(0,),
                                            frames_per_sequence=8),
                           k=8, levels=3, out=tmp_path_factory.mktemp("voc") / "euroc.txt")
    est = make_estimator("orbslam3", vocabulary=str(voc))
    res = run_episode(VioEnv(seq), est, seed=0)
    assert res.exception is None
    assert set(res.record.status.tolist()) == {1}  # NOT_INITIALIZED on every frame
    assert res.final is None and res.metrics["final_source"] == "online"
    assert any("final" in n and "no trajectory" in n for n in res.notes), res.notes
