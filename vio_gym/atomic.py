"""Atomic file writes: a reader sees the old file or the whole new one, never a part.

Write watchers (:func:`add_write_watcher`; :class:`vio_gym.output_folder.OwnedOutput`
is one) see every write into the folders they cover: they may refuse it before anything
is replaced, and they learn the SHA-256 of what was written.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO, Protocol


class WriteWatcher(Protocol):
    def covers(self, path: str | os.PathLike[str]) -> bool: ...
    def check(self, path: str | os.PathLike[str]) -> None: ...
    def record(self, path: str | os.PathLike[str], sha256: str, size: int) -> None: ...


_WATCHERS: list[WriteWatcher] = []
_WATCHERS_LOCK = threading.Lock()


def add_write_watcher(watcher: WriteWatcher) -> None:
    """Let ``watcher`` check (before) and record (after) the writes into what it covers."""
    with _WATCHERS_LOCK:
        _WATCHERS.append(watcher)


def remove_write_watcher(watcher: WriteWatcher) -> None:
    with _WATCHERS_LOCK:
        if watcher in _WATCHERS:
            _WATCHERS.remove(watcher)


def _digest_file(fh: IO[bytes]) -> tuple[str, int]:
    fh.seek(0)
    h = hashlib.sha256()
    size = 0
    while chunk := fh.read(1 << 20):
        h.update(chunk)
        size += len(chunk)
    return h.hexdigest(), size


def _umask() -> int:
    # read once at import: os.umask can only be read by setting it
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _umask()


def atomic_write(
    path: str | os.PathLike[str],
    data: bytes | str | Callable[[IO[bytes]], None],
) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename).

    ``data`` is bytes, text (UTF-8) or a callable that writes into a binary file object.
    The parent folder is created if needed. The file gets the permissions a plain
    ``open(path, "w")`` would give it (a replaced file keeps its own). Returns the final path.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _WATCHERS_LOCK:
        watchers = [w for w in _WATCHERS if w.covers(path)]
    for w in watchers:
        w.check(path)  # refused before anything is written
    digest: tuple[str, int] | None = None
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode open() would (or the replaced file's)
        try:
            mode = os.stat(path).st_mode & 0o7777
        except OSError:
            mode = 0o666 & ~_UMASK
        os.fchmod(fd, mode)
        with os.fdopen(fd, "w+b" if watchers else "wb") as fh:
            if callable(data):
                data(fh)
            elif isinstance(data, str):
                fh.write(data.encode("utf-8"))
            else:
                fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
            if watchers:
                digest = _digest_file(fh)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    if digest is not None:
        for w in watchers:
            w.record(path, *digest)
    return path
