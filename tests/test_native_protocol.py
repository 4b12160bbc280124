"""The kit's per-frame protocol: the packed ``step`` request and the plain state it answers with.

The adapter sends a frame as a *packed* request (:meth:`NativeProcess.request_packed`: the
time, the IMU rows and the pair's shapes in a fixed layout, :func:`pack_step`; the pair in
the shared frame buffer) instead of a pickled tuple, and the kit's bridges answer with plain
lists instead of arrays (``vio_gym::as_list``/``as_rows``): the adapter's overhead per frame
(``bench/bench_adapter_overhead.py``). What must not change is what the system computes:
the packed path gives the pickled path's poses bit for bit (OpenVINS is deterministic), with
the builds already in the user's cache (skipped, saying which, where one is absent).
"""

from __future__ import annotations

import json
import os
import pickle
import socket
import threading
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np
import pytest
from vio_gym_adapters.native import frames
from vio_gym_adapters.native.bridge_worker import STEP_HEADER, BridgeWorker, pack_step
from vio_gym_adapters.native.process import PACKED, _milliseconds, recv_message, send_message
from vio_gym_adapters.native.worker import serve

#: the user's vio_gym cache, read before the autouse fixture points VIO_GYM_CACHE at a temp folder
USER_CACHE = (Path(os.environ["VIO_GYM_CACHE"]).expanduser() if os.environ.get("VIO_GYM_CACHE")
              else Path.home() / ".cache" / "vio_gym")


class _Recorder:
    """A handler whose packed request answers with what it was sent."""

    def __init__(self) -> None:
        self.closed = False

    def echo_packed(self, data: memoryview) -> dict:
        return {"data": bytes(data), "aligned": np.frombuffer(data, np.uint8).ctypes.data % 8 == 0}

    def fail_packed(self, data: memoryview) -> None:
        raise ValueError("bad layout")

    def plain(self, x: int) -> int:
        return x + 1

    def close(self) -> None:
        self.closed = True


def _serving(handler):
    a, b = socket.socketpair()
    conn = Connection(b.detach())
    thread = threading.Thread(target=serve, args=(conn, handler), daemon=True)
    thread.start()
    return Connection(a.detach()), thread


def _packed(kind: str, data: bytes) -> bytes:
    name = kind.encode()
    name += b"\0" * (-(2 + len(name)) % 8)
    return PACKED + bytes((len(name),)) + name + data


def test_the_worker_routes_a_packed_request_to_its_packed_method_and_pickled_ones_as_before():
    handler = _Recorder()
    conn, thread = _serving(handler)
    try:
        payload = bytes(range(40))
        conn.send_bytes(_packed("echo", payload))
        status, result, cpu = pickle.loads(conn.recv_bytes())
        assert status == "ok" and result["data"] == payload and isinstance(cpu, float)
        assert result["aligned"]  # the data starts 8-aligned: float64 rows are read in place
        for kind in ("e", "echo_long_name", "_private"):  # only the handler's public *_packed answer
            conn.send_bytes(_packed(kind, payload))
            status, message, _ = pickle.loads(conn.recv_bytes())
            assert status == "error" and f"unknown packed request {kind!r}" in message
        conn.send_bytes(_packed("fail", b""))
        assert pickle.loads(conn.recv_bytes())[:2] == ("error", "ValueError: bad layout")
        conn.send(("plain", 41))  # a pickled request, as ORB-SLAM3's and the kit's others are
        assert conn.recv()[:2] == ("ok", 42)
        conn.send(("quit",))
        assert conn.recv()[0] == "ok"
        thread.join(5)
        assert handler.closed and not thread.is_alive()
    finally:
        conn.close()


class _OneCall:
    """A bridge estimator with the kit's one-call ``step`` (records its inputs)."""

    def __init__(self) -> None:
        self.seen: list[tuple] = []

    def step(self, t, imu, left, right):
        self.seen.append((t, np.array(imu), np.array(left), np.array(right)))
        return {"initialized": True, "T": [[1.0, 0.0], [0.0, 1.0]]}


class _ThreeCalls:
    """A bridge estimator built before ``step``: ``feed_imu``, ``feed_stereo``, ``state`` and ``initialized()``."""

    def __init__(self) -> None:
        self.seen: list[tuple] = []
        self.imu: list[np.ndarray] = []

    def feed_imu(self, rows):
        self.imu.append(np.array(rows))

    def feed_stereo(self, t, left, right):
        self.seen.append((t, np.vstack(self.imu) if self.imu else np.zeros((0, 7)), np.array(left), np.array(right)))
        self.imu = []

    def state(self):
        return {"status": 0}

    def initialized(self):
        return len(self.seen) > 1


