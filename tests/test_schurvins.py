"""SchurVINS built from source and stepped live through VioEnv: build, bridge, adapter, isolation.

The core library and the bridge are built once per machine by ``vio-gym build schurvins``
from ``../shared/third_party/schurvins-d8ab6df.tar.gz`` into the user's vio_gym cache (CI
builds it before the tests; a session fixture builds it if it is missing). Without the
tarball, or without the Debian packages it needs, the tests that run SchurVINS skip and
say why; the tests of the build's checks and of the files written per episode run
without a build.
"""

from __future__ import annotations

import os
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from vio_gym_adapters.schurvins.build import (
    SchurVinsBuild,
    SchurVinsSource,
    build_schurvins,
    missing_requirements,
)
from vio_gym_adapters.schurvins.config import (
    VIO_GYM_DEFAULTS,
    episode_settings,
    write_episode_files,
)

from vio_gym.cli import main
from vio_gym.errors import BuildError, EstimatorError
from vio_gym.estimator import Status
from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.spec import RunSpec

TARBALL = Path(__file__).resolve().parents[1] / ".." / "shared" / "third_party" / "schurvins-d8ab6df.tar.gz"
#: the user's vio_gym cache, read before the autouse fixture points VIO_GYM_CACHE at a temp folder
USER_CACHE = (Path(os.environ["VIO_GYM_CACHE"]).expanduser() if os.environ.get("VIO_GYM_CACHE")
              else Path.home() / ".cache" / "vio_gym")
#: SchurVINS initialises its filter at rest (zero velocity, 0.03 m/s standard deviation,
#: attitude from one accelerometer sample: svo/src/schur_vins.cpp), so the live tests use
#: the tunnel with a standstill start; the default tunnel moves from its first frame
#: (bench/bench_schurvins.py measures both)
TUNNEL_STILL = {"duration": 6.0, "standstill": 2.0}


def _need_tarball() -> Path:
    if not TARBALL.is_file():
        pytest.skip(f"{TARBALL.name} is absent from ../shared/third_party: the SchurVINS tests need its source")
    return TARBALL.resolve()


@pytest.fixture(scope="session")
def schurvins_build() -> SchurVinsBuild:
    """``vio-gym build schurvins --source <tarball>`` into the user's cache (instant once built)."""
    tarball = _need_tarball()
    missing = missing_requirements()
    if missing:
        pytest.skip(f"SchurVINS cannot be built here: apt-get install -y {' '.join(missing)}")
    old = os.environ.get("VIO_GYM_CACHE")
    os.environ["VIO_GYM_CACHE"] = str(USER_CACHE)
    try:
        assert main(["build", "schurvins", "--source", str(tarball)]) == 0
        return build_schurvins(tarball)
    finally:
        if old is None:
            os.environ.pop("VIO_GYM_CACHE", None)
        else:
            os.environ["VIO_GYM_CACHE"] = old


@pytest.fixture
def schurvins(schurvins_build, monkeypatch) -> SchurVinsBuild:
    """The shared build, named to the adapter (and its sweep workers) through ``$VIO_GYM_SCHURVINS``."""
    manifest = Path(schurvins_build.bridge).parent / "manifest.json"
    monkeypatch.setenv("VIO_GYM_SCHURVINS", str(manifest))
    return schurvins_build


def _calibration():
    from vio_gym.data import open_sequence

    return open_sequence("synthetic/tunnel", duration=1.0).calibration


# -- the build's checks (no compile) ---------------------------------------------------------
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


def _fake_source(root: Path) -> Path:
    (root / "SchurVINS" / "svo" / "src").mkdir(parents=True)
    (root / "SchurVINS" / "svo" / "src" / "schur_vins.cpp").write_text("// stand-in\n")
    for dep in ("minkindr", "eigen_checks", "fast_neon"):
        (root / dep).mkdir()
    return root


