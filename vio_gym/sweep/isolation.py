"""Each run in its own process, with a timeout: a crash is the estimator's failure, a kill
from outside or the harness's timeout is an error of the harness.

:func:`run_isolated` starts ``python -m vio_gym.sweep.isolation SPEC OUT`` (a fresh
interpreter, so it works inside Dask and Ray workers, which may not fork children of
their own), waits at most ``timeout`` seconds, and always returns a
:class:`RunRecord`: the child's, or one that says what happened to the child:

- it died of a crash signal of its own code (SIGSEGV, SIGABRT, SIGBUS, SIGFPE, SIGILL,
  SIGSYS, SIGTRAP) or exited without a result (native code calling ``exit()``):
  ``failed``, with the signal and the last lines of its stderr;
- it was killed by any other signal (SIGKILL, SIGTERM, SIGINT, ... from outside the
  run), ran past the harness's ``timeout`` or left an unreadable result: ``error``,
  so a resume runs it again;
- the fork server it was forked from died (the run is lost with it; the next run
  starts a new server), its process could not be started, or the harness's side of it
  raised (reading the spec, writing the record on a full temp disk: exit code
  :data:`HARNESS_EXIT` and one line on its stderr): ``error``;
- SIGBUS whose cause is the harness's data: ``error`` (see :func:`sigbus_cause`).
  SIGBUS is what a process gets when a page of a memory-mapped file cannot be read or
  written (a full disk under a sparse frame-cache file, a truncated file). The faulting
  thread's innermost Python frame outside the libraries (numpy's memmap indexing, the
  standard library), from ``faulthandler``'s dump on the run's stderr, decides:
  in the data, environment or perturbation code (``vio_gym/data``, ``vio_gym/env``,
  ``vio_gym/wrappers``, which read the frame cache) it is the harness's; elsewhere it is
  still the harness's when the frame cache's disk is full (under :data:`FULL_DISK`
  bytes free) -- a guess, and the reason says so -- and otherwise the estimator's crash.

A run also owns the process groups its estimator started (:mod:`vio_gym.run.children`,
through ``$VIO_GYM_RUN_DIR``, the run's scratch folder): they are killed when the run's
process ends, and work folders made there go with the scratch folder.

Only the small spec goes in and the record comes out; the child opens its own data.
"""

from __future__ import annotations

import ctypes
import json
import os
import pickle
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from vio_gym.atomic import atomic_write
from vio_gym.run.children import RUN_DIR_ENV, kill_registered_groups
from vio_gym.sweep.housekeeping import owned_tempdir
from vio_gym.sweep.housekeeping import process_alive as _alive
from vio_gym.sweep.spec import RunRecord, RunSpec

#: Signals a process gets from its own faults: a run killed by one of them crashed (the
#: estimator failed); any other signal came from outside the run (the harness erred).
CRASH_SIGNALS = frozenset(
    getattr(signal, name) for name in ("SIGSEGV", "SIGABRT", "SIGBUS", "SIGFPE", "SIGILL", "SIGSYS", "SIGTRAP")
    if hasattr(signal, name)
)

#: Environment of a run's process: one BLAS/OpenMP thread, so N workers use N cores.
_SINGLE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

#: Free bytes on the frame cache's disk under which a SIGBUS is taken as the disk's fault.
FULL_DISK = 16 * 1024**2

#: Exit code of a run process whose harness side raised (reading its spec, running
#: :func:`~vio_gym.sweep.execute.execute_run`, writing its record -- a full temp disk):
#: an ``error``. (An estimator's native code that calls ``exit(86)`` is taken for it.)
HARNESS_EXIT = 86
_HARNESS_MARK = "vio_gym harness: "

_live: set = set()
_live_lock = threading.Lock()


def kill_live_runs() -> int:
    """Kill the process groups of runs this process started and that still run, and the
    process groups their estimators started."""
    with _live_lock:
        procs = list(_live)
    for proc in procs:
        _kill_group(proc)
        kill_registered_groups(proc.run_dir)
    return len(procs)


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def _tail(path: Path, n_chars: int = 400) -> str:
    text = _read(path).strip()
    # faulthandler's list of extension modules says nothing about the crash
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("Extension modules:")]
    tail = " | ".join(lines[-3:])
    return tail[-n_chars:]


