"""The kit's handler in the native worker process: one bridge module, one estimator in it.

Loads a bridge extension module (built with ``vio_gym_native.hpp``) from its file and owns
one instance of its estimator class. The system may ``exit()``, abort or crash: that kills
only the worker (:mod:`vio_gym_adapters.native.worker`). Requests:
``("open", bridge_path, config_path[, class_name])``, ``("step", t, imu, left, right)``,
``("attach", frames_path)`` (then a step's ``left``, ``right`` may be the shapes of the
pair in that shared memory, :mod:`.frames`), ``("quit",)``.
"""

from __future__ import annotations

import importlib.util
import time
from typing import Any

import numpy as np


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

    def open(self, bridge_path: str, config_path: str, class_name: str = "Estimator") -> None:
        self.estimator = getattr(load_bridge(bridge_path), class_name)(config_path)

    def attach(self, frames_path: str) -> None:
        """Map the adapter's shared frame buffer (:class:`~.frames.SharedFrames`)."""
        from vio_gym_adapters.native.frames import attach

        self.frames = attach(frames_path)

    def step(self, t: float, imu: np.ndarray, left: np.ndarray, right: np.ndarray) -> dict[str, Any]:
        """Feed the IMU samples, then the stereo pair at camera time ``t``; return the state.

        ``cpu_seconds`` in the state: this process's CPU time spent in steps so far (s).
        A bridge whose state has no ``initialized`` but which has ``initialized()`` gets
        its answer in the state.
        """
        c = time.process_time()
        if isinstance(left, tuple):  # shapes: the pair is in the shared frame buffer
            from vio_gym_adapters.native.frames import views

            left, right = views(self.frames, left, right)
        if len(imu):
            self.estimator.feed_imu(imu)
        self.estimator.feed_stereo(t, left, right)
        state = dict(self.estimator.state())
        if "initialized" not in state and hasattr(self.estimator, "initialized"):
            state["initialized"] = bool(self.estimator.initialized())
        self.cpu += time.process_time() - c
        state["cpu_seconds"] = self.cpu
        return state
