"""The frame cache deletes only what it can prove it wrote: ``vio-gym cache prune`` and the
eviction under ``VIO_GYM_CACHE_MAX`` leave a user's folder alone, keep anything in the cache
that is not provably an entry of vio_gym's, and a full disk under the cache is an
``OSError`` (the run goes on without storing), never a ``SIGBUS``."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from vio_gym.cli import main
from vio_gym.data.frame_cache import (
    CacheFolderError,
    FrameCache,
    cache_entries,
    cache_key,
    cache_root_owned,
    entry_files,
    prune_cache,
)


def _user_folder(path):
    """A folder of the user's shaped like cache entries (X/Y/meta.json)."""
    (path / "photos" / "2020").mkdir(parents=True)
    (path / "photos" / "2020" / "meta.json").write_text('{"album": "holidays"}')
    (path / "photos" / "2020" / "beach.jpg").write_bytes(b"\xff\xd8 my photo")
    (path / "thesis.tex").write_text("chapter 1")
    return sorted(p.relative_to(path) for p in path.rglob("*"))


def _entry(root, k, nbytes=1024):
    c = FrameCache("t", cache_key({"k": k}), shape=(nbytes,), dtype=np.uint8, count=1, root=root)
    c.put(0, np.full(nbytes, k, np.uint8))
    c.save_arrays("index", t=np.arange(3.0))
    c.close()
    return c.dir