class _ForkedRun:
    """A run forked from a server process that has vio_gym imported already.

    Saves each run the interpreter start and imports (about a second of CPU) that a
    fresh ``python -m`` pays. Not usable inside daemonic processes (Dask workers), which
    may not have children of their own: those start a fresh interpreter instead.
    """

    _ctx = None
    _ctx_lock = threading.Lock()

    def __init__(self, spec_path: Path, out_path: Path, err_path: Path) -> None:
        ctx = self.context()
        self.run_dir = spec_path.parent
        # the fork server's environment is the one it started with; the run gets the
        # sweep's environment of now, as a fresh interpreter would (e.g. VIO_GYM_CACHE or
        # VIO_GYM_OPENVINS set after an earlier sweep in the same process)
        env = {**_SINGLE_THREAD, **os.environ, RUN_DIR_ENV: str(self.run_dir)}
        self.server = server_pid()
        self._proc = ctx.Process(
            target=_forked_main, args=(str(spec_path), str(out_path), str(err_path), os.getpid(), env),
            daemon=False,
        )
        self._proc.start()
        self.pid = self._proc.pid

    @classmethod
    def context(cls):
        """The fork server's context; a server that died is started again (with
        single-threaded BLAS in its environment, as the first one)."""
        with cls._ctx_lock:
            if cls._ctx is None:
                import multiprocessing as mp

                ctx = mp.get_context("forkserver")
                ctx.set_forkserver_preload(list(_PRELOAD))
                _start_server()
                cls._ctx = ctx
            else:
                pid = server_pid()
                if pid is None or not _alive(pid):
                    _start_server()
            return cls._ctx

    def server_lost(self) -> bool:
        """True if the run ended because its fork server died: multiprocessing reports
        exit code 255 when the server's status pipe closes, and the server is gone (its
        pipes close as it exits, a moment before it is a zombie: waited for, briefly)."""
        if self.returncode != 255 or self.server is None:
            return False
        deadline = time.monotonic() + 2.0
        while _alive(self.server):
            if time.monotonic() > deadline:
                return False  # the run itself exited with 255
            time.sleep(0.01)
        return True

    def wait(self, timeout: float | None) -> None:
        self._proc.join(timeout)
        if self._proc.exitcode is None:
            raise subprocess.TimeoutExpired("run", timeout or 0.0)

    @property
    def returncode(self) -> int | None:
        return self._proc.exitcode


def server_pid() -> int | None:
    """The pid of this process's multiprocessing fork server (None if none started)."""
    from multiprocessing import forkserver

    return getattr(forkserver._forkserver, "_forkserver_pid", None)


def _start_server() -> None:
    """(Re)start the fork server with single-threaded BLAS in its environment."""
    from multiprocessing import forkserver

    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD}
    os.environ.update({k: os.environ.get(k) or v for k, v in _SINGLE_THREAD.items()})
    try:  # a dead server is reaped and replaced by ensure_running
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _FreshRun:
    """A run in a fresh interpreter, ``python -m vio_gym.sweep.isolation SPEC OUT``."""

    def __init__(self, spec_path: Path, out_path: Path, err_path: Path) -> None:
        self.run_dir = spec_path.parent
        env = {**_SINGLE_THREAD, **os.environ, "VIO_GYM_PARENT_PID": str(os.getpid()),
               RUN_DIR_ENV: str(self.run_dir)}
        with open(err_path, "wb") as err:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "vio_gym.sweep.isolation", str(spec_path), str(out_path)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
                env=env,
                start_new_session=True,  # its own process group: killed as a whole
            )
        self.pid = self._proc.pid

    def wait(self, timeout: float | None) -> None:
        self._proc.wait(timeout=timeout)

    @property
    def returncode(self) -> int | None:
        return self._proc.returncode

    def server_lost(self) -> bool:
        return False


#: Modules the fork server imports once for all runs.
_PRELOAD = (
    "vio_gym.sweep.execute",
    "vio_gym.env",
    "vio_gym.wrappers",
    "vio_gym.run.episode",
    "vio_gym.estimators",
    "vio_gym.data.synthetic",
)


def _can_fork() -> bool:
    import multiprocessing as mp

    return not mp.current_process().daemon and sys.platform.startswith("linux")


