"""Isolation: a run whose estimator segfaults or hangs is a recorded failure with its
reason, and the sweep goes on to finish every other run.

The misbehaving estimators live here and reach the run processes as
``test_sweep_isolation:Segfaulter`` (a ``module:Class`` estimator name), with this
folder on PYTHONPATH.
"""

from __future__ import annotations

import ctypes
import os
import time
from pathlib import Path

import pytest

from vio_gym.estimator import Estimate
from vio_gym.sweep import ResultStore, parse_scenario, run_sweep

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


def scenario(estimators: list[str], timeout: float = 60):
    return parse_scenario(
        {
            "name": "isolation",
            "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0}}],
            "estimators": [{"name": e, "label": e.rpartition(":")[2]} for e in estimators],
            "timeout": timeout,
            "protocols": {"none": {"kind": "list", "runs": [{"label": "plain", "perturbations": []}]}},
        },
        check_estimators=True,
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


def test_hanging_run_is_killed_at_the_timeout_and_recorded_failed(tmp_path, tests_on_path):
    s = scenario(["test_sweep_isolation:Hanger"], timeout=4)
    summary = run_sweep(s, tmp_path / "out", workers=2, progress=False)
    assert summary.executed == 2 and summary.failed == 2
    for r in rows_by_label(tmp_path / "out")["Hanger"]:
        assert r["status"] == "failed" and r["reason"] == "timeout: no result after 4 s, killed"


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
