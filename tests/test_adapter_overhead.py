"""The real systems' own time, clocked inside their workers (issue 30's adapter overhead).

Kit bridges (OpenVINS, SchurVINS) report ``system_cpu_seconds``/``system_wall_seconds``
(the kit header's clock around the system's ``feed_imu`` and ``feed_stereo``) and
``state_cpu_seconds`` with every state; ORB-SLAM3's worker answers ``("timing",)``. These
tests use the builds already in the user's cache (``vio-gym build openvins|schurvins``,
the ORB-SLAM3 vocabulary) and skip, saying which, where one is absent; they build nothing.
``bench/bench_adapter_overhead.py`` measures the overhead itself.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

#: the user's vio_gym cache, read before the autouse fixture points VIO_GYM_CACHE at a temp folder
USER_CACHE = (Path(os.environ["VIO_GYM_CACHE"]).expanduser() if os.environ.get("VIO_GYM_CACHE")
              else Path.home() / ".cache" / "vio_gym")


def _manifest(system: str, monkeypatch) -> None:
    """Point the adapter at the user's current build of ``system``, or skip."""
    current = USER_CACHE / system / "current.json"
    if not current.is_file():
        pytest.skip(f"{system} is not built in {USER_CACHE} (vio-gym build {system} --source ...)")
    import json

    bridge = Path(json.loads(current.read_text())["bridge"])
    monkeypatch.setenv(f"VIO_GYM_{system.upper()}", str(bridge.parent / "manifest.json"))


def _steps(system: str, n: int = 30):
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": 3.0, "standstill": 1.0})
    est = make_estimator(system)
    ok, why = est.available()
    if not ok:
        pytest.skip(f"{system}: {why}")
    obs, info = env.reset(seed=0)
    est.reset(info["calibration"], seed=0)
    states = []
    for _ in range(n):
        estimate = est.step(obs)
        states.append(dict(getattr(est, "_state", None) or {}))
        obs, *_ = env.step(estimate.to_action())
    return est, states


@pytest.mark.parametrize("system", ["openvins", "schurvins"])
def test_a_kit_bridge_reports_the_systems_own_time_within_its_step(system, monkeypatch):
    _manifest(system, monkeypatch)
    est, states = _steps(system)
    try:
        cpu = np.array([s["system_cpu_seconds"] for s in states])
        wall = np.array([s["system_wall_seconds"] for s in states])
        state = np.array([s["state_cpu_seconds"] for s in states])
        step = np.array([s["cpu_seconds"] for s in states])  # the worker handler's CPU in its steps
        assert np.all(np.diff(cpu) >= 0) and np.all(np.diff(wall) >= 0) and np.all(np.diff(state) >= 0)
        assert cpu[-1] > 0 and wall[-1] > 0 and state[-1] > 0
        # the system's calls and state() are inside the handler's step, which also copies the images
        assert cpu[-1] + state[-1] <= step[-1] + 1e-3
        assert cpu[-1] > 0.5 * step[-1]  # the system, not the adapter, is most of a step
    finally:
        est.close()


def test_orbslam3s_worker_reports_the_time_inside_track_stereo(monkeypatch):
    from vio_gym_adapters.orbslam3.vocabulary import ENV_VAR, default_vocabulary_path

    with monkeypatch.context() as m:
        m.setenv("VIO_GYM_CACHE", str(USER_CACHE))
        vocabulary = Path(default_vocabulary_path())
    if not vocabulary.is_file():
        pytest.skip(f"the ORB-SLAM3 vocabulary is not cached in {USER_CACHE} (vio-gym vocab build)")
    monkeypatch.setenv(ENV_VAR, str(vocabulary))
    est, _ = _steps("orbslam3", n=20)
    try:
        t = est._proc.request("timing")
        assert t["system_cpu_seconds"] > 0 and t["system_wall_seconds"] > 0
        assert t["system_cpu_seconds"] <= est._proc.cpu_seconds
    finally:
        est.close()
