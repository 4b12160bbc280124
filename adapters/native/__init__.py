"""The native plug-in kit: how a C++ VIO becomes a vio_gym agent (``docs/plugins.md``).

- C++ side: ``vio_gym_native.hpp`` (a bridge class's four members and ``VIO_GYM_BRIDGE``)
  and ``VioGymNative.cmake`` (``vio_gym_add_bridge``), both in this folder.
- Python side: :class:`NativeEstimator`, the adapter's base class (its hooks:
  ``write_config``, and where needed ``bridge_path``, ``to_estimate``, ``diagnostics``).
- Build: :mod:`.build` (tools check, content key, cache, lock, log; :func:`build_bridge`).
- Isolation: :class:`NativeProcess` starts ``python -m vio_gym_adapters.native.worker
  HANDLER``; a crash, exit or hang raises :class:`WorkerDied` naming the signal and the
  system's last lines. :class:`WorkerEpisodes` is the per-episode work folder and worker.
"""

from vio_gym_adapters.native.episode import WorkerEpisodes
from vio_gym_adapters.native.estimator import NativeEstimator
from vio_gym_adapters.native.process import NativeProcess, WorkerDied, describe_exit, log_tail

__all__ = ["NativeEstimator", "NativeProcess", "WorkerDied", "WorkerEpisodes", "describe_exit",
           "log_tail"]
