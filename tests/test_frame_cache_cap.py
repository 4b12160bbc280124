"""The frame cache's size cap (``VIO_GYM_CACHE_MAX``): least recently used entries go,
what comes back re-renders bit for bit, and ``vio-gym cache info|prune`` show and empty it."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest

from vio_gym.cli import main
from vio_gym.data import open_sequence
from vio_gym.data.frame_cache import FrameCache, cache_entries, cache_key, parse_size
from vio_gym.errors import VioGymError

MB = 1024**2


def _disk_use(root) -> int:
    total = 0
    for folder, _, files in os.walk(root):
        for f in files:
            total += os.lstat(os.path.join(folder, f)).st_blocks * 512
    return total


def _render_all(seed: int, duration: float) -> tuple[str, int]:
    seq = open_sequence("synthetic/tunnel", seed=seed, duration=duration)
    h = hashlib.sha256()
    for i in range(len(seq)):
        left, right = seq.images(i)
        h.update(left.tobytes())
        h.update(right.tobytes())
    seq.close()
    return h.hexdigest(), len(seq)


@pytest.mark.parametrize("text, expected", [("200M", 200 * MB), ("1.5GiB", int(1.5 * 1024**3)),
                                            ("500MB", 500 * MB), ("4096", 4096), ("0", None), ("none", None)])
def test_sizes_are_read_as_powers_of_1024(text, expected):
    assert parse_size(text) == expected


@pytest.mark.parametrize("text", ["-5M", "lots", "1e400", "nan"])
def test_a_bad_size_is_refused(text):
    with pytest.raises(VioGymError, match="VIO_GYM_CACHE_MAX"):
        parse_size(text)


def test_entries_are_evicted_least_recently_used_first(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE_MAX", "3M")
    frames = []
    for k in range(3):  # three 1.5 MB entries under a 3 MB cap
        c = FrameCache("t", cache_key({"k": k}), shape=(1024, 1536), dtype=np.uint8, count=1, root=tmp_path)
        c.put(0, np.full((1024, 1536), k, np.uint8))
        frames.append(c)
    left = {e.key for e in cache_entries(tmp_path)}
    assert left == {cache_key({"k": 2})} or left == {cache_key({"k": 1}), cache_key({"k": 2})}
    assert cache_key({"k": 0}) not in left  # the oldest went first
    assert int(frames[0].get(0)[0, 0]) == 0  # a holder of an evicted entry still reads valid frames
    assert _disk_use(tmp_path) <= 3 * MB


@pytest.mark.slow
def test_a_200_mb_cap_holds_two_sequences_and_the_evicted_one_rerenders_identically(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("VIO_GYM_CACHE_MAX", "200M")
    first, n = _render_all(seed=11, duration=7.0)  # 141 stereo pairs of 720x540: ~110 MB
    assert n * 2 * 720 * 540 > 100 * MB
    assert _disk_use(tmp_path / "cache") <= 200 * MB
    _render_all(seed=12, duration=7.0)  # together more than the cap: the first is evicted
    assert _disk_use(tmp_path / "cache") <= 200 * MB
    seeds = {e.meta.get("seed") for e in cache_entries(tmp_path / "cache", details=True)}
    assert 11 not in seeds and 12 in seeds
    again, _ = _render_all(seed=11, duration=7.0)  # rendered anew
    assert again == first
    assert _disk_use(tmp_path / "cache") <= 200 * MB

    assert main(["cache", "info"]) == 0
    assert main(["cache", "prune"]) == 0
    assert cache_entries(tmp_path / "cache") == []
    assert _disk_use(tmp_path / "cache") == 0


def test_cache_info_lists_entries_and_prune_empties(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path))
    c = FrameCache("demo", cache_key({"x": 1}), shape=(4, 4), dtype=np.uint8, count=2, meta={"what": "demo"})
    c.put(0, np.ones((4, 4), np.uint8))
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert f"demo/{cache_key({'x': 1})}" in out and "1/2 frames" in out and "what=demo" in out
    assert main(["cache", "prune"]) == 0
    assert "evicted 1 entries" in capsys.readouterr().out
    assert cache_entries(tmp_path) == []


def test_a_record_stores_only_its_own_bytes_of_a_frame(tmp_path):
    from vio_gym.errors import StoreError

    cache = FrameCache("records", cache_key({"records": 1}), shape=(8 * 1024**2,), dtype=np.uint8, count=4,
                       root=tmp_path / "c")
    record = bytes(range(256)) * 16  # 4 KiB of an 8 MiB frame
    assert cache.try_put_prefix(2, record)
    assert cache.has(2) and not cache.has(1)
    assert bytes(cache.get(2)[: len(record)]) == record
    data = cache.dir / "data.bin"
    assert data.stat().st_size == 4 * 8 * 1024**2
    assert data.stat().st_blocks * 512 < 1024**2  # the rest of the frame holds no disk
    with pytest.raises(StoreError, match="does not fit"):
        cache.try_put_prefix(0, bytes(8 * 1024**2 + 1))
    frames = FrameCache("frames", cache_key({"frames": 1}), shape=(2, 4), dtype=np.uint16, count=1,
                        root=tmp_path / "c")
    with pytest.raises(StoreError, match="flat uint8"):
        frames.try_put_prefix(0, b"1234")
