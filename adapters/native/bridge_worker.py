"""The kit's handler in the native worker process: one bridge module, one estimator in it.

Loads a bridge extension module (built with ``vio_gym_native.hpp``) from its file and owns
one instance of its estimator class. The system may ``exit()``, abort or crash: that kills
only the worker (:mod:`vio_gym_adapters.native.worker`). Requests:
``("open", bridge_path, config_path[, class_name])``, ``("step", t, imu, left, right)``,
``("attach", frames_path)`` (then a step's ``left``, ``right`` may be the shapes of the
pair in that shared memory, :mod:`.frames`), ``("quit",)``; and the per-frame ``step`` as a
packed request (:func:`pack_step`: the time, the IMU rows and the pair's shapes in a fixed
binary layout, the pair in the shared memory), which costs no pickling either way.
"""

from __future__ import annotations

import importlib.util
import struct
import time
from typing import Any

import numpy as np

#: a packed step: t (s), the number of IMU rows, the left and right images' (rows, cols),
#: padding to 32 bytes; then the IMU rows, float64 ``[t wx wy wz ax ay az]``, native byte
#: order (the kit header's ``PackedStep``, which a bridge's ``step_packed`` reads)
STEP_HEADER = struct.Struct("=dI4I4x")


def pack_step(t: float, imu: np.ndarray, shape_left: tuple[int, int], shape_right: tuple[int, int]) -> bytes:
    """A packed step request's data (:meth:`BridgeWorker.step_packed`); ``imu`` is C-contiguous float64 (N, 7)."""
    return STEP_HEADER.pack(t, imu.shape[0], *shape_left, *shape_right) + imu.tobytes()


def load_bridge(path: str) -> Any:
    """Import the bridge extension module from ``path`` (its file, whatever its name)."""
    spec = importlib.util.spec_from_file_location(_module_name(path), path)
    if spec is None or spec.loader is None:
        raise ImportError(f"not an extension module: {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _module_name(path: str) -> str:
    """``_my_bridge`` of ``.../_my_bridge.cpython-311-x86_64-linux-gnu.so`` (its PyInit_ name)."""
    from pathlib import Path

    return Path(path).name.split(".", 1)[0]


class BridgeWorker:
    """One bridge estimator, fed frame by frame."""

    def __init__(self) -> None:
        self.estimator: Any = None
        self.cpu = 0.0
        self.frames: Any = None
        self._views: tuple[Any, tuple[np.ndarray, np.ndarray]] | None = None
        self._has_initialized: bool | None = None
        self._one_call = False
        self._packed_call = False

    def open(self, bridge_path: str, config_path: str, class_name: str = "Estimator") -> None:
        self.estimator = getattr(load_bridge(bridge_path), class_name)(config_path)
        self._has_initialized = None
        self._one_call = callable(getattr(self.estimator, "step", None))
        self._packed_call = callable(getattr(self.estimator, "step_packed", None))

    def attach(self, frames_path: str) -> None:
        """Map the adapter's shared frame buffer (:class:`~.frames.SharedFrames`)."""
        from vio_gym_adapters.native.frames import attach

        self.frames = attach(frames_path)
        self._views = None

    def _pair(self, shape_left: tuple[int, ...], shape_right: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The pair's arrays over the shared frame buffer (made once per pair of shapes)."""
        key = (tuple(shape_left), tuple(shape_right))
        if self._views is None or self._views[0] != key:
            from vio_gym_adapters.native.frames import views

            if self.frames is None:
                raise ValueError("a step names a shared frame buffer, but none is attached")
            self._views = (key, views(self.frames, *key))
        return self._views[1]

    def step(self, t: float, imu: np.ndarray, left: np.ndarray, right: np.ndarray) -> dict[str, Any]:
        """Feed the IMU samples, then the stereo pair at camera time ``t``; return the state.

        ``cpu_seconds`` in the state: this process's CPU time spent in steps so far (s).
        A bridge whose state has no ``initialized`` but which has ``initialized()`` gets
        its answer in the state. ``left``, ``right`` may be the pair's shapes in the shared
        frame buffer.
        """
        c = time.process_time()
        if isinstance(left, tuple):  # shapes: the pair is in the shared frame buffer
            left, right = self._pair(left, right)
        return self._feed(c, t, imu, left, right)

    def step_packed(self, data: memoryview) -> dict[str, Any]:
        """:meth:`step` from a packed request (:func:`pack_step`; the pair in the shared frame buffer).

        A bridge with the kit's ``step_packed`` reads the request and the buffer itself (the
        header's ``PackedStep``): no array is made on this side.
        """
        c = time.process_time()
        if self._packed_call:
            if self.frames is None:
                raise ValueError("a step names a shared frame buffer, but none is attached")
            return self._finish(c, self.estimator.step_packed(data, self.frames))
        t, n, h0, w0, h1, w1 = STEP_HEADER.unpack_from(data)
        imu = np.frombuffer(data, dtype=np.float64, count=7 * n, offset=STEP_HEADER.size).reshape(n, 7)
        if not imu.flags.aligned:  # the request keeps the rows 8-aligned; a copy if not
            imu = imu.copy()
        left, right = self._pair((h0, w0), (h1, w1))
        return self._feed(c, t, imu, left, right)

    def _feed(self, c: float, t: float, imu: np.ndarray, left: np.ndarray, right: np.ndarray) -> dict[str, Any]:
        estimator = self.estimator
        if self._one_call:  # the kit's step: the IMU rows, the pair and the state in one call
            state = estimator.step(t, imu, left, right)
        else:  # a bridge built before it
            if len(imu):
                estimator.feed_imu(imu)
            estimator.feed_stereo(t, left, right)
            state = estimator.state()
        return self._finish(c, state)

    def _finish(self, c: float, state: Any) -> dict[str, Any]:
        """The state as a dict with ``initialized`` (asked of the bridge if absent) and ``cpu_seconds``."""
        if type(state) is not dict:
            state = dict(state)
        if "initialized" not in state:
            if self._has_initialized is None:  # looked up once (a failed lookup costs a raise)
                self._has_initialized = hasattr(self.estimator, "initialized")
            if self._has_initialized:
                state["initialized"] = bool(self.estimator.initialized())
        self.cpu += time.process_time() - c
        state["cpu_seconds"] = self.cpu
        return state
