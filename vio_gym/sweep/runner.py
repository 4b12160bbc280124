"""Run a scenario: validate, expand, skip what is finished, execute the rest, store every result.

:func:`run_sweep` is what ``vio-gym sweep`` does. Order of events, so that an error
never touches an existing results folder and a kill never loses a finished run:

1. the scenario is validated, expanded and every distinct estimator, environment and
   perturbation stack is built without running (:mod:`vio_gym.sweep.validation`); the
   executor's options are checked; the results folder is checked to be this
   scenario's (or new) -- all before any file is written;
2. programs that runs of dead sweeps started are killed, the temporary folders of dead
   sweeps are removed; the results folder is locked and
   repaired (what an earlier kill or a user's hand left: re-queued runs and records set
   aside are printed);
3. the executor is started, then the folder is told the plan;
4. runs without a record, runs that ended in ``error`` and (with ``retry_failed``)
   failed runs are submitted;
5. as each finishes, its record is written atomically and indexed, then counted.

A run that the harness could not finish (killed from outside, the harness's timeout,
the executor failing) is an ``error`` record; the summary counts them and
``vio-gym sweep`` exits 1 when there are any.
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

from vio_gym.errors import check_number
from vio_gym.run.children import kill_groups_of_dead_runs
from vio_gym.sweep.executors import check_executor, default_workers, open_executor
from vio_gym.sweep.housekeeping import remove_stale_tempdirs
from vio_gym.sweep.isolation import kill_live_runs, run_isolated
from vio_gym.sweep.scenario import Scenario, scenario_summary
from vio_gym.sweep.spec import RunRecord, RunSpec
from vio_gym.sweep.store import ResultStore
from vio_gym.sweep.validation import environment_key, validate_scenario


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep did: runs planned, skipped (already finished), run now, and of
    those run now how many ``failed`` (the estimator) and ended in ``error`` (the
    harness; runs the executor refused to start count here too, without a record);
    ``repairs`` are the lines repair printed (re-queued, set aside)."""

    out: Path
    planned: int
    skipped: int
    executed: int
    failed: int
    errors: int
    seconds: float
    repairs: tuple[str, ...] = ()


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


class RunCosts:
    """Expected wall time of runs, learnt from the finished ones, for the ETA.

    A run's cost is taken proportional to its sequence's duration, with a rate (wall
    seconds per sequence second) per estimator label: a slow estimator's remaining runs
    weigh what its finished ones took, not the mean of a fast one's. A label with no
    finished run yet borrows the rate of all labels. Errors do not teach it (a killed
    run's time says nothing).

    Args:
        durations: sequence duration (s) per :func:`~vio_gym.sweep.validation.environment_key`.
    """

    def __init__(self, durations: dict[str, float] | None = None) -> None:
        self.durations = dict(durations or {})
        self._wall: dict[str, float] = {}
        self._seq: dict[str, float] = {}

    def _seconds(self, spec: RunSpec) -> float:
        return max(self.durations.get(environment_key(spec), 1.0), 1e-3)

    def observe(self, spec: RunSpec, wall: float, status: str = "ok") -> None:
        """Learn from a finished run that took ``wall`` seconds."""
        if status == "error" or not wall >= 0:
            return
        self._wall[spec.label] = self._wall.get(spec.label, 0.0) + wall
        self._seq[spec.label] = self._seq.get(spec.label, 0.0) + self._seconds(spec)

    def rate(self, label: str) -> float | None:
        """Wall seconds per sequence second of ``label`` (None: nothing learnt yet)."""
        if label in self._seq:
            return self._wall[label] / self._seq[label]
        total = sum(self._seq.values())
        return sum(self._wall.values()) / total if total > 0 else None

    def expected(self, spec: RunSpec) -> float | None:
        """Expected wall time (s) of ``spec``."""
        r = self.rate(spec.label)
        return None if r is None else r * self._seconds(spec)

    def eta(self, remaining: list[RunSpec], workers: int) -> float | None:
        """Seconds until ``remaining`` are done on ``workers`` parallel slots: their total
        cost over the slots, and never less than the longest of them."""
        if not remaining:
            return 0.0
        costs = [self.expected(s) for s in remaining]
        if any(c is None for c in costs):
            return None
        return max(sum(costs) / max(1, min(workers, len(costs))), max(costs))


class Progress:
    """One line per finished run: done/total, failures, errors, elapsed time and ETA."""

    def __init__(
        self,
        todo: list[RunSpec],
        stream: IO[str] | None = None,
        enabled: bool = True,
        *,
        costs: RunCosts | None = None,
        workers: int = 1,
    ) -> None:
        self.total = len(todo)
        self.remaining = {s.run_id: s for s in todo}
        self.done = 0
        self.failed = 0
        self.errors = 0
        self.start = time.monotonic()
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.costs = costs or RunCosts()
        self.workers = workers

    def eta(self) -> float | None:
        return self.costs.eta(list(self.remaining.values()), self.workers)

    def update(self, record: RunRecord) -> None:
        self.done += 1
        self.failed += record.status == "failed"
        self.errors += record.status == "error"
        self.remaining.pop(record.run_id, None)
        self.costs.observe(record.spec, record.duration, record.status)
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
    """Fail before any run (and before the results folder is touched) if anything the
    scenario's runs need cannot be built (see :func:`vio_gym.sweep.validation.validate_scenario`)."""
    validate_scenario(scenario)