def test_a_missing_debian_package_names_the_apt_get_install_to_run(tmp_path, capsys, monkeypatch):
    if shutil.which("dpkg-query") is None or not Path("/var/lib/dpkg/status").is_file():
        pytest.skip("no dpkg on this machine")
    if missing_requirements():
        pytest.skip(f"this machine lacks {missing_requirements()} already")
    monkeypatch.setenv("DPKG_ADMINDIR", str(_status_without("libopengv-dev", tmp_path / "dpkg")))
    source = _fake_source(tmp_path / "sv")
    assert main(["build", "schurvins", "--source", str(source)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["vio-gym: error: packages: missing Debian packages libopengv-dev; "
                   "run: apt-get install -y libopengv-dev"]
    assert not (Path(os.environ["VIO_GYM_CACHE"]) / "schurvins").exists()  # nothing was started


def test_a_folder_that_is_not_schurvins_or_lacks_its_dependencies_is_refused_naming_it(tmp_path, capsys):
    with pytest.raises(BuildError, match="not a SchurVINS source: no SchurVINS/svo/src/schur_vins.cpp") as exc:
        SchurVinsSource(tmp_path)
    assert str(tmp_path) in str(exc.value)
    source = _fake_source(tmp_path / "sv")
    shutil.rmtree(source / "fast_neon")
    with pytest.raises(BuildError, match="lacks fast_neon"):
        SchurVinsSource(source)
    assert main(["build", "schurvins", "--source", str(tmp_path / "absent")]) == 2
    assert "no such SchurVINS source" in capsys.readouterr().err


def test_a_tarball_and_its_unpacked_tree_have_one_content_hash(tmp_path):
    tarball = _need_tarball()
    with tarfile.open(tarball) as tar:
        tar.extractall(tmp_path, **({"filter": "data"} if hasattr(tarfile, "data_filter") else {}))
    tree = next(p.parents[3] for p in tmp_path.rglob("SchurVINS/svo/src/schur_vins.cpp"))
    (tree / "SchurVINS" / "svo" / "build").mkdir()  # a build folder inside a checkout is not source
    (tree / "SchurVINS" / "svo" / "build" / "junk.o").write_bytes(b"\0")
    (tree / "SchurVINS" / "svo_ros" / "src" / "extra.cpp").write_text("// the ROS node is not read\n")
    assert SchurVinsSource(tree).content_hash() == SchurVinsSource(tarball).content_hash()
    (tree / "SchurVINS" / "svo" / "src" / "map.cpp").write_text("// edited\n")
    assert SchurVinsSource(tree).content_hash() != SchurVinsSource(tarball).content_hash()


# -- the files of one episode (no build) ------------------------------------------------------
def test_episode_settings_start_from_vio_stereo_yaml_single_threaded_and_refuse_what_is_not_built(tmp_path):
    params = {"max_fts": 180, "obs_dev": 2.0, "window_size": 4, "use_async_reprojectors": True,
              "trace_dir": "/elsewhere"}
    s = episode_settings(params, {"obs_dev": 1.5}, tmp_path)
    assert s["max_fts"] == 180 and s["window_size"] == 4 and s["obs_dev"] == 1.5
    for key, value in VIO_GYM_DEFAULTS.items():
        assert s[key] == value
    assert s["use_threaded_depthfilter"] is False and s["use_async_reprojectors"] is False
    assert s["trace_dir"] == str(tmp_path)
    with pytest.raises(EstimatorError, match="trace_dir is set by vio_gym") as exc:
        episode_settings(params, {"trace_dir": "/x"}, tmp_path)
    assert exc.value.field == "options.trace_dir"
    with pytest.raises(EstimatorError, match="no loop closing"):
        episode_settings(params, {"runlc": True}, tmp_path)


def test_the_calibration_file_is_the_believed_one_in_svo_format_with_the_delay_sign_svo_reads(tmp_path):
    calib = _calibration()
    rolled = calib.cameras[1].T_B_C.copy()
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    rolled[:3, :3] = rolled[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    cam0 = calib.cameras[0].replace(distortion_model="equidistant", distortion=(0.01, -0.002, 0.0, 0.0))
    cam1 = calib.cameras[1].replace(T_B_C=rolled)
    believed = calib.replace(cameras=(cam0, cam1), time_offset=0.004)
    files = write_episode_files(tmp_path, believed, {"max_fts": 120}, user_keys=["max_fts"])
    data = yaml.safe_load(files["calib"].read_text())
    assert [c["camera"]["distortion"]["type"] for c in data["cameras"]] == ["equidistant", "radial-tangential"]
    assert data["cameras"][0]["camera"]["distortion"]["parameters"]["data"] == [0.01, -0.002, 0.0, 0.0]
    np.testing.assert_allclose(np.reshape(data["cameras"][1]["T_B_C"]["data"], (4, 4)), rolled)
    assert data["cameras"][0]["camera"]["intrinsics"]["data"] == list(cam0.intrinsics)
    # SVO: t_imu = t_cam - delay_imu_cam; vio_gym: t_imu = t_cam + time_offset
    assert data["imu_params"]["delay_imu_cam"] == -0.004
    assert data["imu_params"]["sigma_omega_c"] == believed.imu.gyro_noise_density
    # the settings the bridge opens name the calibration and the options the user set
    assert yaml.safe_load(files["settings"].read_text()) == {
        "max_fts": 120, "calib_file": str(files["calib"]), "vio_gym_user_keys": ["max_fts"]}
    assert not (tmp_path / "dialect").exists()


def test_list_estimators_shows_schurvins_and_the_command_that_builds_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "empty_cache"))
    monkeypatch.delenv("VIO_GYM_SCHURVINS", raising=False)
    assert main(["list", "estimators"]) == 0
    lines = capsys.readouterr().out.splitlines()
    line = next(ln for ln in lines if ln.startswith("schurvins "))
    assert "unavailable" in line and "vio-gym build schurvins --source DIR_OR_TARBALL" in line
    assert any(ln.startswith("schurvins_ros ") for ln in lines)


# -- the build ---------------------------------------------------------------------------------
def test_build_command_second_call_finds_the_cache_and_builds_nothing(schurvins_build, capsys, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE", str(USER_CACHE))
    logs = [Path(schurvins_build.library).parents[1] / "build.log", Path(schurvins_build.bridge).parent / "build.log"]
    before = [p.stat().st_mtime_ns for p in logs]
    assert main(["build", "schurvins", "--source", str(TARBALL.resolve())]) == 0
    out = capsys.readouterr().out
    assert "schurvins: cached: bridge" in out and schurvins_build.bridge in out
    assert [p.stat().st_mtime_ns for p in logs] == before  # no CMake step ran
    assert build_schurvins(TARBALL.resolve()).seconds == 0.0
    assert schurvins_build.library_cpu_seconds > 0
    assert Path(schurvins_build.library).stat().st_size < 50e6  # no debug information
    text = logs[0].read_text()
    assert "-Werror" not in text and "-march=native" not in text.split("$ cmake --build")[0]
    # the source copy is upstream's, unmodified: the stand-in header lives beside it
    assert not (Path(schurvins_build.source) / "SchurVINS" / "vikit" / "vikit_common" / "include" / "vikit"
                / "params_helper.h").exists()


# -- live runs ---------------------------------------------------------------------------------
def _run(env, **config):
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode

    est = make_estimator("schurvins", **config)
    res = run_episode(env, est, seed=0)
    return res, est


def test_schurvins_steps_live_on_the_tunnel_not_initialized_then_tracks(schurvins, tmp_path):
    from vio_gym.env import VioEnv

    env = VioEnv("synthetic/tunnel", sequence_options=TUNNEL_STILL)
    res, est = _run(env, workdir=str(tmp_path), keep_workdir=True)
    statuses = [int(s) for s in res.record.status]
    assert int(Status.OK) in statuses, (est.tracking, (est.workdir / "schurvins.log").read_text()[-2000:])
    first_ok = statuses.index(int(Status.OK))
    # the first frame has no IMU sample before it (SchurVINS needs both sides): skipped
    assert 0 < first_ok and set(statuses[:first_ok]) == {int(Status.NOT_INITIALIZED)}
    assert set(statuses[first_ok:]) == {int(Status.OK)}  # it tracks to the end once initialised
    assert res.final is None and not res.failed
    path = env.unwrapped.sequence.ground_truth.path_length()
    assert path > 2.0 and res.metrics["ate_rmse"] < 0.01 * path
    diag = est.diagnostics()
    assert diag["num_features"] > 0 and diag["num_keyframes"] >= 1 and diag["imu_ready"] == 1.0
    assert diag["state_size"] == 15 + 6 * int(est.settings["window_size"])
    assert yaml.safe_load((est.workdir / "settings.yaml").read_text())["use_threaded_depthfilter"] is False
    est.close()


def test_two_runs_on_the_same_data_give_the_same_trajectory(schurvins):
    spec = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 4.0, "standstill": 1.0},
                   estimator="schurvins", seed=0)
    a, b = execute_run(spec), execute_run(spec)
    assert a.status == b.status == "ok", (a.reason, b.reason)
    # repeatable, not bit for bit: in the full suite 74 of 1,280 numbers of a 4 s run differed
    # in their last bits (2e-11 relative; it iterates pointer-ordered sets)
    np.testing.assert_allclose(a.trajectory.T, b.trajectory.T, rtol=1e-9, atol=1e-9)


