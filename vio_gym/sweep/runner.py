"""Run a scenario: expand, skip what is finished, execute the rest, store every result.

:func:`run_sweep` is what ``vio-gym sweep`` does. Order of events, so that an error
never touches an existing results folder and a kill never loses a finished run:

1. the scenario is validated and expanded (errors raise before any file is opened);
2. the results folder is locked, repaired (what an earlier kill left) and told the plan;
3. runs without a record (and, with ``retry_failed``, failed ones) are submitted;
4. as each finishes, its record is written atomically and indexed, then counted.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from vio_gym.sweep.executors import open_executor
from vio_gym.sweep.isolation import kill_live_runs, run_isolated
from vio_gym.sweep.scenario import Scenario, scenario_summary
from vio_gym.sweep.spec import RunRecord, RunSpec, thaw
from vio_gym.sweep.store import ResultStore


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep did: runs planned, skipped (already finished), run now, failed."""

    out: Path
    planned: int
    skipped: int
    executed: int
    failed: int
    errors: int
    seconds: float


def _fmt_time(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else f"{m}m{sec:02d}s"


def describe_run(spec: RunSpec) -> str:
    """A short human name of a run for progress lines."""
    tags = spec.tags
    where = tags.get("protocol", "")
    if tags.get("parameter") is not None:
        where += f" {tags['parameter']}"
    if tags.get("level") is not None:
        where += f"={tags['level']}"
    if tags.get("axes"):
        where += " " + ",".join(f"{k}={v}" for k, v in tags["axes"].items())
    return f"{spec.label} {spec.sequence} {where} seed {spec.seed}"


class Progress:
    """One line per finished run: done/total, failures, elapsed time and ETA."""

    def __init__(self, total: int, stream: IO[str] | None = None, enabled: bool = True) -> None:
        self.total = total
        self.done = 0
        self.failed = 0
        self.errors = 0
        self.start = time.monotonic()
        self.stream = stream or sys.stderr
        self.enabled = enabled

    def eta(self) -> float | None:
        if self.done == 0:
            return None
        elapsed = time.monotonic() - self.start
        return elapsed / self.done * (self.total - self.done)

    def update(self, record: RunRecord) -> None:
        self.done += 1
        self.failed += record.status == "failed"
        self.errors += record.status == "error"
        if not self.enabled:
            return
        eta = self.eta()
        status = record.status if record.reason is None else f"{record.status}: {record.reason}"
        if len(status) > 140:
            status = status[:137] + "..."
        line = (
            f"[{self.done:>{len(str(self.total))}}/{self.total}] "
            f"{self.failed} failed, {self.errors} errors | "
            f"{_fmt_time(time.monotonic() - self.start)} elapsed"
            f"{'' if eta is None else ', ETA ' + _fmt_time(eta)} | "
            f"{describe_run(record.spec)}: {status} ({record.duration:.1f} s)"
        )
        print(line, file=self.stream, flush=True)


def preflight(scenario: Scenario) -> None:
    """Fail before any run (and before the results folder is touched) if a sequence
    cannot be opened or a registered estimator is unavailable: one clear error instead
    of thousands of errored runs."""
    from vio_gym.errors import EstimatorError

    names = {e for e, _, _ in scenario.estimators if ":" not in e}
    if names:
        from vio_gym.estimators import estimator_status

        status = estimator_status()
        for i, (name, _, _) in enumerate(scenario.estimators):
            ok, why = status.get(name, (True, ""))
            if name in names and not ok:
                raise EstimatorError(f"estimator {name!r} is unavailable: {why}",
                                     file=scenario.path, field=f"estimators[{i}].name")
    from vio_gym.data.catalog import open_sequence
    from vio_gym.errors import VioGymError

    seen = set()
    for i, (sid, options) in enumerate(scenario.sequences):
        key = (sid, repr(sorted(options.items())))
        if key in seen:
            continue
        seen.add(key)
        try:
            seq = open_sequence(sid, **thaw(options))
        except VioGymError as exc:
            raise type(exc)(f"sequence {sid!r} cannot be opened: {exc.message}",
                            file=scenario.path, field=f"sequences[{i}]") from None
        seq.close()


def pending_runs(specs: list[RunSpec], statuses: dict[str, str], retry_failed: bool) -> list[RunSpec]:
    """The runs still to do: no record yet, or (with ``retry_failed``) not ok."""
    redo = {"failed", "error"} if retry_failed else set()
    return [s for s in specs if s.run_id not in statuses or statuses[s.run_id] in redo]


def run_sweep(
    scenario: Scenario,
    out: str | Path,
    *,
    executor: str = "process",
    workers: int | None = None,
    address: str | None = None,
    retry_failed: bool = False,
    timeout: float | None = None,
    progress: bool = True,
    stream: IO[str] | None = None,
    on_record: Callable[[RunRecord], None] | None = None,
) -> SweepSummary:
    """Run every run of ``scenario`` not yet finished in ``out``; see the module doc.

    Args:
        scenario: a validated scenario (:func:`~vio_gym.sweep.scenario.load_scenario`).
        out: the results folder (created if missing).
        executor, workers, address: see :func:`~vio_gym.sweep.executors.open_executor`.
        retry_failed: run again the runs recorded as failed or error.
        timeout: seconds per run (default: the scenario's ``timeout``).
        progress: print a progress line per finished run on ``stream`` (stderr).
        on_record: called with each record after it is stored.
    """
    t0 = time.monotonic()
    specs = scenario.expand()
    timeout = float(timeout or scenario.timeout)
    preflight(scenario)
    out = Path(out)
    store = ResultStore(out, create=True)
    store.check_owner(scenario.name)
    with store, store.lock():
        store.repair()
        text = None
        if scenario.path is not None:
            text = Path(scenario.path).read_text(encoding="utf-8")
        store.begin(scenario.name, text, scenario_summary(scenario), specs)
        todo = pending_runs(specs, store.statuses(), retry_failed)
        bar = Progress(len(todo), stream, enabled=progress)
        if progress:
            print(
                f"sweep {scenario.name}: {len(specs)} runs, {len(specs) - len(todo)} already "
                f"finished, {len(todo)} to run on {executor} executor -> {out}",
                file=stream or sys.stderr,
                flush=True,
            )
        if todo:
            with _terminate_as_interrupt(), open_executor(executor, workers=workers, address=address) as ex:
                _drain(ex, todo, timeout, store, bar, on_record)
    return SweepSummary(
        out=out,
        planned=len(specs),
        skipped=len(specs) - len(todo),
        executed=bar.done,
        failed=bar.failed,
        errors=bar.errors,
        seconds=time.monotonic() - t0,
    )


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM stops the sweep like Ctrl-C: runs in flight are killed, records kept."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _drain(ex, todo, timeout, store, bar, on_record) -> None:
    futures: dict[Future, RunSpec] = {}
    try:
        for spec in todo:
            futures[ex.submit(run_isolated, spec.to_dict(), timeout)] = spec
        remaining = set(futures)
        while remaining:
            done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
            for fut in done:
                record = _record_of(fut, futures[fut])
                store.write(record)
                bar.update(record)
                if on_record is not None:
                    on_record(record)
    except BaseException:
        for fut in futures:
            fut.cancel()
        kill_live_runs()
        raise


def _record_of(fut: Future, spec: RunSpec) -> RunRecord:
    """The future's record; an executor-level failure (lost worker) is a failed run."""
    try:
        record = fut.result()
    except Exception as exc:  # noqa: BLE001 - the worker, not the run, broke
        now = time.time()
        return RunRecord(spec=spec, status="failed", reason=f"executor: {type(exc).__name__}: {exc}",
                         started=now, finished=now)
    if not isinstance(record, RunRecord) or record.run_id != spec.run_id:
        now = time.time()
        return RunRecord(spec=spec, status="error", reason="executor returned a foreign result",
                         started=now, finished=now)
    return record
