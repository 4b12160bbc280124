"""What an estimator running a native system in a worker owns per episode: a work folder and a worker."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from vio_gym_adapters.native.process import NativeProcess

from vio_gym.run.children import owned_workdir


class WorkerEpisodes:
    """Base of the native adapters (ORB-SLAM3, OpenVINS): one work folder and one worker per episode.

    Subclasses set ``workdir_parent`` (None: the run's scratch folder inside a sweep, else
    the system temp folder) and ``keep_workdir``, call :meth:`_new_workdir` then
    :meth:`_start_worker` in ``reset``, and inherit ``close`` and ``workdir``. The folder
    is made by :func:`vio_gym.run.children.owned_workdir`: inside a sweep's run it goes
    with the run's scratch folder however the run ends.
    """

    workdir_parent: Path | None = None
    keep_workdir: bool = False
    _proc: NativeProcess | None = None
    _workdir: Path | None = None
    _remove_workdir: Callable[[], None] | None = None

    def _new_workdir(self, system: str) -> Path:
        self._workdir, self._remove_workdir = owned_workdir(
            f"vio_gym_{system}_", self.workdir_parent, keep=self.keep_workdir)
        return self._workdir

    def _start_worker(self, system: str, label: str, timeout: float,
                      handler: str | None = None) -> NativeProcess:
        assert self._workdir is not None, "_new_workdir first"
        self._proc = NativeProcess(handler or system, self._workdir, label=label, timeout=timeout,
                                   log_name=system)
        return self._proc

    @property
    def child_cpu_seconds(self) -> float | None:
        """The worker's CPU time (s) as of its last answer (see :func:`vio_gym.run.realtime.cpu_clock`),
        or None without a worker."""
        return None if self._proc is None else self._proc.cpu_seconds

    @property
    def workdir(self) -> Path | None:
        """The current episode's work folder (its settings files and the system's log)."""
        return self._workdir

    def close(self) -> None:
        """Stop the worker (idempotent) and remove the work folder unless kept."""
        if self._proc is not None:
            self._proc.close()
            self._proc = None
        if self._workdir is not None and not self.keep_workdir:
            remove, self._remove_workdir = self._remove_workdir, None
            if remove is not None:
                remove()
            else:  # a folder set by hand
                shutil.rmtree(self._workdir, ignore_errors=True)
            self._workdir = None
