"""A Morris sweep stopped midway and resumed gives the same indices as one that ran
straight through: a design point is an ordinary run, so resuming is the sweep's own
(nothing finished is recomputed), and the indices of a part-finished design leave out
the trajectories not yet whole and say so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sensitivity_helpers import PARAMETERS, analytic_scenario

from vio_gym.sensitivity.analysis import analyse
from vio_gym.sweep import ResultStore, load_scenario, run_sweep


def scenario_file(tmp_path: Path, trajectories: int, duration: float = 1.0) -> Path:
    path = tmp_path / "morris.yaml"
    path.write_text(analytic_scenario("morris_resume", {"screen": {
        "kind": "morris", "trajectories": trajectories, "seed": 11, "parameters": PARAMETERS}}, duration=duration))
    return path


def indices(out: Path):
    with ResultStore(out) as store:
        (res,) = analyse(store.plan()["scenario"], store.rows())
    return res


class Stop(KeyboardInterrupt):
    """What Ctrl-C or SIGTERM raises in a sweep: runs in flight are killed, records kept."""


def test_a_morris_sweep_interrupted_midway_resumes_to_the_same_indices(tmp_path):
    scenario = load_scenario(scenario_file(tmp_path, 6), allow_import=True)
    n = len(scenario.expand())
    straight = run_sweep(scenario, tmp_path / "straight", workers=2, progress=False)
    assert straight.executed == n and straight.errors == 0

    seen = []

    def stop_after_seven(record):
        seen.append(record.run_id)
        if len(seen) == 7:
            raise Stop("interrupted")

    with pytest.raises(Stop):
        run_sweep(scenario, tmp_path / "resumed", workers=2, progress=False, on_record=stop_after_seven)
    part = indices(tmp_path / "resumed")
    assert part.used < part.planned == 6 and part.excluded.get("not run", 0) == part.planned - part.used
    with ResultStore(tmp_path / "resumed") as store:
        finished = {r["run_id"]: store.load(r["run_id"], trajectories=False).finished for r in store.rows()}
    assert 7 <= len(finished) < n

    rest = run_sweep(scenario, tmp_path / "resumed", workers=2, progress=False)
    assert rest.skipped == len(finished) and rest.executed == n - len(finished)
    with ResultStore(tmp_path / "resumed") as store:
        for rid, when in finished.items():  # not recomputed
            assert store.load(rid, trajectories=False).finished == when
    a, b = indices(tmp_path / "straight"), indices(tmp_path / "resumed")
    assert a.used == b.used == 6 and not b.excluded
    assert a.indices == b.indices  # the same numbers, bit for bit


@pytest.mark.slow
def test_a_morris_sweep_sigkilled_midway_resumes_to_the_same_indices(tmp_path):
    path = scenario_file(tmp_path, 5, duration=2.0)
    scenario = load_scenario(path, allow_import=True)
    n = len(scenario.expand())
    run_sweep(scenario, tmp_path / "straight", workers=2, progress=False)

    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "vio_gym.cli", "sweep", str(path), "--out", str(out), "--workers", "1",
           "--allow-import", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 300
    records = []
    while len(records) < 6:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "sweep made no progress"
        time.sleep(0.05)
        records = list((out / "runs").glob("*/record.json")) if (out / "runs").exists() else []
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and the run in flight
    proc.wait()
    proc.stderr.close()
    killed_at = len(list((out / "runs").glob("*/record.json")))
    assert 6 <= killed_at < n

    done = subprocess.run(cmd[:-1], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"{killed_at} already finished" in done.stderr
    a, b = indices(tmp_path / "straight"), indices(out)
    assert a.used == b.used == 5 and a.indices == b.indices
