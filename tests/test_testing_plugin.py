"""The pytest plugin: profiles (hypothesis's CI profile respected), fixtures, not auto-loaded."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

from vio_gym.testing.pytest_plugin import CI_PROFILE, PROFILE, choose_profile

ROOT = Path(__file__).resolve().parents[1]

USER_TEST = '''
import hypothesis
from hypothesis import given, strategies as st

pytest_plugins = ["vio_gym.testing.pytest_plugin"]


def test_profile_and_fixtures(vio_env_factory, vio_estimator_factory, vio_run_cache):
    s = hypothesis.settings.default
    print("PROFILE", s.deadline, s.derandomize, s.max_examples)
    env = vio_env_factory("synthetic/tunnel", [{"name": "FocalLengthError", "scale": 1.02}], duration=1.0)
    est = vio_estimator_factory("gt_replay")
    from vio_gym.run.episode import run_episode
    assert not run_episode(env, est, seed=0).failed
    assert len(vio_run_cache) >= 0
'''


def _run(tmp_path: Path, ci: bool) -> str:
    (tmp_path / "test_user.py").write_text(USER_TEST)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "VIO_GYM_HYPOTHESIS_PROFILE")}
    if ci:
        env["CI"] = "true"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "test_user.py"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:]
    return next(ln for ln in proc.stdout.splitlines() if ln.startswith("PROFILE"))


def test_profile_locally_and_under_ci(tmp_path):
    assert _run(tmp_path, ci=False) == "PROFILE None False 20"
    # hypothesis's ci profile (derandomised, its example count), still without a deadline
    assert _run(tmp_path, ci=True).startswith("PROFILE None True")


def test_profile_choice(monkeypatch):
    monkeypatch.delenv("VIO_GYM_HYPOTHESIS_PROFILE", raising=False)
    monkeypatch.delenv("CI", raising=False)
    assert choose_profile() == PROFILE
    monkeypatch.setenv("CI", "true")
    assert choose_profile() == CI_PROFILE
    assert choose_profile("mine") is None  # --hypothesis-profile wins
    monkeypatch.setenv("VIO_GYM_HYPOTHESIS_PROFILE", "other")
    assert choose_profile() == "other"


def test_the_plugin_is_not_loaded_automatically():
    """Loading it changes hypothesis's profile, so it is opt-in (pytest_plugins), not pytest11."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    eps = meta.get("project", {}).get("entry-points", {})
    assert "vio_gym.testing.pytest_plugin" not in str(eps.get("pytest11", {}))


@pytest.mark.parametrize("name", ["estimator_settings"])
def test_estimator_settings_keep_the_profile_in_force(name):
    import hypothesis

    from vio_gym.testing import estimator_settings

    s = estimator_settings(max_examples=3)
    assert s.deadline is None and s.max_examples == 3
    assert s.derandomize == hypothesis.settings.default.derandomize
    assert hypothesis.Phase.explain not in s.phases
