"""OpenVINS's handler in the native worker: the kit's :class:`~vio_gym_adapters.native.bridge_worker.BridgeWorker`.

OpenVINS's bridge is a kit bridge (``vio_gym_native.hpp``) whose class is also named
``VioManager``; it calls ``std::exit`` on some bad settings and may crash: that kills only
the worker.
"""

from vio_gym_adapters.native.bridge_worker import BridgeWorker, load_bridge

OpenVinsWorker = BridgeWorker

__all__ = ["OpenVinsWorker", "load_bridge"]
