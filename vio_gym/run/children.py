"""What a run owns beyond its own process: the process groups it started and its work folders.

An estimator that launches a program of its own (an external system: ``roslaunch``, a
shell that forks helpers) starts it in a new process group, so a timeout kills the whole
group. That group is outside the run's own process group, so the harness killing the run
(its timeout, a cancelled sweep) would leave it running as an orphan. Two things close
that gap:

- :func:`register_group` records the group (its leader's pid and kernel start time) in
  the run's scratch folder, which :func:`vio_gym.sweep.isolation.run_isolated` names in
  ``$VIO_GYM_RUN_DIR``; when the run's process ends, however it ends, the harness calls
  :func:`kill_registered_groups` on that folder. A group whose leader's pid now belongs to
  a process with another start time is left alone (the pid was reused).
- :func:`owned_workdir` makes an estimator's work folder inside the run's scratch folder
  (removed with it, whatever killed the run), or, outside a sweep, a folder with an owner
  file (``vio_gym_run_*`` in the temp folder: removed by the next sweep's housekeeping if
  its process was killed before it could remove it).

A sweep killed with SIGKILL takes its runs with it before they can kill their groups;
the next sweep kills those (:func:`kill_groups_of_dead_runs`, the run folders whose owner
is gone) before its housekeeping removes the folders.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
from collections.abc import Callable
from pathlib import Path

# vio_gym.sweep.housekeeping is imported where used: importing vio_gym.sweep here would
# import vio_gym.sweep.isolation, which imports this module

#: Environment variable naming the scratch folder of the run this process executes.
RUN_DIR_ENV = "VIO_GYM_RUN_DIR"
GROUPS_FILE = "process_groups"


def run_dir() -> Path | None:
    """The scratch folder of the run this process executes (None outside an isolated run)."""
    value = os.environ.get(RUN_DIR_ENV)
    if not value:
        return None
    path = Path(value)
    return path if path.is_dir() else None


def register_group(pgid: int, folder: str | os.PathLike[str] | None = None) -> None:
    """Record that this run started process group ``pgid`` (its leader is alive now)."""
    folder = Path(folder) if folder is not None else run_dir()
    if folder is None:
        return
    from vio_gym.sweep.housekeeping import process_start_time

    start = process_start_time(pgid)
    line = f"{int(pgid)} {'' if start is None else start}\n".encode("ascii")
    fd = os.open(folder / GROUPS_FILE, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


def kill_group(pgid: int, start: int | None = None) -> bool:
    """SIGKILL process group ``pgid`` unless its leader's pid was reused (its start time
    differs from ``start``); True if a signal was sent."""
    from vio_gym.sweep.housekeeping import process_start_time

    now = process_start_time(pgid)
    if now is not None and start is not None and now != start:
        return False  # another process has that pid now: not our group
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def kill_registered_groups(folder: str | os.PathLike[str]) -> int:
    """Kill every process group recorded in ``folder`` by :func:`register_group`; the
    number of groups signalled."""
    try:
        text = (Path(folder) / GROUPS_FILE).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError):
        return 0
    killed = 0
    for line in text.splitlines():
        parts = line.split()
        try:
            pgid = int(parts[0])
            start = int(parts[1]) if len(parts) > 1 else None
        except (ValueError, IndexError):
            continue
        if pgid > 1 and pgid != os.getpgid(0):
            killed += kill_group(pgid, start)
    return killed


def owned_workdir(prefix: str, parent: str | os.PathLike[str] | None = None,
                  keep: bool = False) -> tuple[Path, Callable[[], None]]:
    """A new work folder and the function that removes it (idempotent).

    ``parent`` given: the folder goes there (kept after removal is asked for if
    ``keep``). Otherwise it goes in the run's scratch folder when this process executes
    an isolated run (so it goes with the run whatever kills it), else in the temp folder
    with an owner file (``vio_gym_run_*``, the rest of ``prefix`` after ``vio_gym_``).
    """
    from vio_gym.sweep.housekeeping import owned_tempdir

    if keep or parent is not None:
        if parent is not None:
            Path(parent).mkdir(parents=True, exist_ok=True)
        if keep:
            return Path(tempfile.mkdtemp(prefix=prefix, dir=parent)), lambda: None
        stack = contextlib.ExitStack()
        path = stack.enter_context(owned_tempdir(prefix, root=parent))
        return path, stack.close
    scratch = run_dir()
    if scratch is not None:
        path = Path(tempfile.mkdtemp(prefix=prefix, dir=scratch))
        return path, lambda: shutil.rmtree(path, ignore_errors=True)
    stack = contextlib.ExitStack()
    path = stack.enter_context(owned_tempdir("vio_gym_run_" + prefix.removeprefix("vio_gym_")))
    return path, stack.close


def kill_groups_of_dead_runs(root: str | os.PathLike[str] | None = None) -> int:
    """Kill the process groups registered in run scratch folders (``vio_gym_run_*``
    under ``root``, default the temp folder) whose owning process is gone: what a sweep
    killed with SIGKILL could not kill itself. Called before those folders are removed
    (:func:`vio_gym.sweep.housekeeping.remove_stale_tempdirs`); the number of groups
    signalled."""
    from vio_gym.sweep.housekeeping import _owner_alive

    base = Path(root) if root is not None else Path(tempfile.gettempdir())
    try:
        entries = list(os.scandir(base))
    except OSError:
        return 0
    killed = 0
    for entry in entries:
        if not entry.name.startswith("vio_gym_run_"):
            continue
        try:
            if entry.is_symlink() or not entry.is_dir(follow_symlinks=False) or \
                    entry.stat(follow_symlinks=False).st_uid != os.getuid():
                continue
        except OSError:
            continue
        folder = Path(entry.path)
        if (folder / GROUPS_FILE).exists() and not _owner_alive(folder):
            killed += kill_registered_groups(folder)
    return killed
