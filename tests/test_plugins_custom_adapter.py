"""Plug-ins: the example package, installed with pip into a fresh venv as a user would,
adds an estimator through the entry point; check_estimator holds adapters to the contract.

The venv holds vio-gym from a wheel built from the tree and the example from
``pip install examples/custom_adapter`` (offline: no build isolation, dependencies read
from the test venv; see ``tests/_venvs.py``).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _venvs import ROOT, build_wheel, clean_env, make_venv, pip_install, session_dir

from vio_gym.estimator import Estimate, Status
from vio_gym.estimators import load_estimator
from vio_gym.testing import EstimatorCheckError, check_estimator

EXAMPLE = ROOT / "examples" / "custom_adapter"


@pytest.fixture(scope="module")
def plugin_venv(tmp_path_factory) -> Path:
    """A venv with vio-gym (wheel) and the example installed by pip; its bin folder."""
    wheel = build_wheel(session_dir(tmp_path_factory))
    where = tmp_path_factory.mktemp("plugin")
    python = make_venv(where / "venv")
    example = shutil.copytree(EXAMPLE, where / "custom_adapter")  # a build writes build/ next to it
    pip_install(python, wheel)
    pip_install(python, example)
    assert not (EXAMPLE / "build").exists()
    return python.parent


def _py(bin_dir: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(bin_dir / "python"), "-c", code], capture_output=True, text=True, cwd=cwd,
                          env=clean_env(), timeout=300)


def _cli(bin_dir: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(bin_dir / "vio-gym"), *args], capture_output=True, text=True, cwd=cwd,
                          env=clean_env(), timeout=300)


@pytest.mark.slow
def test_example_is_discovered_through_the_entry_point(plugin_venv, tmp_path):
    r = _py(plugin_venv, "from vio_gym.estimators import estimator_names, estimator_status, load_estimator\n"
            "f = load_estimator('strapdown')\n"
            "print('strapdown' in estimator_names(), f.__module__, estimator_status()['strapdown'])", tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split(" ", 2) == ["True", "vio_gym_example_adapter", "(True, 'pure Python')\n"]


@pytest.mark.slow
def test_example_passes_check_estimator(plugin_venv, tmp_path):
    r = _py(plugin_venv, "from vio_gym.estimators import load_estimator\n"
            "from vio_gym.testing import check_estimator\n"
            "rep = check_estimator(load_estimator('strapdown'))\n"
            "print(rep.passed, rep.deterministic_checked, sorted(set(rep.statuses)))", tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"True True [{int(Status.OK)}]"


@pytest.mark.slow
def test_example_runs_an_episode_from_the_cli(plugin_venv, tmp_path):
    from vio_gym.data.export import export_euroc
    from vio_gym.wrappers.testing import tiny_sequence

    folder = export_euroc(tiny_sequence(frames=30), tmp_path / "tiny_euroc")
    listed = _cli(plugin_venv, tmp_path, "list", "estimators")
    assert listed.returncode == 0
    line = next(ln for ln in listed.stdout.splitlines() if ln.startswith("strapdown"))
    assert "plug-in vio-gym-example-adapter" in line and "available" in line
    run = _cli(plugin_venv, tmp_path, "run", "strapdown", f"euroc:{folder}")
    assert run.returncode == 0, run.stderr
    assert "estimator  strapdown (Strapdown)" in run.stdout
    assert "30 frames answered" in run.stdout


@pytest.mark.slow
def test_cli_names_an_unknown_estimator_in_one_line(plugin_venv, tmp_path):
    run = _cli(plugin_venv, tmp_path, "run", "strapdwn", "synthetic/straight", "--duration", "1")
    assert run.returncode == 2 and "unknown estimator 'strapdwn'" in run.stderr
    assert "did you mean 'strapdown'" in run.stderr and len(run.stderr.strip().splitlines()) == 1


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
    (Unseeded, "same seed, different"),  # its answer or, once that ends the run, its length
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
