"""A child process running a native system (ORB-SLAM3, OpenVINS), with a timeout on every request.

Native code can crash the process it runs in (a segfault, an ``abort()``, an ``exit()``
on a bad setting) or hang. Each episode of such a system therefore runs in a worker
process (:mod:`.worker`) that owns the system and answers requests over a socket. A
crash, an exit or a hang raises :class:`WorkerDied` (an
:class:`~vio_gym.errors.EstimatorError`) naming the exit code or signal and the last lines
the system printed; the episode runner records a failed episode and the next run starts
a fresh process.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from vio_gym.errors import EstimatorError


class WorkerDied(EstimatorError):
    """A native system's worker exited, crashed or timed out."""


def log_tail(path: Path, n: int = 6) -> str:
    """The last ``n`` non-empty lines of a log, joined by `` | `` (empty if unreadable)."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def describe_exit(code: int | None) -> str:
    """A process's return code in words: ``exited with code 1``, ``killed by signal SIGSEGV``."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


class NativeProcess:
    """One worker running the handler ``system`` (see :data:`.worker.HANDLERS`).

    ``request(kind, *args)`` sends a request and waits for its reply.
    :attr:`cpu_seconds` is the worker's CPU time as of its last reply (s, all its threads,
    background work between requests included): a difference of two readings around a
    request is the system's cost for it.

    Args:
        system: handler name, e.g. ``"orbslam3"`` or ``"openvins"``; also the log's name.
        workdir: folder for the worker's log (``<system>.log``) and its working directory.
        label: the system's name in messages (default ``system``).
        timeout: seconds allowed per request (a request may pass its own).
        env: extra environment variables of the worker.
        log_name: the log's name without ``.log`` (default ``system``; a plug-in on the
            ``native`` handler names its own).
    """

    def __init__(self, system: str, workdir: Path, *, label: str | None = None,
                 timeout: float = 60.0, env: dict[str, str] | None = None,
                 log_name: str | None = None) -> None:
        from vio_gym_adapters.native.worker import HANDLERS

        if system not in HANDLERS:
            raise EstimatorError(f"no native worker {system!r}; known: {sorted(HANDLERS)}", field="system")
        self.system = system
        self.label = label or system
        self.workdir = Path(workdir)
        self.timeout = float(timeout)
        self.log = self.workdir / f"{log_name or system}.log"
        parent, child = socket.socketpair()
        full_env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        full_env.update(env or {})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "vio_gym_adapters.native.worker", system, str(child.fileno()),
             str(self.log)],
            pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL, cwd=self.workdir, env=full_env,
        )
        child.close()
        self.conn = Connection(parent.detach())
        #: the worker's process CPU time (s) reported with its last reply
        self.cpu_seconds = 0.0

    def request(self, *msg: Any, timeout: float | None = None) -> Any:
        """Send ``(kind, *args)``; return the reply's payload.

        Raises:
            WorkerDied: the worker died (field = system) or did not answer in time (field
                ``timeout``; it is killed).
            EstimatorError: the handler raised a Python-level error (the worker goes on).
        """
        limit = self.timeout if timeout is None else timeout
        try:
            self.conn.send(msg)
            ready = self.conn.poll(limit)
            reply = self.conn.recv() if ready else None
        except (EOFError, OSError):  # the worker died: a closed socket
            code = self._reap()
            raise WorkerDied(f"{self.label} worker {describe_exit(code)} during {msg[0]!r}"
                             + self._log_note(), field=self.system) from None
        if reply is None:
            self.kill()
            raise WorkerDied(f"{self.label} did not answer {msg[0]!r} within {limit:g} s (killed)"
                             + self._log_note(), field="timeout")
        status, payload, *cpu = reply
        if cpu and isinstance(cpu[0], float):
            self.cpu_seconds = cpu[0]
        if status != "ok":
            raise EstimatorError(f"{self.label} worker: {payload}", field=self.system)
        return payload

    def _log_note(self) -> str:
        tail = log_tail(self.log)
        return f"; {self.label} printed: {tail}" if tail else ""

    def _reap(self, wait: float = 5.0) -> int | None:
        try:
            return self.proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.proc.returncode

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            try:
                self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass

    def close(self, timeout: float = 10.0) -> None:
        """Ask the worker to quit; kill it if it does not."""
        if self.proc.poll() is None:
            try:
                self.conn.send(("quit",))
                if self.conn.poll(timeout):
                    self.conn.recv()
            except (EOFError, OSError):
                pass
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()
        try:
            self.conn.close()
        except OSError:
            pass
