"""SchurVINS's handler in the native worker process (:mod:`vio_gym_adapters.native.worker`).

Loads vio_gym's bridge module (built by ``vio-gym build schurvins``) from its file and owns
one SVO stereo frame handler with SchurVINS enabled. SVO aborts on a failed ``CHECK`` (a
bad setting, e.g. ``max_fts: 0``) and may crash: that kills only the worker. Requests:
``("open", bridge_path, settings_path, calib_path)``, ``("step", t_ns, imu, left, right)``,
``("quit",)``.
"""

from __future__ import annotations

import importlib.util
import time
from typing import Any

import numpy as np


def load_bridge(path: str) -> Any:
    """Import the bridge extension module ``_svo_bridge`` from ``path`` (a file in the vio_gym cache)."""
    spec = importlib.util.spec_from_file_location("_svo_bridge", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"not an extension module: {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class SchurVinsWorker:
    """One SVO ``FrameHandlerStereo`` (SchurVINS on), fed frame by frame."""

    def __init__(self) -> None:
        self.handler: Any = None
        self.cpu = 0.0

    def open(self, bridge_path: str, settings_path: str, calib_path: str) -> list[str]:
        """Construct the frame handler; returns the option keys the bridge read."""
        self.handler = load_bridge(bridge_path).FrameHandlerStereo(settings_path, calib_path)
        return list(self.handler.keys_read())

    def step(self, t_ns: int, imu: np.ndarray, left: np.ndarray, right: np.ndarray) -> dict[str, Any]:
        """Feed the IMU samples, then the stereo pair at camera time ``t_ns``; return the state.

        ``cpu_seconds`` in the state: this process's CPU time spent in steps so far (s);
        ``fed``: False if SVO skipped the frame (attitude not yet aligned with gravity).
        """
        c = time.process_time()
        if len(imu):
            self.handler.feed_imu(imu)
        fed = bool(self.handler.feed_stereo(int(t_ns), left, right))
        state = self.handler.state()
        self.cpu += time.process_time() - c
        state["fed"] = fed
        state["cpu_seconds"] = self.cpu
        return state
