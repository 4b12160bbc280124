"""What an estimator running a native system in a worker owns per episode: a work folder and a worker."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from vio_gym_adapters.native.process import NativeProcess


class WorkerEpisodes:
    """Base of the native adapters (ORB-SLAM3, OpenVINS): one work folder and one worker per episode.

    Subclasses set ``workdir_parent`` (None: the system temp folder) and ``keep_workdir``,
    call :meth:`_new_workdir` then :meth:`_start_worker` in ``reset``, and inherit
    ``close`` and ``workdir``.
    """

    workdir_parent: Path | None = None
    keep_workdir: bool = False
    _proc: NativeProcess | None = None
    _workdir: Path | None = None

    def _new_workdir(self, system: str) -> Path:
        parent = self.workdir_parent
        if parent is not None:
            parent.mkdir(parents=True, exist_ok=True)
        self._workdir = Path(tempfile.mkdtemp(prefix=f"vio_gym_{system}_", dir=parent))
        return self._workdir

    def _start_worker(self, system: str, label: str, timeout: float) -> NativeProcess:
        assert self._workdir is not None, "_new_workdir first"
        self._proc = NativeProcess(system, self._workdir, label=label, timeout=timeout)
        return self._proc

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
            shutil.rmtree(self._workdir, ignore_errors=True)
            self._workdir = None
