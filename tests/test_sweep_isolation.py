"""Isolation and outcomes: a run whose estimator segfaults or raises is ``failed`` (the
estimator's fault); a run the harness kills at its timeout, or that something outside
kills, is an ``error`` (not a result: excluded from thresholds, run again by a plain
resume, and the sweep exits 1); the sweep goes on to finish every other run.

The misbehaving estimators live here and reach the run processes as
``test_sweep_isolation:Segfaulter`` (a ``module:Class`` estimator name, allowed with
``allow_import=True``), with this folder on PYTHONPATH.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import Future
from pathlib import Path

import pytest
from vio_gym_adapters.baselines import GroundTruthReplay

from vio_gym.estimator import Estimate
from vio_gym.sweep import ResultStore, RunSpec, parse_scenario, run_sweep

HERE = Path(__file__).resolve().parent


class _Quiet:
    def reset(self, calibration, seed=None) -> None:
        self.frames = 0

    def close(self) -> None:
        pass


class Segfaulter(_Quiet):
    """Dereferences a null pointer on its third frame: a real SIGSEGV."""

    def step(self, observation) -> Estimate:
        self.frames += 1
        if self.frames == 3:
            ctypes.string_at(0)
        return Estimate.not_initialized()


class Hanger(_Quiet):
    """Never answers its second frame."""

    def step(self, observation) -> Estimate:
        self.frames += 1
        if self.frames == 2:
            time.sleep(3600)
        return Estimate.not_initialized()


class Raiser(_Quiet):
    """Raises a Python exception: the episode runner records it as a failed episode."""

    def step(self, observation) -> Estimate:
        raise RuntimeError("estimator exploded on purpose")


class EnvReporter(_Quiet):
    """Fails its first frame naming ``$VIO_GYM_TEST_MARK`` as its run process sees it."""

    def step(self, observation) -> Estimate:
        raise RuntimeError(f"mark={os.environ.get('VIO_GYM_TEST_MARK', 'unset')}")


class KilledOnce(GroundTruthReplay):
    """Tracks perfectly, except that the first run of a sweep (the one that creates the
    file ``marker``) writes its pid there and waits to be killed."""

    def __init__(self, marker: str = "", **kw) -> None:
        super().__init__(**kw)
        self.marker = marker

    def step(self, observation) -> Estimate:
        marker = self.marker
        if marker and not getattr(self, "_checked", False):
            self._checked = True
            try:
                fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                pass
            else:
                os.write(fd, str(os.getpid()).encode())
                os.close(fd)
                time.sleep(3600)
        return super().step(observation)


def scenario(estimators: list[str], timeout: float = 60, protocols: dict | None = None, baseline: bool = True,
             config: dict | None = None):
    return parse_scenario(
        {
            "name": "isolation",
            "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0}}],
            "estimators": [{"name": e, "label": e.rpartition(":")[2], "config": config or {}} for e in estimators],
            "timeout": timeout,
            "baseline": baseline,
            "protocols": protocols or {"none": {"kind": "list", "runs": [{"label": "plain", "perturbations": []}]}},
        },
        check_estimators=True,
        allow_import=True,
    )


@pytest.fixture
def tests_on_path(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    warm_frame_cache(2.0)


def warm_frame_cache(duration: float) -> None:
    """Render the tunnel's frames once here, so run processes read them from the cache
    (a cold render would eat into the runs' timeout)."""
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()


def rows_by_label(out: Path) -> dict[str, list[dict]]:
    by_label: dict[str, list[dict]] = {}
    with ResultStore(out) as store:
        for row in store.rows():
            by_label.setdefault(row["label"], []).append(row)
    return by_label


def test_segfault_and_exception_are_recorded_failures_and_the_sweep_finishes(tmp_path, tests_on_path):
    s = scenario(["test_sweep_isolation:Segfaulter", "test_sweep_isolation:Raiser", "gt_replay"])
    summary = run_sweep(s, tmp_path / "out", workers=2, progress=False)
    assert summary.planned == summary.executed == 6  # baseline + one list run, per estimator
    by_label = rows_by_label(tmp_path / "out")
    assert {r["status"] for r in by_label["gt_replay"]} == {"ok"}
    for r in by_label["Segfaulter"]:
        assert r["status"] == "failed" and "crashed: killed by SIGSEGV" in r["reason"]
    for r in by_label["Raiser"]:
        assert r["status"] == "failed" and "estimator exploded on purpose" in r["reason"]


def test_a_forked_run_sees_the_sweeps_environment_of_now_not_the_fork_servers(tmp_path, tests_on_path,
                                                                             monkeypatch):
    # the fork server outlives a sweep: a variable set after it started (a cache folder,
    # the OpenVINS build to use) must still reach the next sweep's runs
    s = scenario(["test_sweep_isolation:EnvReporter"], baseline=False)
    monkeypatch.delenv("VIO_GYM_TEST_MARK", raising=False)
    run_sweep(s, tmp_path / "first", workers=1, progress=False)  # starts the server if not yet up
    (first,) = rows_by_label(tmp_path / "first")["EnvReporter"]
    assert first["status"] == "failed" and "mark=unset" in first["reason"], first["reason"]
    monkeypatch.setenv("VIO_GYM_TEST_MARK", "set after the server started")
    run_sweep(s, tmp_path / "second", workers=1, progress=False)
    (row,) = rows_by_label(tmp_path / "second")["EnvReporter"]
    assert row["status"] == "failed" and "mark=set after the server started" in row["reason"], row["reason"]


def test_harness_timeout_is_an_error_rerun_by_a_plain_resume_and_the_sweep_exits_1(tmp_path, tests_on_path):
    path = tmp_path / "hang.yaml"
    path.write_text(
        "name: hang\nsequences: [{id: synthetic/tunnel, options: {duration: 2.0}}]\n"
        "estimators: [{name: 'test_sweep_isolation:Hanger', label: Hanger}]\ntimeout: 4\n"
        "protocols: {none: {kind: list, runs: [{label: plain, perturbations: []}]}}\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "vio_gym.cli", "sweep", str(path), "--out", str(out), "--workers", "2",
           "--allow-import"]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert first.returncode == 1, first.stderr
    assert "2 runs ended in error" in first.stderr and "(0 failed, 2 errors)" in first.stdout
    rows = rows_by_label(out)["Hanger"]
    assert [r["status"] for r in rows] == ["error", "error"]
    assert all(r["reason"] == "timeout: no result after 4 s (the harness's limit), killed" for r in rows)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "0 already finished, 2 to run (2 again)" in again.stderr


def test_a_run_killed_from_outside_is_an_error_out_of_the_thresholds_and_rerun_on_resume(
        tmp_path, tests_on_path):
    from vio_gym.report.analysis import summary_rows

    marker = tmp_path / "killed.pid"
    s = scenario(["test_sweep_isolation:KilledOnce"], baseline=False, config={"marker": str(marker)}, protocols={"oat": {"kind": "oat", "parameters": {
        "f": {"perturbation": {"name": "FocalLengthError", "scale": "$level"}, "levels": [1.0, 0.98, 1.02],
              "nominal": 1.0}}}})

    def kill_when_marked():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if marker.exists() and marker.read_text():
                os.kill(int(marker.read_text()), signal.SIGKILL)  # from outside: not the harness
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_when_marked)
    killer.start()
    summary = run_sweep(s, tmp_path / "out", workers=1, progress=False)
    killer.join()
    assert (summary.executed, summary.errors, summary.failed) == (3, 1, 0)
    rows = rows_by_label(tmp_path / "out")["KilledOnce"]
    (killed,) = [r for r in rows if r["status"] == "error"]
    assert killed["level"] == 1.0 and killed["reason"].startswith("killed: by SIGKILL from outside the run")
    (th,) = summary_rows(rows, "oat", "ate_rmse", {"f": {"levels": [0.98, 1.0, 1.02], "nominal": 1.0}})
    assert (th.n_runs, th.n_failed, th.nominal_failed, th.lower, th.upper) == (2, 0, False, None, None)

    resumed = run_sweep(s, tmp_path / "out", workers=1, progress=False)  # a plain resume
    assert (resumed.skipped, resumed.executed, resumed.errors) == (2, 1, 0)
    assert {r["status"] for r in rows_by_label(tmp_path / "out")["KilledOnce"]} == {"ok"}


