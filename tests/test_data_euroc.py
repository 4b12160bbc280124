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
    png = sorted((root / "mav0" / "cam0" / "data").iterdir())[2]
    png.unlink()  # a second reader gets frame 2 from the cache, not from the file
    b = EurocSequence(root)
    np.testing.assert_array_equal(b.images(2)[0], seq.images(2)[0])
    assert not b.images(2)[0].flags.writeable