def pending_runs(specs: list[RunSpec], statuses: dict[str, str], retry_failed: bool) -> list[RunSpec]:
    """The runs still to do: no record yet, an ``error`` (the harness's fault, not a
    result), or (with ``retry_failed``) ``failed``."""
    redo = {"failed", "error"} if retry_failed else {"error"}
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
        retry_failed: also run again the runs recorded as failed (errors always are).
        timeout: seconds per run before the harness kills it (default: the scenario's
            ``timeout``); such a run is an ``error``.
        progress: print a progress line per finished run on ``stream`` (stderr).
        on_record: called with each record after it is stored.

    Raises:
        VioGymError: invalid input (nothing is written), a results folder of another
            scenario, a symbolic link in it, a full disk (what is written stays whole).
    """
    t0 = time.monotonic()
    if timeout is not None:
        from vio_gym.sweep.scenario import MAX_SECONDS, MIN_TIMEOUT

        # the scenario's bounds: 1e300 s would overflow every wait (an OverflowError per run)
        timeout = check_number(timeout, "--timeout", low=MIN_TIMEOUT, high=MAX_SECONDS)
    timeout = float(timeout or scenario.timeout)
    check_executor(executor, workers=workers, address=address)
    specs = scenario.expand()
    checked = validate_scenario(scenario, specs)
    out = Path(out)
    ResultStore.check_target(out, scenario.name)
    text = None
    if scenario.path is not None:
        text = Path(scenario.path).read_text(encoding="utf-8")
    kill_groups_of_dead_runs()  # programs left by runs of a sweep killed with SIGKILL
    remove_stale_tempdirs()
    n_workers = workers or default_workers()
    err = stream or sys.stderr
    store = ResultStore(out, create=True)
    with store, store.lock():
        report = store.repair()
        for line in report.messages():
            if progress:
                print(f"repair: {line}", file=err, flush=True)
        statuses = store.statuses()
        todo = pending_runs(specs, statuses, retry_failed)
        costs = RunCosts(checked.durations)
        for rec in store.records([s.run_id for s in specs if s.run_id in statuses]):
            costs.observe(rec.spec, rec.duration, rec.status)
        bar = Progress(todo, stream, enabled=progress, costs=costs, workers=n_workers)
        if progress:
            redo = sum(1 for s in todo if s.run_id in statuses)
            print(
                f"sweep {scenario.name}: {len(specs)} runs, {len(specs) - len(todo)} already "
                f"finished, {len(todo)} to run ({redo} again) on {executor} executor -> {out}",
                file=err,
                flush=True,
            )
        not_started = 0
        if todo:
            with _terminate_as_interrupt(), open_executor(executor, workers=workers, address=address) as ex:
                store.begin(scenario.name, text, scenario_summary(scenario), specs)
                not_started = _drain(ex, todo, timeout, store, bar, on_record)
        else:
            store.begin(scenario.name, text, scenario_summary(scenario), specs)
    return SweepSummary(
        out=out,
        planned=len(specs),
        skipped=len(specs) - len(todo),
        executed=bar.done,
        failed=bar.failed,
        errors=bar.errors + not_started,
        seconds=time.monotonic() - t0,
        repairs=tuple(report.messages()),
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


def _drain(ex, todo, timeout, store, bar, on_record) -> int:
    """Submit ``todo``, store each record as it comes; the number of runs not started
    because the executor refused them (a dead pool or cluster: said in one line on the
    progress stream; they have no record, so a resume runs them)."""
    futures: dict[Future, RunSpec] = {}
    not_started = 0
    try:
        for i, spec in enumerate(todo):
            try:
                fut = ex.submit(run_isolated, spec.to_dict(), timeout)
            except Exception as exc:  # noqa: BLE001 - the executor died: stop submitting
                not_started = len(todo) - i
                print(f"vio-gym: executor: cannot submit runs ({type(exc).__name__}: {exc}); {not_started} runs "
                      "not started (a resume runs them)", file=bar.stream, flush=True)
                break
            futures[fut] = spec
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
    return not_started


def _record_of(fut: Future, spec: RunSpec) -> RunRecord:
    """The future's record; an executor-level failure (a lost worker, an exception in
    the harness) is an ``error``: the harness, not the estimator, broke."""
    try:
        record = fut.result()
    except Exception as exc:  # noqa: BLE001 - the worker, not the run, broke
        now = time.time()
        return RunRecord(spec=spec, status="error", reason=f"executor: {type(exc).__name__}: {exc}",
                         started=now, finished=now)
    if not isinstance(record, RunRecord) or record.run_id != spec.run_id:
        now = time.time()
        return RunRecord(spec=spec, status="error", reason="executor returned a foreign result",
                         started=now, finished=now)
    return record
