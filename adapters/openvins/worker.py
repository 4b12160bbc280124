"""OpenVINS's handler in the native worker process (:mod:`vio_gym_adapters.native.worker`).

Loads vio_gym's bridge module (built by ``vio-gym build openvins``) from its file and owns
one ``VioManager``. OpenVINS calls ``std::exit`` on some bad settings and may crash: that
kills only the worker. Requests: ``("open", bridge_path, config_path)``,
``("step", t, imu, left, right)``, ``("quit",)``.
"""

from __future__ import annotations

import importlib.util
import time
from typing import Any

import numpy as np


def load_bridge(path: str) -> Any:
    """Import the bridge extension module from ``path`` (a file in the vio_gym cache)."""
    spec = importlib.util.spec_from_file_location("_ov_bridge", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"not an extension module: {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class OpenVinsWorker:
    """One OpenVINS ``VioManager``, fed frame by frame."""

    def __init__(self) -> None:
        self.manager: Any = None
        self.cpu = 0.0

    def open(self, bridge_path: str, config_path: str) -> None:
        self.manager = load_bridge(bridge_path).VioManager(config_path)

    def step(self, t: float, imu: np.ndarray, left: np.ndarray, right: np.ndarray) -> dict[str, Any]:
        """Feed the IMU samples, then the stereo pair at camera time ``t``; return the state.

        ``cpu_seconds`` in the state: this process's CPU time spent in steps so far (s).
        """
        c = time.process_time()
        if len(imu):
            self.manager.feed_imu(imu)
        self.manager.feed_stereo(t, left, right)
        state = self.manager.state()
        state["initialized"] = bool(self.manager.initialized())
        self.cpu += time.process_time() - c
        state["cpu_seconds"] = self.cpu
        return state