def test_a_rolled_cam1_tracks_as_the_unrolled_rig_does(schurvins):
    from rolled_rig import RolledCam1

    from vio_gym.env import VioEnv

    plain, _ = _run(VioEnv("synthetic/tunnel", sequence_options=TUNNEL_STILL))
    rolled, est = _run(RolledCam1(VioEnv("synthetic/tunnel", sequence_options=TUNNEL_STILL)))
    assert not plain.failed and not rolled.failed, rolled.failure
    assert rolled.metrics["coverage"] >= plain.metrics["coverage"] - 0.02
    assert rolled.metrics["ate_rmse"] < max(2 * plain.metrics["ate_rmse"], 0.02)
    est.close()


def test_an_option_schurvins_does_not_read_is_refused_naming_it(schurvins):
    from vio_gym.estimators import make_estimator

    est = make_estimator("schurvins", options={"max_fts": 150, "no_such_key": 1})
    with pytest.raises(EstimatorError, match="SchurVINS reads no option no_such_key") as exc:
        est.reset(_calibration(), seed=0)
    assert exc.value.field == "options.no_such_key"
    est.close()


def test_a_setting_that_makes_svo_abort_fails_only_its_run_and_the_next_one_runs(schurvins):
    # SVO's reprojector CHECKs max_n_features_per_frame (max_fts) > 0 on the first tracked frame
    bad = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 1.0},
                              estimator="schurvins", estimator_config={"options": {"max_fts": 0}}, seed=0))
    good = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 2.0, "standstill": 1.0},
                               estimator="schurvins", seed=0))
    assert bad.status == "failed"
    assert "SchurVINS worker killed by signal SIGABRT during 'step'" in bad.reason, bad.reason
    assert good.status == "ok", good.reason
    assert good.metrics["coverage"] > 0.9


