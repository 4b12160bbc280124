"""EuRoC/ASL folders: reading the layout, and the exporter's round trip."""

from __future__ import annotations

import numpy as np
import pytest
from data_helpers import tiny_sequence

from vio_gym.data import open_sequence
from vio_gym.data.euroc import EurocSequence
from vio_gym.data.export import Frame, export_euroc, frames_of
from vio_gym.errors import SequenceError


def test_euroc_round_trip_is_bit_exact(tmp_path):
    seq = tiny_sequence()
    root = export_euroc(seq, tmp_path / "MH_test")
    assert (root / "mav0" / "cam0" / "data.csv").read_text().startswith("#timestamp [ns],filename")
    back = open_sequence(f"euroc:{root}")
    assert back.id == "euroc/MH_test"
    np.testing.assert_array_equal(back.frame_times, seq.frame_times)
    np.testing.assert_array_equal(back.imu, seq.imu)
    for i in range(len(seq)):
        for a, b in zip(back.images(i), seq.images(i)):
            np.testing.assert_array_equal(a, b)
    assert back.calibration == seq.calibration  # incl. T_B_G from the ground truth's T_BS
    np.testing.assert_array_equal(back.ground_truth.t, seq.ground_truth.t)
    np.testing.assert_array_equal(back.ground_truth.positions, seq.ground_truth.positions)
    np.testing.assert_allclose(back.ground_truth.T, seq.ground_truth.T, atol=1e-15)
    assert back.fingerprint() == EurocSequence(root / "mav0").fingerprint()


def test_euroc_from_stream_and_ground_truth_override(tmp_path):
    seq = tiny_sequence(n=5)
    stream = [Frame(f.t, 255 - f.cam0, f.cam1, f.imu) for f in frames_of(seq)]
    root = export_euroc(stream, tmp_path / "s", calibration=seq.calibration)
    seq.ground_truth.to_tum(tmp_path / "gt.tum")
    back = EurocSequence(root, ground_truth=tmp_path / "gt.tum", start=seq.frame_times[1])
    assert len(back) == 4
    np.testing.assert_array_equal(back.images(0)[0], stream[1].cam0)
    assert len(back.ground_truth) == len(seq.ground_truth)


def test_euroc_image_size_mismatch_is_named(tmp_path):
    import cv2

    seq = tiny_sequence(n=3)
    root = export_euroc(seq, tmp_path / "e")
    first = sorted((root / "mav0" / "cam1" / "data").iterdir())[0]
    cv2.imwrite(str(first), np.zeros((10, 10), np.uint8))
    with pytest.raises(SequenceError) as exc:
        open_sequence(f"euroc:{root}")
    assert first.name in str(exc.value) and "10x10" in str(exc.value) and "cam1.resolution" in str(exc.value)


def test_not_an_euroc_folder(tmp_path):
    with pytest.raises(SequenceError, match="no mav0/cam0"):
        open_sequence(f"euroc:{tmp_path}")


def test_euroc_frames_are_cached_once_decoded(tmp_path):
    seq = tiny_sequence(n=4)
    root = export_euroc(seq, tmp_path / "c")
    a = EurocSequence(root)
    a.images(2)
    assert a._cache.has(2) and not a._cache.has(1)
    b = EurocSequence(root)  # a second reader gets frame 2 from the cache (a read-only view)
    assert b._cache.has(2) and not b._cache.has(1)
    np.testing.assert_array_equal(b.images(2)[0], seq.images(2)[0])
    assert not b.images(2)[0].flags.writeable and b.images(1)[0].flags.writeable


def test_perturbed_env_stream_exports_and_reads_back(tmp_path):
    from vio_gym.env import VioEnv
    from vio_gym.estimator import Estimate, Status
    from vio_gym.wrappers import perturb

    seq = tiny_sequence(n=10)
    env = perturb(VioEnv(seq, init_timeout=1e9),
                  [{"name": "ImuBias", "sensor": "gyro", "x": 0.4}, {"Occlusion": {"rate": "30 %", "dynamics": 2}}])
    obs, info = env.reset(seed=0)
    frames = [Frame.from_observation(obs)]
    idle = Estimate(np.eye(4), Status.NOT_INITIALIZED).to_action()
    while True:
        obs, _r, terminated, truncated, _i = env.step(idle)
        if terminated or truncated:
            break
        frames.append(Frame.from_observation(obs))
    root = export_euroc(iter(frames), tmp_path / "perturbed", calibration=info["calibration"])
    back = open_sequence(f"euroc:{root}")
    assert len(back) == len(frames) == len(seq)
    for i, f in enumerate(frames):
        np.testing.assert_array_equal(back.images(i)[0], f.cam0)
    assert any(not np.array_equal(f.cam0, seq.images(i)[0]) for i, f in enumerate(frames))  # occluded
    np.testing.assert_array_equal(back.imu, np.concatenate([f.imu for f in frames]))
    assert not np.array_equal(back.imu[:, 1:4], seq.imu_between(-np.inf, seq.frame_times[-1])[-len(back.imu):, 1:4])
