"""Housekeeping: temporary folders of dead sweeps are removed at the next start (never a
live one's), and the ETA comes from the remaining runs' expected cost per estimator and
sequence duration, not from the mean of the runs so far."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from vio_gym.sweep import RunSpec
from vio_gym.sweep.housekeeping import owned_tempdir, process_start_time, remove_stale_tempdirs
from vio_gym.sweep.runner import RunCosts
from vio_gym.sweep.validation import environment_key


def test_folders_of_dead_owners_go_and_live_ones_stay(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / "vio_gym_run_stale"
    stale.mkdir()
    (stale / ".owner").write_text(json.dumps({"pid": dead.pid, "start": 1, "inode": stale.stat().st_ino}))
    (stale / "record.pkl").write_bytes(b"x")
    reused = tmp_path / "vio_gym_run_reused"  # a live pid, but another process's start time
    reused.mkdir()
    (reused / ".owner").write_text(json.dumps({"pid": os.getpid(), "start": process_start_time(os.getpid()) - 1,
                                               "inode": reused.stat().st_ino}))
    old = tmp_path / "vio_gym_dask_old"  # no owner file, a day old: not provably vio-gym's, kept
    old.mkdir()
    os.utime(old, (time.time() - 2 * 86400,) * 2)
    fresh = tmp_path / "vio_gym_run_fresh"  # no owner file yet: may be being made now
    fresh.mkdir()
    other = tmp_path / "something_else"
    other.mkdir()
    with owned_tempdir("vio_gym_run_", root=tmp_path) as live:
        removed = remove_stale_tempdirs(root=tmp_path)
        assert sorted(p.name for p in removed) == sorted([stale.name, reused.name])
        assert live.is_dir() and fresh.is_dir() and other.is_dir() and old.is_dir()
    assert not live.exists()


def test_a_sigkilled_sweeps_run_folder_is_removed_at_the_next_start(tmp_path):
    code = ("import time; from vio_gym.sweep.housekeeping import owned_tempdir\n"
            f"cm = owned_tempdir('vio_gym_run_', root={str(tmp_path)!r}); p = cm.__enter__(); print(p, flush=True)\n"
            "time.sleep(600)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    folder = proc.stdout.readline().strip()
    assert os.path.isdir(folder) and remove_stale_tempdirs(root=tmp_path) == []
    proc.kill()  # SIGKILL: no clean-up ran
    proc.wait()
    assert os.path.isdir(folder)
    assert [str(p) for p in remove_stale_tempdirs(root=tmp_path)] == [folder]


def _spec(label: str, duration: float, seed: int = 0) -> RunSpec:
    return RunSpec("synthetic/tunnel", {"duration": duration}, estimator="gt_replay", seed=seed,
                   tags={"label": label})


def test_the_eta_weighs_each_remaining_run_by_its_estimator_and_duration():
    durations = {environment_key(_spec("x", d)): d for d in (10.0, 60.0)}
    costs = RunCosts(durations)
    for seed in range(4):  # the fast estimator finishes first: 1 s per 10 s run
        costs.observe(_spec("fast", 10.0, seed), 1.0)
    costs.observe(_spec("slow", 10.0), 12.0)  # one slow run: 12 s per 10 s of data
    remaining = [_spec("slow", 10.0, s) for s in range(1, 4)] + [_spec("slow", 60.0)]
    # 3 x 12 s + 1 x 72 s on 2 workers; the mean so far (3.2 s/run) would say 6.4 s
    assert costs.eta(remaining, workers=2) == max((36 + 72) / 2, 72)
    assert costs.expected(_spec("new", 60.0)) == (4 * 1.0 + 12.0) / 50.0 * 60.0  # borrowed rate
    costs.observe(_spec("slow", 10.0, 9), 30.0, "error")  # a killed run teaches nothing
    assert costs.rate("slow") == 1.2
    assert RunCosts().eta([_spec("slow", 10.0)], 2) is None and RunCosts().eta([], 2) == 0.0
