"""The on-disk frame cache: round trip, validation, several processes, the synthetic use."""

from __future__ import annotations

import multiprocessing as mp
import os
from pathlib import Path

import numpy as np
import pytest

from vio_gym.data import open_sequence
from vio_gym.data.frame_cache import FrameCache, cache_key, cache_root
from vio_gym.errors import StoreError


def _frame(i, shape=(2, 8, 6)):
    return (np.arange(np.prod(shape)).reshape(shape) + 7 * i).astype(np.uint8)


def test_round_trip_and_read_only(tmp_path):
    c = FrameCache("t", "k1", shape=(2, 8, 6), dtype=np.uint8, count=4, root=tmp_path)
    assert not c.has(2) and list(c.missing()) == [0, 1, 2, 3]
    c.put(2, _frame(2))
    got = c.get(2)
    assert np.array_equal(got, _frame(2)) and not got.flags.writeable
    with pytest.raises(KeyError):
        c.get(1)
    assert list(c.missing()) == [0, 1, 3] and not c.complete
    assert np.array_equal(c.get_or_compute(1, _frame), _frame(1))
    with pytest.raises(IndexError):
        c.has(4)
    with pytest.raises(StoreError):
        c.put(0, np.zeros((2, 8, 5), np.uint8))
    # a second handle (another reader) sees the frames
    d = FrameCache("t", "k1", shape=(2, 8, 6), dtype=np.uint8, count=4, root=tmp_path)
    assert d.has(2) and np.array_equal(d.get(1), _frame(1))


def test_reopening_with_another_layout_is_refused(tmp_path):
    FrameCache("t", "k2", shape=(4, 4), dtype=np.uint8, count=3, root=tmp_path)
    with pytest.raises(StoreError, match="shape"):
        FrameCache("t", "k2", shape=(4, 5), dtype=np.uint8, count=3, root=tmp_path)
    with pytest.raises(StoreError, match="dtype"):
        FrameCache("t", "k2", shape=(4, 4), dtype=np.float32, count=3, root=tmp_path)


def test_truncated_entry_is_reported(tmp_path):
    c = FrameCache("t", "k3", shape=(4, 4), dtype=np.uint8, count=3, root=tmp_path)
    c.close()
    os.truncate(c.dir / "data.bin", 10)
    with pytest.raises(StoreError, match="truncated"):
        FrameCache("t", "k3", shape=(4, 4), dtype=np.uint8, count=3, root=tmp_path)


def test_bad_keys_are_refused(tmp_path):
    for key in ("", "../x", ".hidden", "a/b"):
        with pytest.raises(StoreError):
            FrameCache("t", key, shape=(1,), dtype=np.uint8, count=1, root=tmp_path)


def test_cache_key_is_canonical():
    assert cache_key({"a": 1, "b": [1, 2]}) == cache_key({"b": [1, 2], "a": 1})
    assert cache_key({"a": 1}) != cache_key({"a": 2})
    assert cache_key({"x": np.float64(0.5)}) == cache_key({"x": 0.5})


def test_root_follows_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "here"))
    assert cache_root() == tmp_path / "here"
    c = FrameCache("t", "k4", shape=(3,), dtype=np.uint8, count=2)
    assert Path(c.dir).is_relative_to(tmp_path / "here")
    monkeypatch.delenv("VIO_GYM_CACHE")
    assert cache_root() == Path.home() / ".cache" / "vio_gym"


def _writer(root, start, step, count):
    c = FrameCache("mp", "shared", shape=(2, 8, 6), dtype=np.uint8, count=count, root=root)
    for i in range(start, count, step):
        c.put(i, _frame(i))
    # read everything that is complete; a complete frame is never torn
    for i in range(count):
        if c.has(i):
            assert np.array_equal(c.get(i), _frame(i))


def test_several_processes_fill_one_entry(tmp_path):
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(str(tmp_path), k, 2, 60)) for k in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    c = FrameCache("mp", "shared", shape=(2, 8, 6), dtype=np.uint8, count=60, root=tmp_path)
    assert c.complete
    assert all(np.array_equal(c.get(i), _frame(i)) for i in range(60))


def test_synthetic_frames_are_read_back_without_rendering():
    first = open_sequence("synthetic/straight", seed=0, duration=1.0)
    want = [np.array(x) for x in first.images(4)]
    second = open_sequence("synthetic/straight", seed=0, duration=1.0)
    got = second.images(4)
    assert second._renderers is None  # served by the cache: no renderer was built
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    # a sequence of another duration in the same minute shares the entry
    third = open_sequence("synthetic/straight", seed=0, duration=3.0)
    assert np.array_equal(third.images(4)[1], want[1]) and third._renderers is None


def test_unwritable_cache_folder_falls_back_to_rendering(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("VIO_GYM_CACHE", str(blocker / "cache"))
    seq = open_sequence("synthetic/straight", seed=0, duration=0.5)
    with pytest.warns(UserWarning, match="frame cache unavailable"):
        left, _ = seq.images(1)
    assert np.array_equal(left, seq.render(1)[0])


def test_sequences_pickle_without_their_buffers():
    import pickle

    seq = open_sequence("synthetic/straight", seed=0, duration=0.5)
    seq.images(0)
    blob = pickle.dumps(seq)
    assert len(blob) < 5_000_000
    other = pickle.loads(blob)
    assert other.fingerprint() == seq.fingerprint()
    assert np.array_equal(other.images(0)[0], seq.images(0)[0])
