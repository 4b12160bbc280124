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

import math
import os
import pickle
import select
import signal
import socket
import struct
import subprocess
import sys
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler as _ForkingPickler
from pathlib import Path
from typing import Any

from vio_gym.errors import EstimatorError


def send_message(fd: int, data: bytes | bytearray | memoryview) -> None:
    """Write one message as :class:`multiprocessing.connection.Connection` frames it (a 4-byte
    big-endian length, or -1 and an 8-byte one, then the bytes), in as few writes as it does."""
    n = len(data)
    header = struct.pack("!i", n) if n <= 0x7FFFFFFF else struct.pack("!iQ", -1, n)
    parts = (header + bytes(data),) if n <= 16384 else (header, data)
    for part in parts:
        view = memoryview(part)
        while view:
            view = view[os.write(fd, view):]


def recv_message(fd: int) -> bytes | bytearray:
    """Read one message framed as :func:`send_message` writes it, usually in one read(2)
    (a connection's ``recv_bytes`` reads its length, then the rest, through a BytesIO).

    The two processes take turns (one reply per request), so nothing follows a message.

    Raises:
        EOFError: the other end closed the socket.
    """
    chunk = os.read(fd, 65536)
    while len(chunk) < 4 or (chunk[:4] == b"\xff\xff\xff\xff" and len(chunk) < 12):
        more = os.read(fd, 65536)
        if not more:
            raise EOFError
        chunk += more
    size = struct.unpack_from("!i", chunk)[0]
    start = 4
    if size == -1:
        size, start = struct.unpack_from("!Q", chunk, 4)[0], 12
    end = start + size
    if len(chunk) >= end:
        return chunk[start:end]  # a bytes object of its own: its data 8-aligned
    buf = bytearray(size)
    have = len(chunk) - start
    buf[:have] = chunk[start:]
    view = memoryview(buf)
    while have < size:
        got = os.readv(fd, [view[have:]])
        if got == 0:
            raise EOFError
        have += got
    return buf


def _milliseconds(seconds: float) -> int:
    """A timeout for poll(2): whole milliseconds, rounded up, at most ~24 days."""
    if not math.isfinite(seconds):
        return -1 if seconds > 0 else 0
    return max(0, min(2**31 - 1, math.ceil(seconds * 1000.0)))


#: the first byte of a packed request (:meth:`NativeProcess.request_packed`; a pickle starts with 0x80)
PACKED = b"\x00"
#: kind -> the packed request's first bytes (:meth:`NativeProcess.request_packed`)
_PREFIXES: dict[str, bytes] = {}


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
        self._fd = self.conn.fileno()
        self._poller = select.poll()
        self._poller.register(self._fd, select.POLLIN)
        #: the worker's process CPU time (s) reported with its last reply
        self.cpu_seconds = 0.0

    def request(self, *msg: Any, timeout: float | None = None) -> Any:
        """Send ``(kind, *args)``; return the reply's payload.

        Raises:
            WorkerDied: the worker died (field = system) or did not answer in time (field
                ``timeout``; it is killed).
            EstimatorError: the handler raised a Python-level error (the worker goes on).
        """
        return self._exchange(msg[0], _ForkingPickler.dumps(msg), timeout)

    def request_packed(self, kind: str, data: bytes, timeout: float | None = None) -> Any:
        """Send ``data`` to the handler's ``<kind>_packed`` method (no pickling: a layout the
        handler reads itself, e.g. :func:`.bridge_worker.pack_step`); return the reply's payload.

        The message: :data:`PACKED`, the length of the kind's name (zero-padded so that
        ``data`` starts at a multiple of 8 bytes), the name, ``data``.

        Raises as :meth:`request`.
        """
        prefix = _PREFIXES.get(kind)
        if prefix is None:
            name = kind.encode("ascii")
            name += b"\0" * (-(2 + len(name)) % 8)  # ``data`` starts 8-aligned (float64 rows in it)
            prefix = _PREFIXES[kind] = PACKED + bytes((len(name),)) + name
        return self._exchange(kind, prefix + data, timeout)

    def _exchange(self, kind: str, message: bytes | bytearray, timeout: float | None) -> Any:
        """One request and its reply; the worker's death or silence as :class:`WorkerDied`."""
        limit = self.timeout if timeout is None else timeout
        try:
            send_message(self._fd, message)
            # one poll(2) on the socket (a connection's poll() builds a selector per call)
            ready = self._poller.poll(_milliseconds(limit))
            reply = pickle.loads(recv_message(self._fd)) if ready else None
        except (EOFError, OSError):  # the worker died: a closed socket
            code = self._reap()
            raise WorkerDied(f"{self.label} worker {describe_exit(code)} during {kind!r}"
                             + self._log_note(), field=self.system) from None
        if reply is None:
            self.kill()
            raise WorkerDied(f"{self.label} did not answer {kind!r} within {limit:g} s (killed)"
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
