"""Where runs execute: a local pool of run processes, a Dask cluster or a Ray cluster.

Every executor here is a :class:`concurrent.futures.Executor`, and every run is
submitted as ``run_isolated(spec_dict, timeout)``, so each run gets its own process
and timeout wherever it lands, and only the small spec crosses the wire.

- ``process`` (default): at most ``workers`` runs at a time on this machine, each in a
  fresh child process (:class:`RunPool`).
- ``dask``: ``distributed.Client(address).get_executor(pure=False)`` (``pure=False``:
  two identical submissions must both run); without an address a
  ``LocalCluster`` with ``workers`` single-threaded, non-daemonic worker processes on
  loopback (so their runs fork from a preloaded server; on daemonic workers of a remote
  cluster each run starts a fresh interpreter instead).
- ``ray``: :class:`RayExecutor`, a submit shim over ``ObjectRef.future()``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Any

from vio_gym.errors import VioGymError

EXECUTORS = ("process", "dask", "ray")


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class RunPool(ThreadPoolExecutor):
    """A local executor whose tasks each start (and wait for) one run process.

    The threads only wait; the work happens in the children that
    :func:`~vio_gym.sweep.isolation.run_isolated` starts, so ``workers`` is the number
    of runs in flight.
    """

    def __init__(self, workers: int) -> None:
        super().__init__(max_workers=workers, thread_name_prefix="vio_gym_run")


class RayExecutor(Executor):
    """``concurrent.futures`` face of Ray: ``submit`` returns ``ObjectRef.future()``."""

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        import ray

        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                kw["address"] = address
            else:
                kw["num_cpus"] = workers or default_workers()
            ray.init(**kw)
        self._remote: dict[Callable, Any] = {}

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self._ray.remote(num_cpus=1, max_retries=0)(fn)
        return remote.remote(*args, **kwargs).future()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


_PACKAGES = {"dask": ("distributed", "the dask executor needs the 'distributed' package (pip install 'vio-gym[dask]')"),
             "ray": ("ray", "the ray executor needs the 'ray' package (pip install 'vio-gym[ray]')")}


def check_executor(kind: str = "process", *, workers: int | None = None, address: str | None = None) -> None:
    """Check the executor's options without starting anything (raises VioGymError naming
    the flag): a known kind, ``workers >= 1``, an address only for Dask or Ray, and the
    package a kind needs installed."""
    if kind not in EXECUTORS:
        raise VioGymError(f"unknown executor {kind!r}; choose {', '.join(EXECUTORS)}", field="--executor")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise VioGymError(f"must be an integer >= 1, got {workers!r}", field="--workers")
    if kind == "process":
        if address:
            raise VioGymError("the process executor runs locally; --address is for dask or ray", field="--address")
        return
    if address is not None and not (isinstance(address, str) and address.strip()):
        raise VioGymError(f"must be a scheduler address, got {address!r}", field="--address")
    package, why = _PACKAGES[kind]
    try:
        found = importlib.util.find_spec(package) is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise VioGymError(why, field="--executor")


@contextlib.contextmanager
def open_executor(
    kind: str = "process",
    *,
    workers: int | None = None,
    address: str | None = None,
    scratch: str | os.PathLike[str] | None = None,
) -> Iterator[Executor]:
    """An executor of ``kind`` (see the module docstring), shut down on exit.

    Args:
        kind: ``process``, ``dask`` or ``ray``.
        workers: runs in flight (process; local Dask/Ray clusters). Default: the cores.
        address: scheduler address of an existing Dask or Ray cluster.
        scratch: folder for a local Dask cluster's spill space (default: a temp folder,
            so no ``dask-scratch-space`` lands in the working directory).
    """
    check_executor(kind, workers=workers, address=address)
    n = workers or default_workers()
    if kind == "process":
        pool = RunPool(n)
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    if kind == "dask":
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise VioGymError(_PACKAGES["dask"][1], field="--executor") from None
        with contextlib.ExitStack() as stack:
            if address:
                client = stack.enter_context(Client(address))
            else:
                if scratch is None:
                    from vio_gym.sweep.housekeeping import owned_tempdir

                    scratch = stack.enter_context(owned_tempdir("vio_gym_dask_"))
                import dask

                # non-daemonic workers may fork runs from a preloaded server (a fresh
                # interpreter per run costs ~2 s more here)
                stack.enter_context(dask.config.set({
                    "distributed.worker.daemon": False,
                    "temporary-directory": str(scratch),  # else dask-scratch-space in the cwd
                }))
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                        local_directory=str(scratch),
                    )
                )
                client = stack.enter_context(Client(cluster))
            yield client.get_executor(pure=False)
        return
    try:
        import ray  # noqa: F401
    except ImportError:
        raise VioGymError(_PACKAGES["ray"][1], field="--executor") from None
    ex = RayExecutor(address, n)
    try:
        yield ex
    finally:
        ex.shutdown()
