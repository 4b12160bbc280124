"""Fault classes that follow the cause (issue 26), inside one run: a run too short to judge
is invalid input (``error``), never the estimator's ``failed``; what the harness's data
raises in the middle of an external system's recording pass is the harness's (``error``),
while the system's own faults stay its failures.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vio_gym_adapters.baselines import GroundTruthReplay
from vio_gym_adapters.external import ExternalProcess, run_offline_episode

from vio_gym.data import open_sequence
from vio_gym.data.export import export_euroc
from vio_gym.env import VioEnv
from vio_gym.errors import SequenceError
from vio_gym.estimator import Estimate, Status
from vio_gym.run import run_episode
from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.spec import RunSpec
from vio_gym.wrappers.testing import tiny_env, tiny_sequence


class WritesItsLog(GroundTruthReplay):
    """Tracks perfectly and appends 256 KiB a frame to a log file at ``path``."""

    def __init__(self, path: str = "", **kw) -> None:
        super().__init__(**kw)
        self.path = path

    def step(self, observation):
        with open(self.path, "ab") as fh:
            fh.write(b"\0" * 262144)
        return super().step(observation)


class FliesAway(GroundTruthReplay):
    """Tracks perfectly, then on its fifth frame reports a pose 2000 km away."""

    def step(self, observation):
        est = super().step(observation)
        self.frames = getattr(self, "frames", 0) + 1
        if self.frames == 5:
            T = np.eye(4)
            T[0, 3] = 2.0e6
            return Estimate(T, Status.OK)
        return est


@pytest.fixture
def small_disk(tmp_path):
    """A 512 KiB filesystem of this test's own (a tmpfs: needs the right to mount)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(disk)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small filesystem here")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


@pytest.fixture(scope="module")
def tiny_euroc(tmp_path_factory) -> str:
    folder = tmp_path_factory.mktemp("faults_runs") / "euroc"
    export_euroc(tiny_sequence(frames=8, width=32, height=24), folder)
    return f"euroc:{folder}"


def test_a_full_disk_inside_the_estimators_call_is_the_harnesss_error(small_disk, tiny_euroc):
    spec = RunSpec(tiny_euroc, estimator="test_faults_runs:WritesItsLog",
                   estimator_config={"path": str(small_disk / "estimator.log")})
    record = execute_run(spec)
    # before: "failed: estimator_error: step: OSError: [Errno 28] No space left on device"
    assert record.status == "error", record.reason
    assert record.reason.startswith("episode: disk full: OSError: [Errno 28] No space left on device"), record.reason


def test_a_run_of_one_frame_is_invalid_input_not_a_failure():
    record = execute_run(RunSpec("synthetic/tunnel", sequence_options={"duration": 1e-9}, estimator="gt_replay"))
    # before: "failed: estimator_error: reset: ... the ground truth has fewer than two poses"
    assert record.status == "error", record.reason
    assert record.reason.startswith("invalid input: duration: sequence synthetic/tunnel has 1 frame over 0 s "
                                    "and 1 ground-truth pose: too short to judge"), record.reason


def test_run_episode_refuses_an_episode_too_short_to_judge_and_plays_two_frames():
    env = VioEnv("synthetic/tunnel", sequence_options={"duration": 1e-9})
    with pytest.raises(SequenceError, match="too short to judge") as err:
        run_episode(env, GroundTruthReplay())
    assert err.value.field == "duration"
    result = run_episode(tiny_env(frames=2, width=32, height=24), GroundTruthReplay(), seed=0)
    assert not result.failed and result.metrics["frames"] == 2


def _corrupt_euroc(tmp_path: Path, bad_frame: int = 5) -> str:
    folder = tmp_path / "corrupt"
    export_euroc(tiny_sequence(frames=8, width=32, height=24), folder)
    images = sorted((folder / "mav0" / "cam0" / "data").iterdir())
    images[bad_frame].write_bytes(b"not a png")  # read when the episode reaches it
    return f"euroc:{folder}"


SILENT_SPEC = {"name": "silent", "command": [sys.executable, "-c", "pass"],
               "trajectory": {"path": "{output}/nothing.txt"}}


def test_a_corrupt_image_in_an_external_systems_recording_pass_is_the_harnesss(tmp_path):
    env = VioEnv(open_sequence(_corrupt_euroc(tmp_path)))
    est = ExternalProcess(SILENT_SPEC, workdir=tmp_path / "work")
    # before: a failed episode (estimator_error) with the data's message, blamed on the system
    with pytest.raises(SequenceError, match="cannot read image"):
        run_offline_episode(env, est, seed=0)
    assert est.workdir is None and list((tmp_path / "work").iterdir()) == []  # its folder went too


def test_in_a_sweep_run_it_is_an_error_and_the_systems_own_fault_a_failure(tmp_path):
    corrupt = execute_run(RunSpec(_corrupt_euroc(tmp_path), estimator="external",
                                  estimator_config={"spec": SILENT_SPEC}))
    assert corrupt.status == "error", corrupt.reason
    assert corrupt.reason.startswith("episode: ") and "cannot read image" in corrupt.reason
    clean = tmp_path / "clean"
    export_euroc(tiny_sequence(frames=8, width=32, height=24), clean)
    silent = execute_run(RunSpec(f"euroc:{clean}", estimator="external", estimator_config={"spec": SILENT_SPEC}))
    assert silent.status == "failed" and "wrote no trajectory" in silent.reason, silent.reason


def test_a_pose_beyond_the_environments_bound_is_the_estimators_failure_not_an_error(tiny_euroc):
    result = run_episode(tiny_env(frames=8, width=32, height=24), FliesAway(), seed=0)
    # before: the environment's ActionError escaped run_episode, so a sweep recorded an
    # error (the harness's) and reran the diverged estimator on every resume
    assert result.failed and result.failure.reason == "estimator_error"
    assert result.failure.frame_index == 4 and "is beyond 1e+06 m" in result.failure.detail
    record = execute_run(RunSpec(tiny_euroc, estimator="test_faults_runs:FliesAway"))
    assert record.status == "failed" and "is beyond 1e+06 m" in record.reason, record.reason
