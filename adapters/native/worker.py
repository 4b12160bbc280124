"""The worker process of a native system: owns one handler and answers over a socket.

Started by :class:`~vio_gym_adapters.native.process.NativeProcess` as
``python -m vio_gym_adapters.native.worker SYSTEM FD LOG``. ``SYSTEM`` names a handler in
:data:`HANDLERS` (a fixed table: no module named on a command line is imported); the
kit's plug-ins all use ``native`` (:class:`~.bridge_worker.BridgeWorker`, which loads the
bridge module the adapter names).
Requests and replies are pickled tuples on the inherited socket ``FD``; the system's own
console output (C++ ``cout``/``cerr``/``printf``) goes to the file ``LOG``, so it can neither
corrupt the channel nor flood the parent. A crash or ``exit()`` inside the system kills
only this process, which the parent sees as a closed socket and an exit code.

A handler is a class with one method per request kind: request ``("track", *args)``
calls ``handler.track(*args)`` and replies ``("ok", result, cpu)``, or
``("error", message, cpu)`` if it raises, where ``cpu`` is this process's CPU time so far
(s, every thread: :func:`time.process_time`), so the parent can charge each request the
system's own CPU time (real-time playback, :mod:`vio_gym.run.realtime`).
``("quit",)`` calls ``handler.close()`` and ends the worker. A *packed* request
(:meth:`~vio_gym_adapters.native.process.NativeProcess.request_packed`: a zero byte, the
kind's length and name, then bytes in the handler's own layout, not a pickle) calls
``handler.<kind>_packed(data)`` with a memoryview of those bytes: the per-frame request
that pickling would cost the most (the kit's ``step``).
"""

from __future__ import annotations

import importlib
import os
import pickle
import sys
import time
from multiprocessing.connection import Connection
from typing import Any

from vio_gym_adapters.native.process import PACKED, recv_message, send_message

#: system -> "module:class" of its handler.
HANDLERS = {
    "orbslam3": "vio_gym_adapters.orbslam3.worker:OrbSlam3Worker",
    "openvins": "vio_gym_adapters.native.bridge_worker:BridgeWorker",
    "native": "vio_gym_adapters.native.bridge_worker:BridgeWorker",
}


def redirect_output(log_path: str) -> None:
    """Send file descriptors 1 and 2 (C and C++ output too) to ``log_path``."""
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def load_handler(system: str) -> Any:
    module, _, cls = HANDLERS[system].partition(":")
    return getattr(importlib.import_module(module), cls)()


def serve(conn: Connection, handler: Any) -> None:
    """Answer requests until ``quit`` or a closed socket."""
    fd = conn.fileno()
    packed: dict[bytes, tuple[str, Any]] = {}  # a packed request's first bytes -> its kind and method
    while True:
        try:
            raw = recv_message(fd)
        except EOFError:
            break
        if raw[:1] == PACKED:  # a packed request: b"\0", len(kind), kind (0-padded), the handler's layout
            end = 2 + raw[1]
            prefix = bytes(raw[:end])
            kind, method = packed.get(prefix, (None, None))
            if kind is None:  # looked up once per kind
                kind = prefix[2:].rstrip(b"\0").decode("ascii", "replace")
                method = getattr(handler, f"{kind}_packed", None) if not kind.startswith("_") else None
                packed[prefix] = (kind, method)
            try:
                if method is None:
                    reply = ("error", f"unknown packed request {kind!r}", time.process_time())
                else:
                    reply = ("ok", method(memoryview(raw)[end:]), time.process_time())
            except Exception as exc:  # a Python-level error: report it, keep serving
                reply = ("error", f"{type(exc).__name__}: {exc}", time.process_time())
            # plain pickle: the fast path's replies are plain values (a connection's send()
            # builds a ForkingPickler per call); nothing here prints
            send_message(fd, pickle.dumps(reply, protocol=pickle.HIGHEST_PROTOCOL))
            continue
        msg = pickle.loads(raw)
        kind = msg[0]
        try:
            if kind == "quit":
                close = getattr(handler, "close", None)
                if close is not None:
                    close()
                conn.send(("ok", None, time.process_time()))
                break
            method = getattr(handler, kind, None) if not kind.startswith("_") else None
            if method is None:
                conn.send(("error", f"unknown request {kind!r}", time.process_time()))
            else:
                result = method(*msg[1:])
                conn.send(("ok", result, time.process_time()))
        except Exception as exc:  # a Python-level error: report it, keep serving
            conn.send(("error", f"{type(exc).__name__}: {exc}", time.process_time()))
        sys.stdout.flush()


def main(argv: list[str]) -> int:
    system, fd, log_path = argv[1], int(argv[2]), argv[3]
    redirect_output(log_path)
    conn = Connection(fd)
    try:
        serve(conn, load_handler(system))
    finally:
        conn.close()
    # skip interpreter teardown: native static destructors can crash after shutdown
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
