"""Harness faults at the sweep's level (issue 26): a fork server killed in the middle of a
sweep costs the run it carried (an ``error``, rerun by a plain resume) and nothing else;
an executor that refuses runs stops the sweep's submissions with one line, and the runs
it refused have no record, so a resume runs them.
"""

from __future__ import annotations

import io
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from vio_gym_adapters.baselines import GroundTruthReplay

from vio_gym.estimator import Estimate
from vio_gym.sweep import ResultStore, RunSpec, parse_scenario, run_sweep
from vio_gym.sweep.executors import RunPool
from vio_gym.sweep.isolation import server_pid
from vio_gym.sweep.runner import Progress, _drain

HERE = Path(__file__).resolve().parent


class HangsOnce(GroundTruthReplay):
    """Tracks perfectly, except that the first run (the one that creates ``marker``)
    writes its pid there and hangs."""

    def __init__(self, marker: str = "", **kw) -> None:
        super().__init__(**kw)
        self.marker = marker

    def step(self, observation) -> Estimate:
        if self.marker and not getattr(self, "_checked", False):
            self._checked = True
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.write(fd, str(os.getpid()).encode())
                os.close(fd)
                time.sleep(3600)
        return super().step(observation)


@pytest.fixture
def tests_on_path(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


def _scenario(marker: Path):
    return parse_scenario(
        {"name": "faults", "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 1.0}}],
         "estimators": [{"name": "test_faults_sweep:HangsOnce", "label": "HangsOnce",
                         "config": {"marker": str(marker)}}],
         "timeout": 600, "baseline": False,
         "protocols": {"oat": {"kind": "oat", "parameters": {"f": {
             "perturbation": {"name": "FocalLengthError", "scale": "$level"},
             "levels": [1.0, 0.99, 1.01], "nominal": 1.0}}}}},
        check_estimators=True, allow_import=True)


@pytest.mark.slow
def test_a_fork_server_killed_mid_sweep_costs_one_error_and_a_resume_reruns_it(tmp_path, tests_on_path):
    marker = tmp_path / "hung.pid"
    killed: list[int] = []

    def kill_the_server_when_marked():
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            if marker.exists() and marker.read_text():
                pid = server_pid()
                killed.append(pid)
                os.kill(pid, signal.SIGKILL)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_the_server_when_marked)
    killer.start()
    out = tmp_path / "out"
    summary = run_sweep(_scenario(marker), out, workers=1, progress=False)
    killer.join()
    assert killed and (summary.executed, summary.errors, summary.failed) == (3, 1, 0)
    with ResultStore(out) as store:
        rows = list(store.rows())
    (lost,) = [r for r in rows if r["status"] == "error"]
    assert lost["reason"].startswith(f"harness: the fork server (pid {killed[0]}) died during the run")
    assert sorted(r["status"] for r in rows) == ["error", "ok", "ok"]  # the sweep went on

    resumed = run_sweep(_scenario(marker), out, workers=1, progress=False)
    assert (resumed.skipped, resumed.executed, resumed.errors) == (2, 1, 0)
    with ResultStore(out) as store:
        assert {r["status"] for r in store.rows()} == {"ok"}


def test_an_executor_that_refuses_runs_stops_submitting_with_one_line(tmp_path):
    pool = RunPool(1)
    pool.shutdown()  # a pool that is gone: submit raises RuntimeError
    todo = [RunSpec("synthetic/tunnel", seed=s) for s in range(3)]
    stream = io.StringIO()
    bar = Progress(todo, stream)
    with ResultStore(tmp_path / "out", create=True) as store:
        # before: the RuntimeError escaped the sweep as a traceback
        assert _drain(pool, todo, 60.0, store, bar, None) == 3
        assert store.statuses() == {}  # no record: a resume runs them
    (line,) = stream.getvalue().splitlines()
    assert line.startswith("vio-gym: executor: cannot submit runs (RuntimeError: cannot schedule new futures")
    assert line.endswith("3 runs not started (a resume runs them)")