@pytest.mark.parametrize("bridge", [_OneCall, _ThreeCalls])
def test_a_packed_step_hands_the_bridge_the_frame_bit_for_bit(bridge):
    if not frames.available():
        pytest.skip("no writable /dev/shm on this machine")
    rng = np.random.default_rng(0)
    shared = frames.SharedFrames((30, 40), (30, 40))
    worker = BridgeWorker()
    worker.estimator = bridge()
    worker._one_call = bridge is _OneCall
    try:
        worker.attach(str(shared.path))
        sent = []
        for n in (10, 0, 3):
            t = float(rng.uniform(0, 100))
            imu = rng.normal(size=(n, 7))
            left, right = (rng.integers(0, 256, (30, 40), dtype=np.uint8) for _ in range(2))
            shapes = shared.write(left, right)
            request = _packed("step", pack_step(t, imu, *shapes))
            data = memoryview(request)[len(request) - STEP_HEADER.size - imu.nbytes:]
            state = worker.step_packed(data)
            sent.append((t, imu, left, right))
            assert state["cpu_seconds"] >= 0
            if bridge is _ThreeCalls:  # asked of the bridge, as before: its state has no "initialized"
                assert state["initialized"] == (len(sent) > 1)
        for (t, imu, left, right), (t2, imu2, left2, right2) in zip(sent, worker.estimator.seen, strict=True):
            assert t2 == t and imu2.shape == (len(imu), 7) and np.array_equal(imu2, imu)
            assert np.array_equal(left2, left) and np.array_equal(right2, right)
    finally:
        shared.unlink()


def test_a_step_that_names_the_shared_buffer_without_one_is_refused():
    worker = BridgeWorker()
    worker.estimator = _OneCall()
    request = pack_step(1.0, np.zeros((1, 7)), (2, 2), (2, 2))
    with pytest.raises(ValueError, match="no.*attached|none is attached"):
        worker.step_packed(memoryview(request))


def test_a_message_reads_back_whole_as_a_connection_frames_it():
    a, b = socket.socketpair()
    sender, receiver = Connection(a.detach()), Connection(b.detach())
    try:
        for n in (0, 5, 16384, 16385, 3_000_000):  # one write, two writes, many reads
            data = np.random.default_rng(n).integers(0, 256, n, dtype=np.uint8).tobytes()
            writer = threading.Thread(target=send_message, args=(sender.fileno(), data))
            writer.start()
            got = recv_message(receiver.fileno())
            writer.join()
            assert bytes(got) == data
        sender.send(("a", 1))  # a connection's own framing reads back too
        assert pickle.loads(recv_message(receiver.fileno())) == ("a", 1)
        send_message(sender.fileno(), b"xyz")
        assert receiver.recv_bytes() == b"xyz"
        sender.close()
        with pytest.raises(EOFError):
            recv_message(receiver.fileno())
    finally:
        receiver.close()


def test_poll_timeouts_in_milliseconds():
    assert _milliseconds(0.0) == 0 and _milliseconds(0.0004) == 1 and _milliseconds(60.0) == 60000
    assert _milliseconds(float("inf")) == -1 and _milliseconds(1e12) == 2**31 - 1 and _milliseconds(-1.0) == 0


# -- the real bridges ---------------------------------------------------------------------------
def _manifest(system: str, monkeypatch) -> None:
    current = USER_CACHE / system / "current.json"
    if not current.is_file():
        pytest.skip(f"{system} is not built in {USER_CACHE} (vio-gym build {system} --source ...)")
    bridge = Path(json.loads(current.read_text())["bridge"])
    monkeypatch.setenv(f"VIO_GYM_{system.upper()}", str(bridge.parent / "manifest.json"))


def _poses(system: str, frames_list, calibration, *, packed: bool):
    from vio_gym.estimators import make_estimator

    est = make_estimator(system)
    ok, why = est.available()
    if not ok:
        pytest.skip(f"{system}: {why}")
    est.reset(calibration, seed=0)
    if not packed:  # the images in a pickled request, as without /dev/shm
        est._frames = None
    out, states = [], []
    try:
        for obs in frames_list:
            e = est.step(obs)
            out.append((int(e.status), e.T_W_B.copy()))
            states.append(est._state)
    finally:
        est.close()
    return out, states


@pytest.mark.slow
@pytest.mark.parametrize("system", ["openvins", "schurvins"])
def test_the_packed_step_gives_the_pickled_steps_poses_and_a_plain_state(system, monkeypatch):
    from vio_gym.env import VioEnv

    _manifest(system, monkeypatch)
    if not frames.available():
        pytest.skip("no writable /dev/shm on this machine")
    env = VioEnv("synthetic/tunnel", sequence_options={"duration": 6.0, "standstill": 2.0})
    obs, info = env.reset(seed=0)
    recorded = []
    for _ in range(110):  # OpenVINS initialises after ~4 s
        recorded.append({k: np.array(v) for k, v in obs.items()})
        obs, *_ = env.step({"pose": np.array([0, 0, 0, 0, 0, 0, 1.0]), "status": 1})
    env.close()
    packed, states = _poses(system, recorded, info["calibration"], packed=True)
    pickled, _ = _poses(system, recorded, info["calibration"], packed=False)
    assert sum(s == 0 for s, _ in packed) > 10  # it tracks
    assert [s for s, _ in packed] == [s for s, _ in pickled]
    a, b = np.array([T for _, T in packed]), np.array([T for _, T in pickled])
    if system == "openvins":  # one thread of computation: the same poses bit for bit
        assert np.array_equal(a, b)
    else:
        # SchurVINS sums over a pointer-ordered set, so two processes may differ (test_schurvins):
        # measured on 20 s of tunnel, the unchanged code against itself in another process
        # differed by 1e-10 m in some runs and branched to 1.6 cm at the end in others
        np.testing.assert_allclose(a[:, :3, :3], b[:, :3, :3], atol=1e-3)
        np.testing.assert_allclose(a[:, :3, 3], b[:, :3, 3], atol=0.01)
    # the state crosses as plain values: no array in it to pickle
    assert b"numpy" not in pickle.dumps(states[-1], protocol=pickle.HIGHEST_PROTOCOL)
