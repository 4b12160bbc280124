"""A child process running ORB-SLAM3, with a timeout on every request.

A crash, an ``exit()`` from ORB-SLAM3 or a hang raises :class:`OrbSlam3Died` (an
:class:`~vio_gym.errors.EstimatorError`) naming the exit code or signal and the last
lines ORB-SLAM3 printed; the episode runner records it as a failed episode and the next
run starts a fresh process.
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


class OrbSlam3Died(EstimatorError):
    """The ORB-SLAM3 worker exited, crashed or timed out."""


def _tail(path: Path, n: int = 6) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def describe_exit(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


class SlamProcess:
    """One ORB-SLAM3 worker. ``request(...)`` sends a request and waits for its reply.

    Args:
        workdir: folder for the worker's log (``orbslam3.log``).
        timeout: seconds allowed per request (``open`` gets ``open_timeout``).
    """

    def __init__(self, workdir: Path, *, timeout: float = 60.0, open_timeout: float = 120.0) -> None:
        self.workdir = Path(workdir)
        self.timeout = float(timeout)
        self.open_timeout = float(open_timeout)
        self.log = self.workdir / "orbslam3.log"
        parent, child = socket.socketpair()
        env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "vio_gym_adapters.orbslam3.worker", str(child.fileno()), str(self.log)],
            pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL, cwd=self.workdir, env=env,
        )
        child.close()
        self.conn = Connection(parent.detach())

    def request(self, *msg: Any, timeout: float | None = None) -> Any:
        limit = self.timeout if timeout is None else timeout
        try:
            self.conn.send(msg)
            ready = self.conn.poll(limit)
            reply = self.conn.recv() if ready else None
        except (EOFError, OSError):  # the worker died: a closed socket
            code = self._reap()
            raise OrbSlam3Died(f"ORB-SLAM3 worker {describe_exit(code)} during {msg[0]!r}"
                               + self._log_note(), field="orbslam3") from None
        if reply is None:
            self.kill()
            raise OrbSlam3Died(f"ORB-SLAM3 did not answer {msg[0]!r} within {limit:g} s (killed)"
                               + self._log_note(), field="timeout")
        status, payload = reply
        if status != "ok":
            raise EstimatorError(f"ORB-SLAM3 worker: {payload}", field="orbslam3")
        return payload

    def _log_note(self) -> str:
        tail = _tail(self.log)
        return f"; ORB-SLAM3 printed: {tail}" if tail else ""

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
