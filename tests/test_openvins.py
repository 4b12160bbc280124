"""OpenVINS built from source and stepped live through VioEnv: build, bridge, adapter, isolation.

The library and bridge are built once per machine by ``vio-gym build openvins`` from
``../shared/third_party/open_vins-6948812.tar.gz`` into the user's vio_gym cache (CI builds
it before the tests; a session fixture builds it if it is missing), so every test here
shares one build. Without the tarball, or without the Debian packages it needs, these
tests skip and say why. The accuracy numbers on the 60 s tunnel are slow-marked; the
default loop runs OpenVINS for real on a few seconds of tunnel.
"""

from __future__ import annotations

import os
import shutil
import signal
import tarfile
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from vio_gym_adapters.openvins.build import (
    OpenVinsBuild,
    OpenVinsSource,
    build_openvins,
    missing_requirements,
)
from vio_gym_adapters.openvins.config import VIO_GYM_DEFAULTS, episode_settings, read_opencv_yaml

from vio_gym.cli import main
from vio_gym.errors import BuildError, EstimatorError
from vio_gym.estimator import Status
from vio_gym.geometry import T_from_jpl
from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.spec import RunSpec

TARBALL = Path(__file__).resolve().parents[1] / ".." / "shared" / "third_party" / "open_vins-6948812.tar.gz"
#: the user's vio_gym cache, read before the autouse fixture points VIO_GYM_CACHE at a temp folder
USER_CACHE = (Path(os.environ["VIO_GYM_CACHE"]).expanduser() if os.environ.get("VIO_GYM_CACHE")
              else Path.home() / ".cache" / "vio_gym")
TUNNEL_5S = {"duration": 5.0}


def _need_tarball() -> Path:
    if not TARBALL.is_file():
        pytest.skip(f"{TARBALL.name} is absent from ../shared/third_party: the OpenVINS tests need its source")
    return TARBALL.resolve()


@pytest.fixture(scope="session")
def openvins_build() -> OpenVinsBuild:
    """``vio-gym build openvins --source <tarball>`` into the user's cache (instant once built)."""
    tarball = _need_tarball()
    missing = missing_requirements()
    if missing:
        pytest.skip(f"OpenVINS cannot be built here: apt-get install -y {' '.join(missing)}")
    old = os.environ.get("VIO_GYM_CACHE")
    os.environ["VIO_GYM_CACHE"] = str(USER_CACHE)
    try:
        assert main(["build", "openvins", "--source", str(tarball)]) == 0
        return build_openvins(tarball)
    finally:
        if old is None:
            os.environ.pop("VIO_GYM_CACHE", None)
        else:
            os.environ["VIO_GYM_CACHE"] = old


@pytest.fixture
def openvins(openvins_build, monkeypatch) -> OpenVinsBuild:
    """The shared build, named to the adapter (and its sweep workers) through ``$VIO_GYM_OPENVINS``."""
    manifest = Path(openvins_build.bridge).parent / "manifest.json"
    monkeypatch.setenv("VIO_GYM_OPENVINS", str(manifest))
    return openvins_build


def _bridge(build: OpenVinsBuild):
    from vio_gym_adapters.openvins.worker import load_bridge

    return load_bridge(build.bridge)


