"""Plug-ins: the example package adds an estimator through the entry point; check_estimator."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vio_gym.estimator import Estimate, Status
from vio_gym.estimators import estimator_names, estimator_status, load_estimator
from vio_gym.testing import EstimatorCheckError, check_estimator

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "custom_adapter"


@pytest.fixture
def example_installed(monkeypatch):
    """The example on sys.path: importlib.metadata reads the dist-info it ships, as after pip install."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    yield EXAMPLE
    sys.modules.pop("vio_gym_example_adapter", None)


def test_example_is_discovered_through_the_entry_point(example_installed):
    assert "strapdown" in estimator_names()
    factory = load_estimator("strapdown")
    assert factory.__module__ == "vio_gym_example_adapter"
    assert estimator_status()["strapdown"] == (True, "pure Python")


def test_example_passes_check_estimator(example_installed):
    report = check_estimator(load_estimator("strapdown"))
    assert report.passed and report.deterministic_checked
    assert set(report.statuses) == {int(Status.OK)}


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(EXAMPLE), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "vio_gym.cli", *args], env=env, capture_output=True,
                          text=True, timeout=300)


def test_example_runs_an_episode_from_the_cli(tmp_path):
    from vio_gym.data.export import export_euroc
    from vio_gym.wrappers.testing import tiny_sequence

    folder = export_euroc(tiny_sequence(frames=30), tmp_path / "tiny_euroc")
    listed = _cli("list", "estimators")
    assert listed.returncode == 0
    line = next(ln for ln in listed.stdout.splitlines() if ln.startswith("strapdown"))
    assert "plug-in vio-gym-example-adapter" in line and "available" in line
    run = _cli("run", "strapdown", f"euroc:{folder}")
    assert run.returncode == 0, run.stderr
    assert "estimator  strapdown (Strapdown)" in run.stdout
    assert "30 frames answered" in run.stdout


def test_cli_names_an_unknown_estimator_in_one_line():
    run = _cli("run", "strapdwn", "synthetic/straight", "--duration", "1")
    assert run.returncode == 2 and "unknown estimator 'strapdwn'" in run.stderr


@pytest.mark.parametrize("name", ["gt_replay", "dead_reckoning"])
def test_shipped_baselines_pass_check_estimator(name):
    assert check_estimator(load_estimator(name), frames=10).passed


# -- estimators that break the contract: check_estimator must say so ----------------------------
class _Base:
    def reset(self, calibration, seed=None):
        self.rng = np.random.default_rng(seed)

    def step(self, obs):
        return Estimate(np.eye(4), Status.OK)

    def close(self):
        pass


class Mutates(_Base):
    def step(self, obs):
        obs["cam0"][0, 0] ^= 1
        return super().step(obs)


class NeedsImu(_Base):
    def step(self, obs):
        obs["imu"][-1]  # IndexError on an empty chunk
        return super().step(obs)


class ClosesOnce(_Base):
    def reset(self, calibration, seed=None):
        self.open = True

    def close(self):
        if not self.open:
            raise RuntimeError("already closed")
        self.open = False


class Unseeded(_Base):
    def step(self, obs):
        T = np.eye(4)
        T[:3, 3] = np.random.default_rng().normal(size=3)
        return Estimate(T, Status.OK)


class BadStatus(_Base):
    def step(self, obs):
        return {"pose": np.r_[np.zeros(3), 0, 0, 0, 1.0], "status": 7}


class NanPose(_Base):
    def step(self, obs):
        return {"pose": np.r_[np.nan, 0, 0, 0, 0, 0, 1.0], "status": 0}


@pytest.mark.parametrize("cls, message", [
    (Mutates, "mutated the observation (cam0)"),
    (NeedsImu, "empty IMU chunk"),
    (ClosesOnce, "close() is not idempotent"),
    (Unseeded, "same seed, different answer"),
    (BadStatus, "invalid estimate"),
    (NanPose, "invalid estimate"),
])
def test_check_estimator_catches_contract_breaches(cls, message):
    with pytest.raises(EstimatorCheckError) as err:
        check_estimator(cls, frames=6)
    assert message in str(err.value)


def test_declared_nondeterminism_is_not_checked():
    Unseeded.deterministic = False
    try:
        report = check_estimator(Unseeded, frames=6)
    finally:
        del Unseeded.deterministic
    assert report.passed and not report.deterministic_checked
