"""Issue 27, must show: the four runs of the issue on 20 s of tunnel under occlusion are
not `ok` with full coverage, and a partial final map is never shown without its span.
Real estimators: slow; OpenVINS and ORB-SLAM3 skip where they are not built."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vio_gym.estimators import estimator_status, make_estimator
from vio_gym.run import run_episode

pytestmark = pytest.mark.slow

#: the user's vio_gym cache, read before the autouse fixture points VIO_GYM_CACHE at a temp
#: folder: OpenVINS is built there once per machine (``vio-gym build openvins``), as
#: tests/test_openvins.py uses it
USER_CACHE = (Path(os.environ["VIO_GYM_CACHE"]).expanduser() if os.environ.get("VIO_GYM_CACHE")
              else Path.home() / ".cache" / "vio_gym")

RUNS = [
    ("msckf", "textured", "90 %", 5),
    ("openvins", "black", "60 %", 5),
    ("orbslam3", "textured", "90 %", 20),
    ("orbslam3", "rendered", "90 %", 20),
]


def run(name: str, style: str, rate: str, dynamics: int, monkeypatch: pytest.MonkeyPatch):
    from vio_gym.env.factory import make_env
    from vio_gym.wrappers import perturb

    if name == "orbslam3":
        pytest.importorskip("pyorbslam3")
    if name == "openvins" and not os.environ.get("VIO_GYM_OPENVINS"):
        manifests = sorted((USER_CACHE / "openvins").glob("bridge-*/manifest.json"))
        if manifests:  # the machine's build, named to the adapter as tests/test_openvins.py does
            monkeypatch.setenv("VIO_GYM_OPENVINS", str(manifests[-1]))
    ok, why = estimator_status().get(name, (False, "unknown"))
    if not ok:
        pytest.skip(f"{name}: {why}")
    env = perturb(make_env("synthetic/tunnel", duration=20.0),
                  [{"name": "Occlusion", "rate": rate, "dynamics": dynamics, "style": style}])
    try:
        return run_episode(env, make_estimator(name), seed=0)
    finally:
        env.close()


@pytest.mark.parametrize("name,style,rate,dynamics", RUNS)
def test_the_issue_runs_are_not_ok_with_full_coverage(name, style, rate, dynamics, monkeypatch):
    res = run(name, style, rate, dynamics, monkeypatch)
    m = res.metrics
    assert not (not m["failed"] and m["coverage"] == 1.0), (m["failure_reason"], m["coverage"])
    if m["diverged"]:  # a divergence ends the track: failed, coverage below 1
        assert m["failed"] and m["coverage"] < 1.0
    # a partial final ATE has its span beside it (metrics and notes)
    if m["final_partial"]:
        assert m["final_poses"] >= 1 and m["final_span_coverage"] < 0.9
        assert m["final_penalised_rmse"] >= m["final_ate_rmse"]
        assert any(n.startswith(f"final ATE {m['final_ate_rmse']:.4g} m covers") for n in res.notes)


def test_msckf_textured_90_d5_diverges_and_its_track_ends_there(monkeypatch):
    m = run("msckf", "textured", "90 %", 5, monkeypatch).metrics
    assert m["failed"] and m["failure_reason"] == "silent_divergence" and m["diverged"]
    assert m["coverage"] == pytest.approx(m["silent_divergence_time"] / 20.0, abs=0.1)
    assert m["coverage"] < 0.5
