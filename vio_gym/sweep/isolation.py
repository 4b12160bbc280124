"""Each run in its own process, with a timeout: a crash or a hang is a recorded failure.

:func:`run_isolated` starts ``python -m vio_gym.sweep.isolation SPEC OUT`` (a fresh
interpreter, so it works inside Dask and Ray workers, which may not fork children of
their own), waits at most ``timeout`` seconds, and always returns a
:class:`RunRecord`: the child's, or a ``failed`` one saying it crashed (with the signal
and the last lines of its stderr) or was killed after the timeout. Only the small spec
goes in and the record comes out; the child opens its own data.
"""

from __future__ import annotations

import ctypes
import json
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from vio_gym.atomic import atomic_write
from vio_gym.sweep.spec import RunRecord, RunSpec

#: Environment of a run's process: one BLAS/OpenMP thread, so N workers use N cores.
_SINGLE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

_live: set[subprocess.Popen] = set()
_live_lock = threading.Lock()


def kill_live_runs() -> int:
    """Kill the process groups of runs this process started and that still run."""
    with _live_lock:
        procs = list(_live)
    for proc in procs:
        _kill_group(proc)
    return len(procs)


def _kill_group(proc: subprocess.Popen) -> None:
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


def run_isolated(spec: RunSpec | dict, timeout: float | None = None) -> RunRecord:
    """Run ``spec`` in a child process; a crash or timeout becomes a ``failed`` record."""
    if not isinstance(spec, RunSpec):
        spec = RunSpec.from_dict(spec)
    started = time.time()
    with tempfile.TemporaryDirectory(prefix="vio_gym_run_") as tmp:
        tmp_path = Path(tmp)
        spec_path = tmp_path / "spec.json"
        out_path = tmp_path / "record.pkl"
        err_path = tmp_path / "stderr.txt"
        spec_path.write_text(json.dumps(spec.to_dict()), encoding="utf-8")
        env = {**_SINGLE_THREAD, **os.environ, "VIO_GYM_PARENT_PID": str(os.getpid())}
        with open(err_path, "wb") as err:
            proc = subprocess.Popen(
                [sys.executable, "-m", "vio_gym.sweep.isolation", str(spec_path), str(out_path)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
                env=env,
                start_new_session=True,  # its own process group: killed as a whole
            )
            with _live_lock:
                _live.add(proc)
            reason = None
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                _kill_group(proc)
                proc.wait()
                reason = f"timeout: no result after {timeout:g} s, killed"
            finally:
                _kill_group(proc)  # helpers the run left behind
                with _live_lock:
                    _live.discard(proc)
        if reason is None and out_path.exists():
            try:
                with open(out_path, "rb") as fh:
                    return pickle.load(fh)
            except Exception as exc:  # noqa: BLE001 - a torn result is a crash too
                reason = f"crashed: unreadable result ({type(exc).__name__}: {exc})"
        if reason is None:
            rc = proc.returncode
            if rc is not None and rc < 0:
                try:
                    name = signal.Signals(-rc).name
                except ValueError:
                    name = f"signal {-rc}"
                reason = f"crashed: killed by {name}"
            else:
                reason = f"crashed: exit code {rc} without a result"
            tail = _tail(err_path)
            if tail:
                reason += f" ({tail})"
    from vio_gym.sweep.execute import versions

    return RunRecord(
        spec=spec,
        status="failed",
        reason=reason,
        versions=versions(),
        started=started,
        finished=time.time(),
    )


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


def _child_main(argv: list[str]) -> int:
    _die_with_parent()
    spec_path, out_path = argv
    from vio_gym.sweep.execute import execute_run

    spec = RunSpec.from_dict(json.loads(Path(spec_path).read_text(encoding="utf-8")))
    record = execute_run(spec)
    atomic_write(out_path, pickle.dumps(record, protocol=pickle.HIGHEST_PROTOCOL))
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv[1:]))
