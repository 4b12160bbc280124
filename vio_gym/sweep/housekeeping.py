"""Temporary folders that say who owns them, and the removal of those whose owner died.

A run's scratch folder (``vio_gym_run_*``) and a local Dask cluster's spill space
(``vio_gym_dask_*``) live in the system temp folder and are removed when their process
ends normally. A process killed with SIGKILL cannot clean up, so every such folder
holds an ``.owner`` file with the pid and the kernel start time of the process that made
it; :func:`remove_stale_tempdirs`, called when a sweep starts, removes the folders whose
owner is gone (a pid reused by another process does not count as the owner: its start
time differs).

vio_gym deletes only what it can prove it made: the owner file names the inode of the
folder it was written for, so a copy of a run folder (``cp -r`` keeps the ``.owner``, not
the inode) is never removed, nor a folder without an owner file, however old.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

#: Prefixes of the temporary folders vio_gym makes (and may remove when stale).
TEMP_PREFIXES = ("vio_gym_run_", "vio_gym_dask_")
OWNER_FILE = ".owner"


def process_start_time(pid: int) -> int | None:
    """The kernel start time of ``pid`` (clock ticks since boot), None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[-1].split()
    except OSError:
        return None
    if fields[0] in ("Z", "X"):  # a zombie is dead, only not reaped yet
        return None
    return int(fields[19])  # field 22 of stat(5); fields[0] is field 3


@contextlib.contextmanager
def owned_tempdir(prefix: str, root: str | os.PathLike[str] | None = None) -> Iterator[Path]:
    """A temporary folder with an owner file naming this process; removed on exit."""
    path = Path(tempfile.mkdtemp(prefix=prefix, dir=root))
    try:
        owner = {"pid": os.getpid(), "start": process_start_time(os.getpid()), "inode": path.stat().st_ino}
        (path / OWNER_FILE).write_text(json.dumps(owner), encoding="utf-8")
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _owner_alive(folder: Path) -> bool:
    """False only if ``folder`` is provably a folder of a process that is gone."""
    try:
        owner = json.loads((folder / OWNER_FILE).read_text(encoding="utf-8"))
        pid, start, inode = int(owner["pid"]), owner.get("start"), owner["inode"]
        if inode != folder.stat().st_ino:
            return True  # an owner file copied with the folder's files: not this folder's
    except (OSError, ValueError, KeyError, TypeError):
        return True  # none, unreadable or of an old version: not provably stale, leave it
    now = process_start_time(pid)
    if now is None:
        return not Path("/proc/self/stat").exists() and process_alive(pid)
    return start is None or now == start


def process_alive(pid: int) -> bool:
    """True if process ``pid`` exists and is not a zombie (killed, not yet reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a killed process not yet reaped still answers kill(pid, 0)
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] not in ("Z", "X")
    except OSError:
        return True


def remove_stale_tempdirs(
    prefixes: Iterable[str] = TEMP_PREFIXES, root: str | os.PathLike[str] | None = None
) -> list[Path]:
    """Remove the temporary folders of ``prefixes`` whose owning process is gone.

    Only folders of this user directly under ``root`` (default: the system temp folder)
    are considered, never a symbolic link, and only those whose owner file was written
    for that very folder (its inode). Returns the folders removed.
    """
    base = Path(root) if root is not None else Path(tempfile.gettempdir())
    prefixes = tuple(prefixes)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(base))
    except OSError:
        return removed
    uid = os.getuid()
    for entry in entries:
        if not entry.name.startswith(prefixes):
            continue
        try:
            if entry.is_symlink() or not entry.is_dir(follow_symlinks=False):
                continue
            if entry.stat(follow_symlinks=False).st_uid != uid:
                continue
        except OSError:
            continue
        folder = Path(entry.path)
        if _owner_alive(folder):
            continue
        shutil.rmtree(folder, ignore_errors=True)
        if not folder.exists():
            removed.append(folder)
    return removed
