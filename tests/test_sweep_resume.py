"""Resumability: a sweep SIGKILLed mid-way resumes with every run exactly once, the
finished runs not recomputed, and no partial file anywhere."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vio_gym.sweep import ResultStore, load_scenario

SCENARIO = """
name: resume
sequences:
  - id: synthetic/tunnel
    options: {duration: 2.0}
estimators: [gt_replay, dead_reckoning]
seeds: [0, 1]
timeout: 120
protocols:
  oat:
    kind: oat
    parameters:
      f:
        perturbation: {name: FocalLengthError, scale: $level}
        levels: [0.9, 0.95, 1.0, 1.05]
"""


def warm_frame_cache(duration: float) -> None:
    """Render the tunnel's frames once here, so run processes read them from the cache."""
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()


def _records(out: Path) -> list[Path]:
    return sorted((out / "runs").glob("*/record.json")) if (out / "runs").exists() else []


def _sweep(scenario: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "vio_gym.cli", "sweep", str(scenario), "--out", str(out), "--workers", "1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, so the kill reaches its runs too
    )


@pytest.mark.slow
def test_sigkilled_sweep_resumes_with_every_run_once_and_nothing_recomputed(tmp_path):
    scenario = tmp_path / "resume.yaml"
    scenario.write_text(SCENARIO)
    warm_frame_cache(2.0)
    out = tmp_path / "out"
    planned = {s.run_id for s in load_scenario(scenario).expand()}
    assert len(planned) == 20

    proc = _sweep(scenario, out)
    deadline = time.monotonic() + 240
    while len(_records(out)) < 4:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "sweep made no progress"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and the run in flight, mid-way
    proc.wait()
    proc.stderr.close()

    # whatever the kill left: only whole records
    finished_before = {}
    for rec in _records(out):
        doc = json.loads(rec.read_text())  # parses: never a torn record
        finished_before[doc["run_id"]] = doc["finished"]
    assert 4 <= len(finished_before) < len(planned)

    done = subprocess.run(
        [sys.executable, "-m", "vio_gym.cli", "sweep", str(scenario), "--out", str(out), "--workers", "2"],
        capture_output=True, text=True, timeout=400,
    )
    assert done.returncode == 0, done.stderr
    assert f"{len(finished_before)} already finished" in done.stderr

    run_dirs = sorted(p.name for p in (out / "runs").iterdir())
    assert sorted(run_dirs) == sorted(planned)  # every run exactly once, nothing else
    with ResultStore(out) as store:
        rows = store.rows()
        assert sorted(r["run_id"] for r in rows) == sorted(planned)
        for rid, finished in finished_before.items():
            assert store.load(rid, trajectories=False).finished == finished  # not recomputed
        for rid in planned:
            rec = store.load(rid)  # trajectories named by the record exist and parse
            assert rec.status == "ok" and rec.trajectory is not None
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    for run_dir in (out / "runs").iterdir():
        doc = json.loads((run_dir / "record.json").read_text())
        assert sorted(p.name for p in run_dir.iterdir()) == sorted(["record.json", *doc["files"].values()])


def test_killed_driver_leaves_no_run_process_behind(tmp_path):
    scenario = tmp_path / "resume.yaml"
    scenario.write_text(SCENARIO.replace("duration: 2.0", "duration: 8.0"))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vio_gym.cli", "sweep", str(scenario), "--out", str(out), "--workers", "2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    children: list[int] = []
    while len(children) < 3:  # at least one run process besides the pool's helpers
        assert time.monotonic() < deadline and proc.poll() is None
        children = _children(proc.pid)
        time.sleep(0.05)
    time.sleep(0.5)
    children = _children(proc.pid)
    proc.send_signal(signal.SIGKILL)  # only the driver: its run processes must follow it
    proc.wait()
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in children if _alive(pid)]


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (runs are children of the sweep or of its fork server)."""
    if not Path(f"/proc/{pid}/task").exists():
        pytest.skip("/proc not available")
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = list(Path(f"/proc/{p}/task").iterdir())
        except OSError:
            continue
        for task in tasks:
            try:
                kids = [int(x) for x in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return sorted(set(out))


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return False
    return state != "Z"
