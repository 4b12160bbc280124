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
  so a resume runs it again.

Only the small spec goes in and the record comes out; the child opens its own data.
"""

from __future__ import annotations

import ctypes
import json
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from vio_gym.atomic import atomic_write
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

_live: set = set()
_live_lock = threading.Lock()


def kill_live_runs() -> int:
    """Kill the process groups of runs this process started and that still run."""
    with _live_lock:
        procs = list(_live)
    for proc in procs:
        _kill_group(proc)
    return len(procs)


def _kill_group(proc) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _tail(path: Path, n_chars: int = 400) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip()
    except OSError:
        return ""
    lines = [ln for ln in text.splitlines() if ln.strip()]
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
        # the fork server's environment is the one it started with; the run gets the
        # sweep's environment of now, as a fresh interpreter would (e.g. VIO_GYM_CACHE or
        # VIO_GYM_OPENVINS set after an earlier sweep in the same process)
        env = {**_SINGLE_THREAD, **os.environ}
        self._proc = ctx.Process(
            target=_forked_main, args=(str(spec_path), str(out_path), str(err_path), os.getpid(), env),
            daemon=False,
        )
        self._proc.start()
        self.pid = self._proc.pid

    @classmethod
    def context(cls):
        with cls._ctx_lock:
            if cls._ctx is None:
                import multiprocessing as mp

                ctx = mp.get_context("forkserver")
                ctx.set_forkserver_preload(list(_PRELOAD))
                saved = {k: os.environ.get(k) for k in _SINGLE_THREAD}
                os.environ.update({k: os.environ.get(k) or v for k, v in _SINGLE_THREAD.items()})
                try:  # start the server now, with single-threaded BLAS in its environment
                    from multiprocessing import forkserver

                    forkserver.ensure_running()
                finally:
                    for k, v in saved.items():
                        if v is None:
                            os.environ.pop(k, None)
                        else:
                            os.environ[k] = v
                cls._ctx = ctx
            return cls._ctx

    def wait(self, timeout: float | None) -> None:
        self._proc.join(timeout)
        if self._proc.exitcode is None:
            raise subprocess.TimeoutExpired("run", timeout or 0.0)

    @property
    def returncode(self) -> int | None:
        return self._proc.exitcode


class _FreshRun:
    """A run in a fresh interpreter, ``python -m vio_gym.sweep.isolation SPEC OUT``."""

    def __init__(self, spec_path: Path, out_path: Path, err_path: Path) -> None:
        env = {**_SINGLE_THREAD, **os.environ, "VIO_GYM_PARENT_PID": str(os.getpid())}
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
        proc = (_FreshRun if fresh else _ForkedRun)(spec_path, out_path, err_path)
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
            with _live_lock:
                _live.discard(proc)
        if reason is None and out_path.exists():
            try:
                with open(out_path, "rb") as fh:
                    return pickle.load(fh)
            except Exception as exc:  # noqa: BLE001 - written atomically: a torn one is not the run's doing
                reason = f"harness: unreadable result ({type(exc).__name__}: {exc})"
        if reason is None:
            rc = proc.returncode
            if rc is not None and rc < 0:
                status, reason = _signal_outcome(-rc)
            else:
                status, reason = "failed", f"crashed: exit code {rc} without a result"
            tail = _tail(err_path)
            if tail:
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


def _signal_outcome(signum: int) -> tuple[str, str]:
    """(status, reason) of a run process that died of signal ``signum``."""
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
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
    from vio_gym.sweep.execute import execute_run

    spec = RunSpec.from_dict(json.loads(Path(spec_path).read_text(encoding="utf-8")))
    record = execute_run(spec)
    atomic_write(out_path, pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL))


def _watch_driver(driver_pid: int, period: float = 0.5) -> None:
    """Kill this run (its whole process group) once the sweep that started it is gone.

    A forked run's parent is the fork server, not the sweep, so the kernel's
    parent-death signal alone would let it outlive a killed sweep.
    """
    while True:
        time.sleep(period)
        if not _alive(driver_pid):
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
    spec_path, out_path = argv
    _run_and_write(spec_path, out_path)
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
