"""An external system's program goes with the run (issue 26): its whole process group --
a helper it forked included -- is killed on its own timeout, on Ctrl-C, and when the
harness kills the run (the harness's timeout), and its work folder is removed on every
one of those paths. Checked by the pids the program writes, not by trusting the code.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest
from vio_gym_adapters.external import ExternalProcess, run_offline_episode

from vio_gym.data.export import export_euroc
from vio_gym.sweep.housekeeping import process_alive
from vio_gym.sweep.isolation import run_isolated
from vio_gym.sweep.spec import RunSpec
from vio_gym.wrappers.testing import tiny_env, tiny_sequence

# forks a helper that sleeps, writes "its pid, the helper's pid, its work folder", sleeps
# (no braces: the spec fills {placeholders} into every argument)
FORKER = """
import os, subprocess, sys, time
helper = subprocess.Popen(["sleep", "300"])
with open(sys.argv[1] + ".tmp", "w") as fh:
    fh.write("%d %d %s" % (os.getpid(), helper.pid, sys.argv[2]))
os.replace(sys.argv[1] + ".tmp", sys.argv[1])
time.sleep(300)
"""


def _spec(pids: Path, timeout: float) -> dict:
    return {"name": "forker", "command": ["{python}", "-c", FORKER, str(pids), "{workdir}"],
            "timeout": timeout, "trajectory": {"path": "{output}/never.txt"}}


def _read_pids(pids: Path, seconds: float = 120.0) -> tuple[int, int, Path]:
    deadline = time.monotonic() + seconds
    while not pids.exists():
        if time.monotonic() > deadline:
            raise AssertionError("the program never started")
        time.sleep(0.05)
    program, helper, workdir = pids.read_text().split(" ", 2)
    return int(program), int(helper), Path(workdir)


def _gone(*pids: int, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while any(process_alive(p) for p in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.fixture
def no_orphans():
    """Kill, after the test, whatever a failing test left running."""
    left: list[int] = []
    yield left
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.slow
def test_its_own_timeout_kills_the_program_and_its_helper_and_removes_its_folder(tmp_path, no_orphans):
    pids = tmp_path / "pids"
    result = run_offline_episode(tiny_env(frames=4, width=32, height=24),
                                 ExternalProcess(_spec(pids, timeout=15)), seed=0)
    program, helper, workdir = _read_pids(pids, seconds=0)
    no_orphans += [program, helper]
    assert result.failed and "timed out after 15 s" in result.failure.detail
    assert _gone(program, helper)
    assert not workdir.exists()


@pytest.mark.slow
def test_ctrl_c_kills_the_program_and_its_helper_and_removes_its_folder(tmp_path, no_orphans):
    pids = tmp_path / "pids"

    def interrupt_once_started():
        _read_pids(pids)
        os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C: KeyboardInterrupt in the main thread

    # a shell's background job starts with SIGINT ignored (then Python installs no handler):
    # Ctrl-C's handler, as in a terminal, for this test
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        threading.Thread(target=interrupt_once_started, daemon=True).start()
        with pytest.raises(KeyboardInterrupt):
            run_offline_episode(tiny_env(frames=4, width=32, height=24), ExternalProcess(_spec(pids, timeout=300)),
                                seed=0)
    finally:
        signal.signal(signal.SIGINT, previous)
    program, helper, workdir = _read_pids(pids, seconds=0)
    no_orphans += [program, helper]
    assert _gone(program, helper)
    assert not workdir.exists()


@pytest.mark.slow
@pytest.mark.parametrize("fresh", [False, True], ids=["forked", "fresh"])
def test_the_harnesss_timeout_kills_the_program_and_its_helper_and_removes_its_folder(tmp_path, no_orphans, fresh):
    data = tmp_path / "euroc"
    export_euroc(tiny_sequence(frames=6, width=32, height=24), data)
    pids = tmp_path / "pids"
    spec = RunSpec(f"euroc:{data}", estimator="external", estimator_config={"spec": _spec(pids, timeout=300)})
    record = run_isolated(spec, timeout=45, fresh=fresh)
    program, helper, workdir = _read_pids(pids, seconds=0)
    no_orphans += [program, helper]
    assert record.status == "error" and record.reason.startswith("timeout: no result after 45 s")
    # before: the program, in a session of its own, outlived the run it was killed with,
    # and its folder stayed in the temp folder
    assert _gone(program, helper)
    assert not workdir.exists()


@pytest.mark.slow
def test_a_program_orphaned_by_a_killed_sweep_is_killed_when_the_next_sweep_starts(tmp_path, no_orphans):
    import subprocess

    from vio_gym.run.children import kill_groups_of_dead_runs
    from vio_gym.sweep.housekeeping import remove_stale_tempdirs

    data = tmp_path / "euroc"
    export_euroc(tiny_sequence(frames=6, width=32, height=24), data)
    pids = tmp_path / "pids"
    spec = RunSpec(f"euroc:{data}", estimator="external", estimator_config={"spec": _spec(pids, timeout=300)})
    temp = tmp_path / "temp"
    temp.mkdir()
    # a fresh-interpreter run (as on a remote Dask worker) dies with its parent at once,
    # before it can kill the program's group: its parent here stands for the sweep
    sweep = subprocess.Popen(
        [sys.executable, "-c", "import json, sys\nfrom vio_gym.sweep.isolation import run_isolated\n"
         "run_isolated(json.loads(sys.argv[1]), 600, fresh=True)", json.dumps(spec.to_dict())],
        env={**os.environ, "TMPDIR": str(temp)})
    program, helper, workdir = _read_pids(pids)
    no_orphans += [program, helper]
    sweep.kill()
    sweep.wait()
    time.sleep(1.0)
    assert process_alive(program) and process_alive(helper)  # orphaned
    assert kill_groups_of_dead_runs(temp) == 1  # what the next sweep does first
    assert _gone(program, helper)
    remove_stale_tempdirs(root=temp)
    assert not workdir.exists()