def test_prune_in_a_users_folder_deletes_nothing(tmp_path, monkeypatch, capsys):
    before = _user_folder(tmp_path)
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path))
    assert main(["cache", "prune"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "prune deletes nothing here" in err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert prune_cache(0, tmp_path) == []  # the library call too


def test_a_run_with_a_capped_cache_in_a_users_folder_leaves_it_alone(tmp_path, monkeypatch, capsys):
    user = tmp_path / "user"
    user.mkdir()
    before = _user_folder(user)
    monkeypatch.setenv("VIO_GYM_CACHE", str(user))
    monkeypatch.setenv("VIO_GYM_CACHE_MAX", "1")  # eviction would run at every entry opened
    with pytest.warns(UserWarning, match="frame cache unavailable"):
        assert main(["run", "gt_replay", "synthetic/straight", "--duration", "0.2"]) == 0
    assert "outcome    ok" in capsys.readouterr().out
    # nothing deleted, and nothing of vio-gym's written into the user's folder either
    assert sorted(p.relative_to(user) for p in user.rglob("*")) == before
    with pytest.raises(CacheFolderError, match="VIO_GYM_CACHE"):
        FrameCache("t", "k", shape=(1,), dtype=np.uint8, count=1, root=user)


def test_prune_evicts_its_entries_and_keeps_what_is_not_provably_its_own(tmp_path, monkeypatch, capsys):
    root = tmp_path / "cache"
    monkeypatch.setenv("VIO_GYM_CACHE", str(root))
    ours = [_entry(root, k) for k in range(3)]
    assert cache_root_owned(root) and all(entry_files(d) is not None for d in ours)
    # a folder of the user's shaped as an entry, inside the cache
    user = root / "notes" / "2024"
    user.mkdir(parents=True)
    (user / "meta.json").write_text('{"shape": [1], "dtype": "|u1", "count": 1}')
    (user / "data.bin").write_bytes(b"x")
    (user / "filled.bin").write_bytes(b"\x01")
    # an entry of vio-gym's to which the user added a file
    (ours[1] / "README.txt").write_text("my note about this entry")
    # a copy of an entry (the files are equal, but they are not the files vio-gym made)
    copy = ours[2].with_name("copied")
    shutil.copytree(ours[2], copy)
    assert entry_files(copy) is None
    assert main(["cache", "info"]) == 0
    info = capsys.readouterr().out
    assert info.count("kept: not provably vio-gym's") == 3
    assert main(["cache", "prune"]) == 0
    out = capsys.readouterr().out
    assert "evicted 2 entries" in out and "3 entries kept" in out
    assert not ours[0].exists() and not ours[2].exists()
    assert (user / "meta.json").is_file() and (user / "data.bin").read_bytes() == b"x"
    assert (ours[1] / "README.txt").is_file() and (ours[1] / "data.bin").is_file()
    assert copy.is_dir()


def test_a_copied_marker_makes_no_folder_a_cache(tmp_path, monkeypatch, capsys):
    root = tmp_path / "cache"
    _entry(root, 0)
    user = tmp_path / "user"
    user.mkdir()
    before = _user_folder(user)
    for marker in root.glob(".vio_gym_cache*"):
        shutil.copy(marker, user / marker.name)
    before = sorted(p.relative_to(user) for p in user.rglob("*"))
    assert not cache_root_owned(user)
    monkeypatch.setenv("VIO_GYM_CACHE", str(user))
    assert main(["cache", "prune"]) == 2
    capsys.readouterr()
    assert sorted(p.relative_to(user) for p in user.rglob("*")) == before


def test_eviction_under_the_cap_still_goes_least_recently_used_first(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE_MAX", "3K")
    dirs = [_entry(tmp_path, k, 1024) for k in range(2)]
    user = tmp_path / "t" / "mine"  # shaped like an entry, older than all: never evicted
    user.mkdir()
    (user / "meta.json").write_text("{}")
    os.utime(user / "meta.json", (1, 1))
    _entry(tmp_path, 2, 1024)
    assert not dirs[0].exists() and (user / "meta.json").is_file()
    assert cache_key({"k": 2}) in {e.key for e in cache_entries(tmp_path)}


def test_side_arrays_are_listed_by_their_hash_and_read_back(tmp_path):
    c = FrameCache("t", "k", shape=(4,), dtype=np.uint8, count=2, root=tmp_path)
    assert c.load_arrays("index") is None
    c.save_arrays("index", t=np.arange(5.0), locs=np.arange(6).reshape(3, 2))
    npz = c.dir / "index.npz"
    first = npz.read_bytes()
    c.save_arrays("index", t=np.arange(5.0), locs=np.arange(6).reshape(3, 2))
    assert npz.read_bytes() == first  # the same arrays, the same bytes: racing savers agree
    got = c.load_arrays("index")
    assert np.array_equal(got["t"], np.arange(5.0)) and got["locs"].shape == (3, 2)
    assert entry_files(c.dir) == ["data.bin", "filled.bin", "index.npz", "meta.json"]
    blob = npz.read_bytes()
    npz.write_bytes(blob[:100] + bytes([blob[100] ^ 1]) + blob[101:])  # changed: not provably vio-gym's
    assert entry_files(c.dir) is None


_FULL_DISK = textwrap.dedent("""
    import errno, sys, numpy as np, warnings
    from vio_gym.data.frame_cache import FrameCache
    c = FrameCache("t", "k", shape=(512, 1024), dtype=np.uint8, count=8, root=sys.argv[1])
    try:
        for i in range(8):
            c.put(i, np.full((512, 1024), i + 1, np.uint8))
    except OSError as exc:
        print("put", i, errno.errorcode[exc.errno])
    assert c.has(0) and not c.has(7) and int(c.get(0)[5, 5]) == 1
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        frame = c.get_or_compute(7, lambda i: np.full((512, 1024), 9, np.uint8))
    print("computed", int(frame[0, 0]), c.has(7), "full disk" in str(w[0].message))
""")


def _on_tiny_disk(size: str, *cmd: str, cwd=None) -> subprocess.CompletedProcess:
    """``cmd`` in a private mount namespace with a ``size`` tmpfs at $DISK (root only)."""
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) to make a small file system")
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=1m tmpfs /mnt"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({probe.stderr.strip()})")
    script = 'mount -t tmpfs -o size="$0" tmpfs /mnt && exec "$@"'
    env = dict(os.environ, VIO_GYM_CACHE="/mnt/cache")
    return subprocess.run(["unshare", "-m", "sh", "-c", script, size, *cmd], capture_output=True, text=True,
                          env=env, cwd=cwd)


def test_a_full_disk_under_the_cache_is_enospc_not_sigbus():
    proc = _on_tiny_disk("2m", sys.executable, "-c", _FULL_DISK, "/mnt/cache")
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])  # -7 was SIGBUS
    lines = proc.stdout.split("\n")
    assert lines[0].startswith("put ") and lines[0].endswith(" ENOSPC") and lines[0] != "put 0 ENOSPC"
    assert lines[1] == "computed 9 False True"
    assert errno.ENOSPC  # the name the child printed


@pytest.mark.slow
def test_vio_gym_run_with_its_cache_on_a_full_disk_finishes_ok():
    proc = _on_tiny_disk("3m", sys.executable, "-m", "vio_gym.cli", "run", "gt_replay", "synthetic/straight",
                         "--duration", "0.3")
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])  # was -7: killed by SIGBUS
    assert "outcome    ok" in proc.stdout and "full disk" in proc.stderr