def run_isolated(spec: RunSpec | dict, timeout: float | None = None, *, fresh: bool | None = None) -> RunRecord:
    """Run ``spec`` in a child process; see the module docstring for the outcomes.

    Args:
        spec: the run (or its ``to_dict()``).
        timeout: seconds before the harness kills the run (None: no limit); a run killed
            at the timeout is an ``error`` record.
        fresh: start a fresh interpreter (True) or fork from a preloaded server (False);
            default: fork where allowed (not inside daemonic processes such as Dask
            workers), else fresh.
    """
    if not isinstance(spec, RunSpec):
        spec = RunSpec.from_dict(spec)
    if fresh is None:
        fresh = not _can_fork()
    started = time.time()
    status = "error"
    with owned_tempdir("vio_gym_run_") as tmp_path:
        spec_path = tmp_path / "spec.json"
        out_path = tmp_path / "record.pkl"
        err_path = tmp_path / "stderr.txt"
        spec_path.write_text(json.dumps(spec.to_dict()), encoding="utf-8")
        proc, reason = _start(fresh, spec_path, out_path, err_path)
        if proc is not None:
            reason = _wait(proc, timeout)
            if reason is None and proc.server_lost():
                reason = (f"harness: the fork server (pid {proc.server}) died during the run and the run "
                          "with it (the next run starts a new server)")
        if reason is None and out_path.exists():
            try:
                with open(out_path, "rb") as fh:
                    return pickle.load(fh)
            except Exception as exc:  # noqa: BLE001 - written atomically: a torn one is not the run's doing
                reason = f"harness: unreadable result ({type(exc).__name__}: {exc})"
        if reason is None:
            rc = proc.returncode
            stderr = _read(err_path)
            if rc is not None and rc < 0:
                status, reason = _signal_outcome(-rc, stderr)
            elif rc == HARNESS_EXIT:
                said = [ln for ln in stderr.splitlines() if ln.startswith(_HARNESS_MARK)]
                reason = ("harness: " + said[-1][len(_HARNESS_MARK):] if said else
                          f"harness: the run's process failed on the harness's side (exit code {rc}, nothing on "
                          "its stderr: a full disk under the temp folder?)")
                stderr = ""
            else:
                status, reason = "failed", f"crashed: exit code {rc} without a result"
            frame = faulting_frame(stderr)
            tail = _tail(err_path) if stderr else ""
            if frame is not None:
                if status == "failed":
                    reason += f" (at {Path(frame[0]).name}:{frame[1]} in {frame[2]})"
            elif tail:
                reason += f" ({tail})"
    from vio_gym.sweep.execute import versions

    return RunRecord(
        spec=spec,
        status=status,
        reason=reason,
        versions=versions(),
        started=started,
        finished=time.time(),
    )


def _start(fresh: bool, spec_path: Path, out_path: Path, err_path: Path):
    """(the run's process, None), or (None, the reason it could not start). A fork that
    fails (the fork server died as the run was handed to it) is tried once more, then
    in a fresh interpreter."""
    attempts = [False, False, True] if not fresh else [True]
    problem = None
    for fresh_now in attempts:
        try:
            return (_FreshRun if fresh_now else _ForkedRun)(spec_path, out_path, err_path), None
        except Exception as exc:  # noqa: BLE001 - the harness could not start the run
            problem = exc
    return None, f"harness: cannot start the run's process ({type(problem).__name__}: {problem})"


def _wait(proc, timeout: float | None) -> str | None:
    """Wait for the run's process; the reason of a harness timeout, else None. Whatever
    happens, the run's process group and the groups its estimator started are killed."""
    with _live_lock:
        _live.add(proc)
    reason = None
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        proc.wait(None)
        reason = f"timeout: no result after {timeout:g} s (the harness's limit), killed"
    finally:
        _kill_group(proc)  # helpers the run left behind
        kill_registered_groups(proc.run_dir)  # programs its estimator started
        with _live_lock:
            _live.discard(proc)
    return reason


_FAULT_STACK = re.compile(r"^(?:Current thread \S+|Stack) \(most recent call first\):\n", re.M)
_FAULT_FRAME = re.compile(r'[ \t]*File "(?P<file>[^"\n]+)", line (?P<line>\d+) in (?P<func>\S+)')


def faulting_frames(stderr: str) -> list[tuple[str, int, str]]:
    """(file, line, function) of the Python frames of the thread that faulted, innermost
    first, from ``faulthandler``'s dump in a crashed process's stderr (empty if none)."""
    m = _FAULT_STACK.search(stderr)
    frames: list[tuple[str, int, str]] = []
    pos = m.end() if m is not None else len(stderr)
    while m is not None:
        f = _FAULT_FRAME.match(stderr, pos)
        if f is None:
            break
        frames.append((f["file"], int(f["line"]), f["func"]))
        pos = f.end() + 1
    return frames


def faulting_frame(stderr: str) -> tuple[str, int, str] | None:
    """The frame that faulted: the innermost of :func:`faulting_frames` that is not a
    library's (numpy's memmap indexing, the standard library), None if there is none."""
    frames = faulting_frames(stderr)
    for frame in frames:
        if not _library_code(frame[0]):
            return frame
    return frames[0] if frames else None


def _resolved(file: str) -> Path | None:
    try:
        return Path(file).resolve()
    except (OSError, RuntimeError):
        return None


