"""The examples run as written, on tiny settings (2 s sequences, the scripted estimator)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from search_helpers import BOUNDS, SCRIPTED, SEQUENCE

from vio_gym.sweep import ResultStore

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _pytest_example(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    full = {**os.environ, "VIO_GYM_EXAMPLE_ESTIMATOR": SCRIPTED, "VIO_GYM_EXAMPLE_CONFIG": json.dumps(BOUNDS),
            "VIO_GYM_EXAMPLE_SEQUENCE": json.dumps(SEQUENCE), "VIO_GYM_EXAMPLE_EXAMPLES": "25",
            "CI": "true", **env}  # CI: hypothesis's derandomised profile, the same search every time
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLES / "test_my_estimator.py")],
        cwd=tmp_path, env=full, capture_output=True, text=True, timeout=600,
    )


def test_the_users_hypothesis_test_fails_on_the_scripted_estimator_with_a_boundary_example(tmp_path):
    proc = _pytest_example(tmp_path, VIO_GYM_EXAMPLE_MAX_ANGLE="0.8", VIO_GYM_EXAMPLE_MAX_BIAS="0.2")
    assert proc.returncode == 1, proc.stdout[-3000:]
    out = proc.stdout
    assert "1 failed, 1 passed" in out
    assert "TrackingError" in out and "reproduce with:" in out
    line = next(ln for ln in out.splitlines() if "perturbations = [" in ln)
    (entry,) = json.loads(line.split("perturbations = ", 1)[1])
    assert entry["name"] == "ExtrinsicRotationError" and 0.7 <= abs(entry["angle"]) <= 0.71 + 1e-9


def test_the_users_hypothesis_test_passes_inside_the_bounds(tmp_path):
    proc = _pytest_example(tmp_path, VIO_GYM_EXAMPLE_MAX_ANGLE="0.6", VIO_GYM_EXAMPLE_MAX_BIAS="0.2")
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "2 passed" in proc.stdout


def test_find_cliff_example(tmp_path, capsys):
    cliff = _load("find_cliff")
    assert cliff.main(["--estimator", SCRIPTED, "--config", json.dumps(BOUNDS), "--axis",
                       "ExtrinsicRotationError.angle", "--limit", "2", "--duration", "2", "--tol", "0.02",
                       "--out", str(tmp_path / "cliff")]) == 0
    out = capsys.readouterr().out
    assert "threshold 0.7" in out or "threshold 0.69" in out
    with ResultStore(tmp_path / "cliff") as store:
        assert {r["protocol"] for r in store.rows()} == {"cliff"}


def test_worst_case_example(tmp_path, capsys):
    worst = _load("worst_case")
    assert worst.main(["--estimator", "gt_replay", "--duration", "2", "--budget", "9",
                       "--out", str(tmp_path / "worst"), "--json", str(tmp_path / "w.json")]) == 0
    out = capsys.readouterr().out
    assert "single axis R_IC = -1" in out and "worst combination" in out
    doc = json.loads((tmp_path / "w.json").read_text())
    assert doc["executed"] <= 9 and len(doc["trials"]) >= doc["executed"]
    with ResultStore(tmp_path / "worst") as store:
        assert len(store.rows()) == doc["executed"]


@pytest.mark.slow
def test_the_users_hypothesis_test_runs_on_the_default_estimator(tmp_path):
    """The example exactly as a user runs it (msckf, 10 s tunnel), with few examples."""
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(EXAMPLES / "test_my_estimator.py")],
        cwd=tmp_path, env={**os.environ, "VIO_GYM_EXAMPLE_EXAMPLES": "3"}, capture_output=True, text=True,
        timeout=3600,
    )
    assert proc.returncode in (0, 1), proc.stdout[-3000:]
    assert "passed" in proc.stdout or "failed" in proc.stdout