# -- the build command ---------------------------------------------------------------------
def test_build_command_second_call_finds_the_cache_and_builds_nothing(openvins_build, capsys, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE", str(USER_CACHE))
    logs = [Path(openvins_build.library).parents[1] / "build.log", Path(openvins_build.bridge).parent / "build.log"]
    sizes = [p.stat().st_size for p in logs]
    assert main(["build", "openvins", "--source", str(TARBALL.resolve())]) == 0
    out = capsys.readouterr().out
    assert "openvins: cached: bridge" in out and openvins_build.bridge in out
    assert [p.stat().st_size for p in logs] == sizes  # neither CMake nor make ran again
    assert build_openvins(TARBALL.resolve()).seconds == 0.0
    # the -g3 of OpenVINS's own flags is dropped: a lean library (294 MB with it)
    assert Path(openvins_build.library).stat().st_size < 50e6


def _status_without(package: str, dest: Path) -> Path:
    """A dpkg database like this machine's, but with ``package`` not installed."""
    src = Path(os.environ.get("DPKG_ADMINDIR", "/var/lib/dpkg"))
    dest.mkdir()
    stanzas = (src / "status").read_text().split("\n\n")
    kept = [s for s in stanzas if not s.startswith(f"Package: {package}\n")]
    assert len(kept) == len(stanzas) - 1, f"{package} is not in this machine's dpkg database"
    (dest / "status").write_text("\n\n".join(kept))
    for sub in ("info", "updates", "triggers"):
        (dest / sub).mkdir()
    return dest


def test_a_missing_debian_package_names_the_apt_get_install_to_run(tmp_path, capsys, monkeypatch):
    if shutil.which("dpkg-query") is None or not Path("/var/lib/dpkg/status").is_file():
        pytest.skip("no dpkg on this machine")
    if missing_requirements():
        pytest.skip(f"this machine lacks {missing_requirements()} already")
    monkeypatch.setenv("DPKG_ADMINDIR", str(_status_without("libceres-dev", tmp_path / "dpkg")))
    source = tmp_path / "ov" / "ov_msckf"
    source.mkdir(parents=True)
    (source / "CMakeLists.txt").write_text("project(ov_msckf)\n")
    assert main(["build", "openvins", "--source", str(source.parent)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["vio-gym: error: packages: missing Debian packages libceres-dev; "
                   "run: apt-get install -y libceres-dev"]
    assert not (Path(os.environ["VIO_GYM_CACHE"]) / "openvins").exists()  # nothing was started


def test_a_failing_cmake_step_is_one_line_naming_the_full_log(tmp_path):
    from vio_gym_adapters.openvins.build import _run_logged

    if shutil.which("cmake") is None:
        pytest.skip("no cmake on this machine")
    (tmp_path / "src").mkdir()  # no CMakeLists.txt: CMake refuses
    log = tmp_path / "build.log"
    lines = []
    with pytest.raises(BuildError) as exc:
        _run_logged(["cmake", "-S", str(tmp_path / "src"), "-B", str(tmp_path / "b")], log,
                    what="openvins: configure", progress=lines.append)
    message = str(exc.value)
    assert message.startswith(f"{log}: openvins: configure failed") and "\n" not in message
    assert "CMakeLists.txt" in log.read_text()  # the whole output is kept on disk


def test_a_folder_that_is_not_openvins_is_refused_naming_it(tmp_path):
    with pytest.raises(BuildError, match="not an OpenVINS source: no ov_msckf/CMakeLists.txt") as exc:
        OpenVinsSource(tmp_path)
    assert str(tmp_path) in str(exc.value)


def test_a_tarball_and_its_unpacked_tree_have_one_content_hash(tmp_path):
    tarball = _need_tarball()
    with tarfile.open(tarball) as tar:
        # extraction filters came with Python 3.11.4 (Debian 12's 3.11.2 has none)
        tar.extractall(tmp_path, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    tree = next(p.parent.parent for p in tmp_path.rglob("ov_msckf/CMakeLists.txt"))
    (tree / "ov_msckf" / "build").mkdir()  # a build folder inside a checkout is not source
    (tree / "ov_msckf" / "build" / "junk.o").write_bytes(b"\0")
    assert OpenVinsSource(tree).content_hash() == OpenVinsSource(tarball).content_hash()
    (tree / "ov_core" / "src" / "utils" / "print.h").write_text("// edited\n")
    assert OpenVinsSource(tree).content_hash() != OpenVinsSource(tarball).content_hash()


# -- conventions ---------------------------------------------------------------------------
def test_jpl_q_GtoI_from_openvins_reads_as_the_body_to_world_rotation(openvins):
    bridge = _bridge(openvins)
    R_W_B = Rotation.from_euler("zyx", [40.0, -15.0, 25.0], degrees=True).as_matrix()
    R_GtoI = R_W_B.T  # OpenVINS's orientation: the rotation from its global frame to the IMU
    q_GtoI = np.asarray(bridge.rot_2_quat(R_GtoI))  # OpenVINS's own conversion
    np.testing.assert_allclose(bridge.quat_2_rot(q_GtoI), R_GtoI, atol=1e-12)
    T = T_from_jpl(q_GtoI, np.array([1.0, -2.0, 0.5]))
    np.testing.assert_allclose(T[:3, :3], R_W_B, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [1.0, -2.0, 0.5])
    # the conjugate reading would be the wrong rotation
    assert np.degrees(Rotation.from_matrix(T[:3, :3].T @ R_W_B.T).magnitude()) > 10


def test_episode_settings_start_from_openvins_euroc_config_with_online_calibration_off(openvins, tmp_path):
    euroc = read_opencv_yaml(openvins.euroc_config)
    assert euroc["calib_cam_intrinsics"] is True and euroc["init_dyn_min_rec_cond"] == 1e-12
    settings = episode_settings(euroc, {"max_slam": 30}, tmp_path)
    for key in ("calib_cam_extrinsics", "calib_cam_intrinsics", "calib_cam_timeoffset"):
        assert settings[key] is False
    assert settings["max_slam"] == 30 and settings["fast_threshold"] == euroc["fast_threshold"]
    assert {k: settings[k] for k in VIO_GYM_DEFAULTS} == VIO_GYM_DEFAULTS
    assert all(str(settings[k]).startswith(str(tmp_path)) for k in ("filepath_est", "record_timing_filepath"))
    with pytest.raises(EstimatorError, match="options.relative_config_imu"):
        episode_settings(euroc, {"relative_config_imu": "x.yaml"}, tmp_path)


# -- the estimator ---------------------------------------------------------------------------
def test_list_estimators_shows_openvins_and_the_command_that_builds_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "empty_cache"))
    monkeypatch.delenv("VIO_GYM_OPENVINS", raising=False)
    assert main(["list", "estimators"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("openvins "))
    assert "unavailable" in line and "vio-gym build openvins --source DIR_OR_TARBALL" in line


def test_openvins_steps_live_on_the_tunnel_not_initialized_then_ok(openvins, tmp_path):
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode

    env = VioEnv("synthetic/tunnel", sequence_options=TUNNEL_5S)
    est = make_estimator("openvins", workdir=str(tmp_path), keep_workdir=True)
    res = run_episode(env, est, seed=0)
    statuses = [int(s) for s in res.record.status]
    first_ok = statuses.index(int(Status.OK))
    assert 0 < first_ok and set(statuses[:first_ok]) == {int(Status.NOT_INITIALIZED)}
    assert set(statuses[first_ok:]) == {int(Status.OK)}  # it tracks to the end once initialised
    assert res.final is None and not res.failed
    assert res.metrics["ate_rmse"] < 0.05
    diag = est.diagnostics()
    assert diag["num_clones"] == 11 and diag["num_msckf"] + diag["num_slam"] > 0
    assert 0 < diag["position_std"] < 1.0
    # the settings it ran with, as OpenVINS read them, are kept in its work folder
    written = read_opencv_yaml(est.workdir / "estimator_config.yaml")
    assert written["calib_cam_intrinsics"] is False and written["init_dyn_use"] is True
    est.close()
    assert not (tmp_path / "nothing").exists()


def test_two_runs_on_the_same_data_give_the_same_trajectory(openvins):
    spec = RunSpec(sequence="synthetic/tunnel", sequence_options=TUNNEL_5S, estimator="openvins", seed=0)
    a, b = execute_run(spec), execute_run(spec)
    assert a.status == b.status == "ok", (a.reason, b.reason)
    np.testing.assert_array_equal(a.trajectory.T, b.trajectory.T)


def test_online_calibration_moves_the_believed_focal_length_back(openvins):
    """Focal x 1.05 believed: with online calibration on, OpenVINS's own estimate of fx moves back toward the truth."""
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode
    from vio_gym.wrappers import perturb

    env = perturb(VioEnv("synthetic/tunnel", sequence_options=TUNNEL_5S),
                  [{"name": "FocalLengthError", "scale": 1.05}])
    true_fx = env.unwrapped.sequence.calibration.cameras[0].intrinsics[0]
    est = make_estimator("openvins", online_calibration=True)
    run_episode(env, est, seed=0)
    fx = est.camera_intrinsics[0][0]
    assert abs(fx - true_fx) < abs(1.05 * true_fx - true_fx)
    assert est.settings["calib_cam_intrinsics"] is True


# -- isolation --------------------------------------------------------------------------------
def test_a_scenario_with_openvins_runs_and_a_config_that_makes_it_exit_fails_only_its_run(openvins, tmp_path):
    from vio_gym.sweep import ResultStore, load_scenario, run_sweep

    scenario = tmp_path / "openvins.yaml"
    scenario.write_text(
        "name: openvins_small\n"
        "sequences: [{id: synthetic/tunnel, options: {duration: 4.0}}]\n"
        "estimators:\n"
        "  - {name: openvins, label: broken, config: {options: {integration: euler}}}\n"
        "  - openvins\n"
        "  - msckf\n"
        "seeds: [0]\n"
        "timeout: 300\n"
        "baseline: true\n"
        "protocols:\n"
        "  oat: {kind: oat, parameters: {f: {perturbation: {name: FocalLengthError, scale: $level},\n"
        "                                    levels: [1.05], nominal: 1.0}}}\n")
    summary = run_sweep(load_scenario(scenario), tmp_path / "out", workers=1, progress=False)
    assert summary.executed == 6
    with ResultStore(tmp_path / "out") as store:
        records = store.records()
    runs = {(r.spec.tags.get("label"), dict(r.spec.perturbations[0]).get("scale") if r.spec.perturbations else 1.0): r
            for r in records}
    broken = runs[("broken", 1.0)]
    assert broken.status == "failed"
    assert "exited with code 1" in broken.reason and "invalid imu integration model: euler" in broken.reason
    for key in (("openvins", 1.0), ("openvins", 1.05), ("msckf", 1.0)):
        assert runs[key].status == "ok", (key, runs[key].reason)
    assert runs[("openvins", 1.05)].metrics["ate_rmse"] > runs[("openvins", 1.0)].metrics["ate_rmse"]


def test_a_segfault_inside_the_worker_is_a_failed_episode_naming_the_signal(openvins):
    from vio_gym_adapters.native import WorkerDied

    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": 1.0})
    est = make_estimator("openvins")
    obs, info = env.reset(seed=0)
    est.reset(info["calibration"], seed=0)
    est.step(obs)
    os.kill(est._proc.proc.pid, signal.SIGSEGV)  # as a bad pointer inside OpenVINS would
    with pytest.raises(WorkerDied, match="OpenVINS worker killed by signal SIGSEGV during 'step'"):
        est.step(obs)
    est.close()
    env.close()


# -- real data ------------------------------------------------------------------------------
def test_euroc_micro_initialises_within_1cm_or_reports_not_initialized(openvins, shared_data):
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode

    env = VioEnv(f"euroc:{shared_data / 'euroc_v1_01_micro'}")
    res = run_episode(env, make_estimator("openvins"), seed=0)
    assert res.exception is None
    statuses = {int(s) for s in res.record.status}
    assert statuses <= {int(Status.OK), int(Status.NOT_INITIALIZED)}
    if int(Status.OK) in statuses and len(res.online) >= 3:
        assert res.metrics["ate_rmse"] <= 0.01


def test_the_shipped_demo_scenario_with_openvins_expands_beside_the_builtin_estimators():
    from vio_gym.sweep import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "demo_openvins.yaml",
                             check_estimators=False)
    runs = scenario.expand()
    by_estimator = {name: sum(r.estimator == name for r in runs) for name in ("msckf", "sliding_window", "openvins")}
    assert by_estimator == {"msckf": 35, "sliding_window": 35, "openvins": 35}


# -- the numbers on the default tunnel (bench/bench_openvins.py records them) ---------
def _tunnel_run(duration: float, config: dict, perturbations: tuple = ()) -> tuple:
    from vio_gym.data import open_sequence

    rec = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": duration},
                              estimator="openvins", estimator_config=config, seed=0,
                              perturbations=perturbations))
    assert rec.status == "ok", rec.reason
    return rec, open_sequence("synthetic/tunnel", duration=duration).ground_truth.path_length()


@pytest.mark.slow
def test_tunnel_60s_within_0_2_percent_with_the_bias_prior_kept_and_focal_error_grows_it_fivefold(openvins):
    """The issue's numbers on the default 60 s tunnel (bench/RESULTS.md, section openvins).

    With OpenVINS's EuRoC config the ATE is 0.225 % of the path: after the dynamic
    initialiser it inflates the accelerometer-bias covariance 100x (``init_dyn_inflation_ba``),
    and on this mostly straight walk the bias is weakly observable, so it wanders and tilts
    the estimate; keeping the initialiser's covariance (inflation 1) gives 0.175 %.
    """
    kept, path = _tunnel_run(60.0, {"options": {"init_dyn_inflation_ba": 1}})
    assert kept.metrics["ate_rmse"] <= 0.002 * path
    nominal, _ = _tunnel_run(60.0, {})
    assert kept.metrics["ate_rmse"] < nominal.metrics["ate_rmse"] <= 0.0025 * path
    focal, _ = _tunnel_run(60.0, {}, ({"name": "FocalLengthError", "scale": 1.05},))
    assert focal.metrics["ate_rmse"] > 5 * nominal.metrics["ate_rmse"]
