"""Fault classes that follow the cause (issue 26): a run lost with its fork server, and a
SIGBUS from a memory-mapped frame-cache file, are the harness's (``error``, rerun on
resume), while a SIGBUS the estimator raises in its own code stays its crash (``failed``).

The estimators live here and reach the run processes as ``test_faults_isolation:Name``
(this folder on PYTHONPATH).
"""

from __future__ import annotations

import os
import resource
import signal
import threading
import time
from pathlib import Path

import pytest
from vio_gym_adapters.baselines import GroundTruthReplay

from vio_gym.estimator import Estimate
from vio_gym.sweep.housekeeping import process_alive
from vio_gym.sweep.isolation import faulting_frame, run_isolated, server_pid
from vio_gym.sweep.spec import RunSpec

HERE = Path(__file__).resolve().parent


class _Quiet:
    def reset(self, calibration, seed=None) -> None:
        self.frames = 0

    def close(self) -> None:
        pass


class MarkThenHang(_Quiet):
    """Writes its pid to ``marker`` on its first frame, then never answers."""

    def __init__(self, marker: str = "") -> None:
        self.marker = marker

    def step(self, observation) -> Estimate:
        Path(self.marker).write_text(str(os.getpid()))
        time.sleep(3600)
        return Estimate.not_initialized()


class TruncatesCache(_Quiet):
    """On its second frame, truncates every frame-cache file under ``$VIO_GYM_CACHE`` to
    nothing while the environment still maps them: the environment's next read of the
    cache faults (SIGBUS), as a sparse cache file does when its disk is full."""

    def step(self, observation) -> Estimate:
        self.frames += 1
        if self.frames == 2:
            for path in Path(os.environ["VIO_GYM_CACHE"]).rglob("*.bin"):
                os.truncate(path, 0)
        return Estimate.not_initialized()


class RaisesSigbus(_Quiet):
    """Raises SIGBUS in its own code on its second frame."""

    def step(self, observation) -> Estimate:
        self.frames += 1
        if self.frames == 2:
            signal.raise_signal(signal.SIGBUS)
        return Estimate.not_initialized()


class FillsTheDiskAtClose(GroundTruthReplay):
    """Tracks perfectly; on close it lowers this process's file size limit to 1 KiB, so
    the harness's write of the record fails (EFBIG) as on a full disk."""

    def close(self) -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (1024, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
        super().close()


@pytest.fixture
def tests_on_path(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


@pytest.fixture
def own_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))  # a cache this test may break


def _spec(estimator: str, config: dict | None = None) -> RunSpec:
    return RunSpec("synthetic/tunnel", sequence_options={"duration": 1.0}, estimator=estimator,
                   estimator_config=config or {})


def _wait_for(path: Path, seconds: float = 120.0) -> str:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if path.exists() and path.read_text():
            return path.read_text()
        time.sleep(0.05)
    raise AssertionError(f"{path} never written")