# -- real data ------------------------------------------------------------------------------
def test_euroc_micro_tracks_with_schurvins_imu_tuning_and_the_believed_kalibr_noise_is_reported(
        schurvins, shared_data, tmp_path):
    """EuRoC V1_01's first 4.75 s (a static start, SchurVINS's own kind). With the believed
    calibration's Kalibr IMU noise SchurVINS over-trusts the IMU and drifts at rest (measured:
    1 m); the run is honest about it (OK statuses until the harness's divergence check fails
    it). With upstream's EuRoC tuning (``imu_noise="upstream"``) it tracks within 1 cm."""
    from vio_gym.env import VioEnv

    believed, _ = _run(VioEnv(f"euroc:{shared_data / 'euroc_v1_01_micro'}"))
    assert believed.exception is None
    assert {int(s) for s in believed.record.status} <= {int(Status.OK), int(Status.NOT_INITIALIZED)}
    assert not believed.failed or believed.failure.reason == "silent_divergence"
    tuned, est = _run(VioEnv(f"euroc:{shared_data / 'euroc_v1_01_micro'}"), imu_noise="upstream",
                      workdir=str(tmp_path), keep_workdir=True)
    assert not tuned.failed, tuned.failure
    assert tuned.metrics["coverage"] > 0.95 and tuned.metrics["ate_rmse"] <= 0.01
    (calib,) = tmp_path.glob("vio_gym_schurvins_*/calib.yaml")
    assert yaml.safe_load(calib.read_text())["imu_params"]["sigma_acc_c"] == 0.08  # upstream's EuRoC value
    est.close()
