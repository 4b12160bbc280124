"""The native plug-in kit: the C++ header's contract, the Python base class, the build helper,
and ``examples/native_plugin`` (a C++ stereo VO fused with the gyroscope) built, installed
with pip into a fresh venv and run in a sweep through the kit.

The venv holds vio-gym from a wheel built from the tree and the example from
``pip install examples/native_plugin`` (offline: no build isolation, dependencies read from
the test venv; see ``tests/_venvs.py``). The example's bridge is compiled by the kit on the
first episode into a cache of the test's own, so the test builds it for real.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _venvs import ROOT, build_wheel, clean_env, make_venv, pip_install, session_dir
from vio_gym_adapters.native import NativeEstimator
from vio_gym_adapters.native.build import HEADER, build_bridge, content_key, missing_requirements

from vio_gym.errors import BuildError, EstimatorError
from vio_gym.estimator import Status

EXAMPLE = ROOT / "examples" / "native_plugin"


# -- the contract, without a compiler ---------------------------------------------------------
def test_the_headers_tracking_values_are_vio_gyms_statuses():
    enum = re.search(r"enum class Tracking : int \{([^}]*)\}", HEADER.read_text()).group(1)
    values = {name.strip(): int(v) for name, v in (item.split("=") for item in enum.split(","))}
    assert values == {s.name: int(s) for s in Status}


class _Mapped(NativeEstimator):
    system = "mapped"


@pytest.mark.parametrize("status", [Status.NOT_INITIALIZED, Status.LOST])
def test_a_state_that_is_not_ok_is_its_status(status):
    assert _Mapped().to_estimate({"status": int(status), "T_world_body": np.eye(4)}).status == status


@pytest.mark.parametrize("bad", [np.full((4, 4), np.nan), np.diag([2.0, 1.0, 1.0, 1.0]),
                                 np.diag([-1.0, 1.0, 1.0, 1.0]), np.eye(3)])
def test_an_ok_pose_that_is_not_a_finite_rigid_transform_is_lost(bad):
    assert _Mapped().to_estimate({"status": int(Status.OK), "T_world_body": bad}).status == Status.LOST


def test_an_ok_pose_is_passed_through():
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    est = _Mapped().to_estimate({"status": 0, "T_world_body": T})
    assert est.status == Status.OK and np.array_equal(est.T_W_B, T)


def test_an_adapter_without_write_config_or_bridge_says_so(tmp_path):
    with pytest.raises(NotImplementedError, match="write_config"):
        _Mapped().write_config(tmp_path, None, 0)
    with pytest.raises(BuildError, match="names no bridge_dir"):
        _Mapped.build()
    assert _Mapped.available() == (False, "_Mapped names no bridge_dir")
    with pytest.raises(EstimatorError, match="timeout"):
        _Mapped(timeout=0)


def test_build_bridge_refuses_an_unsafe_name_and_a_folder_without_cmake(tmp_path):
    with pytest.raises(BuildError, match="lowercase identifier"):
        build_bridge("../up", tmp_path, "_m")
    with pytest.raises(BuildError, match="no CMakeLists.txt"):
        build_bridge("mine", tmp_path, "_m")


def test_content_key_is_canonical_json():
    assert content_key({"a": 1, "b": [2]}) == content_key({"b": [2], "a": 1}) != content_key({"a": 2, "b": [2]})
    assert len(content_key({})) == 20


def test_openvins_library_key_is_the_one_before_the_kit():
    """The OpenVINS library's key is computed as before the move (a changed key rebuilds
    OpenVINS, ~15 CPU-minutes): the recipe's parameters, by value."""
    from vio_gym_adapters.openvins import build as ov

    params = {"source": "s", "compiler": "c", "args": list(ov.LIBRARY_CMAKE_ARGS),
              "packages": ov._package_versions(ov.DEBIAN_PACKAGES), "builder": ov.LIBRARY_BUILDER_VERSION}
    import hashlib

    old = hashlib.sha256(json.dumps(params, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:20]
    assert ov.library_key("s", "c") == old
    assert ov.LIBRARY_BUILDER_VERSION == 1


# -- the example, installed with pip ----------------------------------------------------------
def _need_tools() -> None:
    missing = missing_requirements(("libopencv-dev", "libeigen3-dev"))
    if missing:
        pytest.skip(f"the example's bridge needs {missing}")


@pytest.fixture(scope="module")
def plugin_venv(tmp_path_factory) -> Path:
    """A venv with vio-gym (wheel) and examples/native_plugin installed by pip; its bin folder."""
    _need_tools()
    wheel = build_wheel(session_dir(tmp_path_factory))
    where = tmp_path_factory.mktemp("native_plugin")
    python = make_venv(where / "venv")
    example = shutil.copytree(EXAMPLE, where / "native_plugin")  # a build writes build/ next to it
    pip_install(python, wheel)
    pip_install(python, example)
    assert not (EXAMPLE / "build").exists()
    return python.parent


SCENARIO = """\
name: native_plugin
sequences:
  - id: synthetic/tunnel
    options: {duration: 4.0}
estimators:
  - stereo_vo
seeds: [0]
failure_rule:
  lost_timeout: 1.0
timeout: 600
baseline: true
metric: penalised_rmse
levels: paper
protocols:
  oat:
    kind: oat
    parameters:
      f: {levels: [1.0, 1.05]}
"""


@pytest.mark.slow
def test_the_example_builds_installs_and_runs_a_sweep_through_the_kit(plugin_venv, tmp_path):
    env = clean_env(VIO_GYM_CACHE=str(tmp_path / "cache"))
    listed = subprocess.run([str(plugin_venv / "vio-gym"), "list", "estimators"], capture_output=True,
                            text=True, cwd=tmp_path, env=env, timeout=300)
    line = next(ln for ln in listed.stdout.splitlines() if ln.startswith("stereo_vo"))
    assert "plug-in vio-gym-stereo-vo" in line and "builds on the first episode" in line
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(SCENARIO)
    run = subprocess.run([str(plugin_venv / "vio-gym"), "sweep", str(scenario), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=tmp_path, env=env, timeout=1800)
    assert run.returncode == 0, run.stdout + run.stderr
    records = [json.loads(p.read_text()) for p in sorted((tmp_path / "out" / "runs").glob("*/record.json"))]
    assert len(records) == 3  # the baseline, f x1.0 and f x1.05
    for rec in records:
        assert rec["status"] == "ok" and rec["spec"]["estimator"] == "stereo_vo"
        m = rec["metrics"]
        assert m["frames"] == 81 and m["coverage"] > 0.9 and not m["failed"]
        assert m["ate_pct_path"] < 5.0  # it tracks: dead reckoning is far worse
    # the kit built the bridge into the cache it was given, content-keyed, manifest last
    manifests = list((tmp_path / "cache" / "native" / "stereo_vo").glob("bridge-*/manifest.json"))
    assert len(manifests) == 1
    built = json.loads(manifests[0].read_text())
    assert Path(built["bridge"]).is_file() and built["seconds"] > 0
    # a second use finds it and builds nothing
    again = subprocess.run([str(plugin_venv / "python"), "-c",
                            "from vio_gym_stereo_vo import StereoVO; print(StereoVO.build().seconds)"],
                           capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip() == "0.0"


@pytest.mark.slow
def test_the_example_passes_check_estimator(plugin_venv, tmp_path):
    env = clean_env(VIO_GYM_CACHE=str(tmp_path / "cache"))
    code = ("from vio_gym.estimators import load_estimator\n"
            "from vio_gym.testing import check_estimator\n"
            "from vio_gym.wrappers.testing import tiny_env\n"
            "rep = check_estimator(load_estimator('stereo_vo'), env=tiny_env(frames=20, width=320, height=240))\n"
            "print(rep.passed, rep.deterministic_checked, rep.failures)")
    r = subprocess.run([str(plugin_venv / "python"), "-c", code], capture_output=True, text=True, cwd=tmp_path,
                       env=env, timeout=1800)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "True True []"