@pytest.mark.slow
def test_a_run_lost_with_its_fork_server_is_an_error_and_the_next_run_gets_a_new_server(tmp_path, tests_on_path):
    marker = tmp_path / "run.pid"
    out: dict = {}
    spec = _spec("test_faults_isolation:MarkThenHang", {"marker": str(marker)})
    runner = threading.Thread(target=lambda: out.setdefault("record", run_isolated(spec, 300, fresh=False)))
    runner.start()
    run_pid = int(_wait_for(marker))
    server = server_pid()
    assert server is not None and process_alive(server)
    os.kill(server, signal.SIGKILL)
    runner.join(120)
    assert not runner.is_alive()
    record = out["record"]
    # before: "failed: crashed: exit code 255 without a result", blamed on the estimator
    assert record.status == "error", record.reason
    assert record.reason.startswith(f"harness: the fork server (pid {server}) died during the run")
    deadline = time.monotonic() + 30
    while process_alive(run_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not process_alive(run_pid)  # the run went with its server

    again = run_isolated(_spec("gt_replay"), 300, fresh=False)  # the sweep goes on
    assert again.status == "ok", again.reason
    assert server_pid() not in (None, server)


@pytest.mark.slow
@pytest.mark.parametrize("fresh", [False, True], ids=["forked", "fresh"])
def test_sigbus_on_a_mapped_cache_file_is_the_harnesss_error(tmp_path, tests_on_path, own_cache, fresh):
    record = run_isolated(_spec("test_faults_isolation:TruncatesCache"), 300, fresh=fresh)
    # before: "failed: crashed: killed by SIGBUS", blamed on the estimator
    assert record.status == "error", record.reason
    assert record.reason.startswith("harness: killed by SIGBUS in the harness's data code (frame_cache.py:")
    assert "memory-mapped file (the frame cache)" in record.reason


@pytest.mark.slow
def test_a_sigbus_the_estimator_raises_in_its_own_code_stays_its_crash(tmp_path, tests_on_path):
    record = run_isolated(_spec("test_faults_isolation:RaisesSigbus"), 300, fresh=False)
    assert record.status == "failed", record.reason
    assert record.reason.startswith("crashed: killed by SIGBUS (at test_faults_isolation.py:")
    assert "in step)" in record.reason


def test_the_faulting_frame_is_the_current_threads_innermost_one():
    dump = ("Fatal Python error: Bus error\n\nThread 0x00007f01 (most recent call first):\n"
            '  File "/x/threading.py", line 320 in wait\n\n'
            "Current thread 0x00007f02 (most recent call first):\n"
            '  File "/x/vio_gym/data/frame_cache.py", line 348 in put\n'
            '  File "/x/vio_gym/env/vio_env.py", line 398 in _observation\n\nExtension modules: numpy\n')
    assert faulting_frame(dump) == ("/x/vio_gym/data/frame_cache.py", 348, "put")
    assert faulting_frame("Segmentation fault\n") is None


@pytest.mark.slow
@pytest.mark.parametrize("fresh", [False, True], ids=["forked", "fresh"])
def test_a_record_the_harness_cannot_write_is_its_error(tests_on_path, fresh):
    record = run_isolated(_spec("test_faults_isolation:FillsTheDiskAtClose"), 300, fresh=fresh)
    # before: "failed: crashed: exit code 1 without a result", blamed on the estimator
    assert record.status == "error", record.reason
    assert record.reason == "harness: writing the record: OSError: [Errno 27] File too large", record.reason


@pytest.fixture
def full_disk(tmp_path):
    """A 24 MiB filesystem of this test's own (a tmpfs: needs the right to mount), more than
    FULL_DISK free until it is filled."""
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small filesystem here")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def _fill(disk: Path) -> None:
    with open(disk / "filler", "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
                fh.flush()
        except OSError:
            pass


def test_a_sigbus_outside_the_data_code_is_the_disks_only_while_the_cache_disk_is_full(full_disk, monkeypatch):
    from vio_gym.sweep.isolation import sigbus_cause

    monkeypatch.setenv("VIO_GYM_CACHE", str(full_disk / "cache"))
    dump = ("Fatal Python error: Bus error\n\nCurrent thread 0x00007f02 (most recent call first):\n"
            '  File "/somewhere/my_estimator.py", line 12 in step\n')
    assert sigbus_cause(dump) is None  # room on the disk: the estimator's own crash
    _fill(full_disk)
    cause = sigbus_cause(dump)
    assert cause is not None and "had 0 B free: taken as a mapped cache file that could not be written, not proven" \
        in cause and "faulting code my_estimator.py:12 in step" in cause


@pytest.mark.slow
def test_a_run_whose_frame_cache_disk_fills_up_is_never_the_estimators_failure(full_disk, monkeypatch):
    # the case: a cold cache on a disk too small for it (the sparse files are
    # created, the pages cannot be): "failed: crashed: killed by SIGBUS" before
    monkeypatch.setenv("VIO_GYM_CACHE", str(full_disk / "cache"))
    record = run_isolated(_spec("gt_replay"), 300, fresh=False)
    assert record.status != "failed", record.reason
    if record.status == "error":
        assert record.reason.startswith("harness: killed by SIGBUS"), record.reason