def test_an_executor_exception_is_an_error_record_not_a_failure():
    from vio_gym.sweep.runner import _record_of

    fut: Future = Future()
    fut.set_exception(OverflowError("cannot convert float infinity to integer"))
    rec = _record_of(fut, RunSpec("synthetic/tunnel"))
    assert rec.status == "error" and rec.reason.startswith("executor: OverflowError")


def test_retry_failed_runs_failed_runs_again_and_nothing_else(tmp_path, tests_on_path):
    s = scenario(["test_sweep_isolation:Raiser", "gt_replay"])
    out = tmp_path / "out"
    run_sweep(s, out, workers=2, progress=False)
    with ResultStore(out) as store:
        first = {r.run_id: (r.status, r.finished) for r in store.records()}
    assert sorted(st for st, _ in first.values()) == ["failed", "failed", "ok", "ok"]

    again = run_sweep(s, out, workers=2, progress=False)
    assert (again.executed, again.skipped) == (0, 4)
    with ResultStore(out) as store:
        assert {r.run_id: (r.status, r.finished) for r in store.records()} == first

    retried = run_sweep(s, out, workers=2, progress=False, retry_failed=True)
    assert (retried.executed, retried.skipped) == (2, 2)
    with ResultStore(out) as store:
        now = {r.run_id: (r.status, r.finished) for r in store.records()}
    for rid, (status, finished) in first.items():
        if status == "ok":
            assert now[rid] == (status, finished)  # not recomputed
        else:
            assert now[rid][0] == "failed" and now[rid][1] > finished  # run again
