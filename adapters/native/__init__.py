"""Worker-process isolation shared by the native systems (ORB-SLAM3, OpenVINS).

:class:`NativeProcess` starts ``python -m vio_gym_adapters.native.worker SYSTEM``, which
runs that system's handler (:data:`~.worker.HANDLERS`); a crash, exit or hang raises
:class:`WorkerDied` naming the signal and the system's last lines. :class:`WorkerEpisodes`
is the adapters' common base (a work folder and a worker per episode, ``close``).
"""

from vio_gym_adapters.native.episode import WorkerEpisodes
from vio_gym_adapters.native.process import NativeProcess, WorkerDied, describe_exit, log_tail

__all__ = ["NativeProcess", "WorkerDied", "WorkerEpisodes", "describe_exit", "log_tail"]