def _library_code(file: str) -> bool:
    """True for a source file of the standard library or an installed package (vio_gym
    and its adapters excepted, wherever they are installed)."""
    import sysconfig

    import vio_gym

    where = _resolved(file)
    if where is None:
        return False
    ours = Path(vio_gym.__file__).resolve().parent
    if where.is_relative_to(ours) or "vio_gym_adapters" in where.parts:
        return False
    libs = {sysconfig.get_paths()[k] for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    return any(where.is_relative_to(Path(p).resolve()) for p in libs)


def _data_code(file: str) -> bool:
    """True for a source file of vio_gym's data, environment or perturbation code."""
    import vio_gym

    pkg = Path(vio_gym.__file__).resolve().parent
    where = _resolved(file)
    return where is not None and any(where.is_relative_to(pkg / part) for part in ("data", "env", "wrappers"))


def cache_disk_free() -> tuple[Path, int] | None:
    """(frame cache root, bytes free to this user on its disk), None if not measurable."""
    from vio_gym.data.frame_cache import cache_root

    root = cache_root()
    probe = root
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        st = os.statvfs(probe)
    except OSError:
        return None
    return root, st.f_bavail * st.f_frsize


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def sigbus_cause(stderr: str) -> str | None:
    """Why a run killed by SIGBUS is the harness's fault, or None if it is the estimator's
    (see the module docstring for the rule)."""
    frame = faulting_frame(stderr)
    disk = cache_disk_free()
    free = "" if disk is None else f"; the frame cache's disk ({disk[0]}) has {_size(disk[1])} free"
    if frame is not None and _data_code(frame[0]):
        where = f"{Path(frame[0]).name}:{frame[1]} in {frame[2]}"
        return (f"in the harness's data code ({where}): a page of a memory-mapped file (the frame cache) "
                f"could not be read or written (disk full or file truncated){free}")
    if disk is not None and disk[1] < FULL_DISK:
        where = "no Python frame reported" if frame is None else \
            f"faulting code {Path(frame[0]).name}:{frame[1]} in {frame[2]}"
        return (f"while the frame cache's disk ({disk[0]}) had {_size(disk[1])} free: taken as a mapped "
                f"cache file that could not be written, not proven ({where})")
    return None


def _signal_outcome(signum: int, stderr: str = "") -> tuple[str, str]:
    """(status, reason) of a run process that died of signal ``signum`` (``stderr``: what
    it printed, faulthandler's dump included)."""
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    if signum == getattr(signal, "SIGBUS", None):
        cause = sigbus_cause(stderr)
        if cause is not None:
            return "error", f"harness: killed by {name} {cause}"
    if signum in CRASH_SIGNALS:
        return "failed", f"crashed: killed by {name}"
    return "error", f"killed: by {name} from outside the run"


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when the thread that started it goes away."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        return
    parent = os.environ.get("VIO_GYM_PARENT_PID")
    if parent and os.getppid() != int(parent):  # parent died before prctl took effect
        os._exit(137)


def _run_and_write(spec_path: str, out_path: str) -> None:
    """Read the spec, run it, write the record; an exception on the way (the harness's:
    :func:`~vio_gym.sweep.execute.execute_run` keeps the run's own problems in its
    record) is said in one line on stderr and ends the process with :data:`HARNESS_EXIT`."""
    stage = "reading the run's spec"
    try:
        from vio_gym.sweep.execute import execute_run

        spec = RunSpec.from_dict(json.loads(Path(spec_path).read_text(encoding="utf-8")))
        stage = "running"
        record = execute_run(spec)
        stage = "writing the record"
        atomic_write(out_path, pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL))
    except Exception as exc:  # noqa: BLE001 - the harness's side of the run broke
        try:
            print(f"{_HARNESS_MARK}{stage}: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        except Exception:  # noqa: BLE001, S110 - a full disk may take stderr too
            pass
        os._exit(HARNESS_EXIT)


def _watch_driver(driver_pid: int, period: float = 0.5) -> None:
    """Kill this run (its whole process group) once the sweep that started it is gone.

    A forked run's parent is the fork server, not the sweep, so the kernel's
    parent-death signal alone would let it outlive a killed sweep.
    """
    while True:
        time.sleep(period)
        if not _alive(driver_pid):
            run_dir = os.environ.get(RUN_DIR_ENV)
            if run_dir:
                kill_registered_groups(run_dir)
            os.killpg(0, signal.SIGKILL)


def _forked_main(spec_path: str, out_path: str, err_path: str, driver_pid: int,
                 env: dict[str, str] | None = None) -> None:
    os.setsid()  # its own process group: killed as a whole
    if env is not None:  # the sweep's environment, not the fork server's
        os.environ.clear()
        os.environ.update(env)
    os.environ["VIO_GYM_PARENT_PID"] = str(os.getppid())
    _die_with_parent()
    if not _alive(driver_pid):
        os._exit(137)
    threading.Thread(target=_watch_driver, args=(driver_pid,), daemon=True).start()
    fd = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
    sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115
    import faulthandler

    faulthandler.enable()
    _run_and_write(spec_path, out_path)


def _child_main(argv: list[str]) -> int:
    _die_with_parent()
    import faulthandler

    faulthandler.enable()  # a crash's stack on stderr: SIGBUS is classed by it
    spec_path, out_path = argv
    _run_and_write(spec_path, out_path)
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
