"""The kit's shared frame buffer: a stereo pair handed to the worker through ``/dev/shm``."""

from __future__ import annotations

import numpy as np
import pytest
from vio_gym_adapters.native import frames


@pytest.fixture
def shared():
    if not frames.available():
        pytest.skip("no writable /dev/shm on this machine")
    buf = frames.SharedFrames((48, 64), (48, 64))
    yield buf
    buf.unlink()


def test_a_pair_written_by_the_adapter_reads_back_in_the_worker_bit_for_bit(shared):
    rng = np.random.default_rng(0)
    worker_side = frames.attach(str(shared.path))
    shared.unlink()  # as the adapter does once the worker has mapped it: nothing is left behind
    assert not shared.path.exists()
    for _ in range(3):
        left = rng.integers(0, 256, (48, 64), dtype=np.uint8)
        right = rng.integers(0, 256, (48, 64), dtype=np.uint8)
        shapes = shared.write(left, right)
        assert shapes == ((48, 64), (48, 64))
        a, b = frames.views(worker_side, *shapes)
        assert np.array_equal(a, left) and np.array_equal(b, right)


def test_a_pair_that_does_not_fit_goes_in_the_request(shared):
    big = np.zeros((96, 64), dtype=np.uint8)
    assert shared.write(big, big) is None
    assert shared.write(np.zeros((48, 64), np.float32), np.zeros((48, 64), np.float32)) is None
    small = np.ones((24, 64), dtype=np.uint8)
    a, b = frames.views(frames.attach(str(shared.path)), *shared.write(small, 2 * small))
    assert a.shape == (24, 64) and np.all(a == 1) and np.all(b == 2)


def test_the_worker_maps_only_a_vio_gym_frame_buffer(tmp_path):
    (tmp_path / "other").write_bytes(b"\0" * 16)
    with pytest.raises(ValueError, match="not a vio_gym frame buffer"):
        frames.attach(str(tmp_path / "other"))
    with pytest.raises(ValueError, match="not a vio_gym frame buffer"):
        frames.attach(str(frames.SHM_DIR / ".." / "vio_gym_frames_0"))
