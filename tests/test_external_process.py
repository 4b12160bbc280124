"""The external-process adapter end to end against a stand-in executable written here.

The stand-in plays the external system: it reads the exported EuRoC folder or ROS 1 bag and
the calibration dialect vio_gym wrote, checks them, and writes a trajectory in the system's
format (poses it is handed by the test, so the parse, time and frame mapping are checked
exactly). Export, launch, timeout, exit codes and parsing are all real.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from vio_gym_adapters.external import ExternalProcess, load_spec, parse_spec, run_offline_episode

from vio_gym.errors import EstimatorError
from vio_gym.geometry import pq_from_T
from vio_gym.wrappers import perturb
from vio_gym.wrappers.testing import tiny_env

STANDIN = r'''
import json, sys, time
from pathlib import Path
import numpy as np
import yaml

mode, data, config, output, poses = sys.argv[1:6]
out, seen = Path(output), {}
if mode == "sleep":
    time.sleep(60)
if mode == "fail":
    print("stand-in: cannot open the camera calibration", file=sys.stderr)
    sys.exit(3)

def load_cv_yaml(path):
    text = Path(path).read_text()
    return yaml.safe_load(text.split("\n", 1)[1] if text.startswith("%YAML") else text)

truth = np.load(poses)
if mode == "euroc":      # AirSLAM-like: EuRoC folder in, keyframes out, TUM, camera-0 poses
    import cv2
    cam = load_cv_yaml(Path(config) / "camera.yaml")
    mav = Path(data) / "mav0"
    rows = [ln.split(",") for ln in (mav / "cam0" / "data.csv").read_text().splitlines()[1:] if ln]
    stamps = np.array([int(r[0]) for r in rows])
    img = cv2.imread(str(mav / "cam0" / "data" / rows[0][1].strip()), cv2.IMREAD_UNCHANGED)
    imu = np.loadtxt(mav / "imu0" / "data.csv", delimiter=",", comments="#")
    seen = {"frames": len(stamps), "imu": len(imu), "image_shape": list(img.shape),
            "fx": cam["cam0"]["intrinsics"][0], "matcher_width": load_cv_yaml(Path(config) / "vo_vio_gym.yaml")["point_matcher"]["image_width"]}
    keep = np.arange(0, len(stamps), 3)               # keyframes only
    t = stamps[keep] * 1e-9
    lines = []
    for ti in t:
        j = int(np.argmin(np.abs(truth["t"] - ti)))
        lines.append(" ".join(repr(float(x)) for x in [ti, *truth["pq_cam0"][j]]))
    (out / "trajectory_v0.txt").write_text("\n".join(lines) + "\n")
elif mode == "bag":      # OpenVINS-like: ROS 1 bag in, every frame out, TUM + 12 covariance columns
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    chain = load_cv_yaml(Path(config) / "kalibr_imucam_chain.yaml")
    imu_cfg = load_cv_yaml(Path(config) / "kalibr_imu_chain.yaml")
    est_cfg = load_cv_yaml(Path(config) / "estimator_config.yaml")
    topics = {chain["cam0"]["rostopic"]: "cam0", chain["cam1"]["rostopic"]: "cam1", imu_cfg["imu0"]["rostopic"]: "imu"}
    counts, stamps = {"cam0": 0, "cam1": 0, "imu": 0}, []
    with AnyReader([Path(data)], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            counts[topics[conn.topic]] += 1
            if topics[conn.topic] == "cam0":
                stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    seen = {"counts": counts, "fx": chain["cam0"]["intrinsics"][0],
            "calib_cam_intrinsics": est_cfg["calib_cam_intrinsics"]}
    lines = []
    for ti in stamps:
        j = int(np.argmin(np.abs(truth["t"] - ti)))
        lines.append(" ".join(repr(float(x)) for x in [ti, *truth["pq_body"][j]] + [0.0] * 12))
    (out / "traj_estimate.txt").write_text("\n".join(lines) + "\n")
(out / "seen.json").write_text(json.dumps(seen))
'''


@pytest.fixture
def standin(tmp_path) -> Path:
    path = tmp_path / "standin.py"
    path.write_text(STANDIN)
    return path


def _truth_file(env, tmp_path: Path) -> Path:
    """Poses the stand-in writes: the true body and camera-0 poses at the frame times."""
    seq = env.unwrapped.sequence
    t = np.asarray(seq.frame_times, dtype=float)
    T_W_B = seq.ground_truth.interpolate(t).T @ np.linalg.inv(seq.calibration.T_B_G)
    T_W_C0 = T_W_B @ seq.calibration.cameras[0].T_B_C
    pb, qb = pq_from_T(T_W_B)
    pc, qc = pq_from_T(T_W_C0)
    path = tmp_path / "poses.npz"
    np.savez(path, t=t, pq_body=np.c_[pb, qb], pq_cam0=np.c_[pc, qc])
    return path


def _spec(standin: Path, poses: Path, mode: str, **over) -> dict:
    euroc = mode in ("euroc", "sleep", "fail")
    spec = {
        "name": f"standin_{mode}",
        "input": {"format": "euroc"} if euroc else
                 {"format": "bag", "ros_version": 1,
                  "topics": {"cam0": "/cam0/image_raw", "cam1": "/cam1/image_raw", "imu": "/imu0"}},
        "config": {"dialect": "airslam" if euroc else "openvins"},
        "command": ["{python}", str(standin), mode, "{data}", "{config}", "{output}", str(poses)],
        "timeout": 120,
        "trajectory": ({"path": "{output}/trajectory_v0.txt", "format": "tum", "frame": "cam0",
                        "keyframes_only": True, "max_gap": 0.2} if euroc else
                       {"path": "{output}/traj_estimate.txt", "format": "tum", "frame": "body"}),
    }
    spec.update(over)
    return spec


def _true_body(env, t: np.ndarray) -> np.ndarray:
    seq = env.unwrapped.sequence
    return seq.ground_truth.interpolate(t).T @ np.linalg.inv(seq.calibration.T_B_G)


def test_euroc_export_launch_and_keyframe_parse_in_camera_frame(standin, tmp_path):
    env = perturb(tiny_env(frames=24, width=96, height=72), [{"name": "FocalLengthError", "scale": 1.05}])
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "euroc"), keep_workdir=True,
                          workdir=tmp_path / "runs")
    result = run_offline_episode(env, est, seed=0)
    assert not result.failed, result.failure
    seen = json.loads((est.workdir / "output" / "seen.json").read_text())
    assert seen["frames"] == 24 and seen["image_shape"] == [72, 96] and seen["matcher_width"] == 96
    assert seen["imu"] == len(env.unwrapped.sequence.imu_between(-1 / 20.0, 23 / 20.0))  # one interval before frame 0
    assert seen["fx"] == pytest.approx(0.5 * 96 * 1.05)  # the believed (perturbed) focal length
    final = result.final
    assert np.allclose(final.t, np.arange(0, 24, 3) / 20.0)  # keyframes, on the frame clock
    np.testing.assert_allclose(final.T, _true_body(env, final.t), atol=1e-6)  # cam0 -> body mapped
    # frames between keyframes are answered by interpolation: every frame is OK
    assert result.metrics["frames_ok"] == 22  # frames 0..21; 22 and 23 lie after the last keyframe
    assert result.metrics["external_returncode"] == 0


def test_bag_export_launch_and_parse_with_covariance_columns(standin, tmp_path):
    env = tiny_env(frames=20, width=96, height=72)
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "bag"), keep_workdir=True,
                          workdir=tmp_path / "runs")
    result = run_offline_episode(env, est, seed=0)
    assert not result.failed, result.failure
    seen = json.loads((est.workdir / "output" / "seen.json").read_text())
    assert seen["counts"]["cam0"] == 20 and seen["counts"]["cam1"] == 20
    assert seen["counts"]["imu"] == len(env.unwrapped.sequence.imu_between(-1 / 20.0, 19 / 20.0))
    assert seen["calib_cam_intrinsics"] is False
    np.testing.assert_allclose(result.final.T, _true_body(env, result.final.t), atol=1e-6)
    assert len(result.final) == 20 and result.metrics["frames_ok"] == 20
    assert result.metrics["coverage"] == pytest.approx(1.0)


def test_play_is_the_offline_episode(standin, tmp_path):
    env = tiny_env(frames=8, width=48, height=36)
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "bag"))
    result = est.play(env, seed=0)
    assert not result.failed and result.estimator == "ExternalProcess:standin_bag"
    assert len(result.final) == 8


def test_run_episode_plays_an_offline_system_its_own_way(standin, tmp_path):
    # sweeps, searches and `vio-gym run` all go through run_episode: an external system
    # must be played offline there too, not stepped frame by frame
    from vio_gym.run import run_episode

    env = tiny_env(frames=8, width=48, height=36)
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "bag"))
    result = run_episode(env, est, seed=0)
    assert not result.failed, result.failure
    assert result.estimator == "ExternalProcess:standin_bag" and len(result.final) == 8
    assert result.metrics["frames_ok"] == 8


def test_timeout_kills_the_process_and_fails_the_episode(standin, tmp_path):
    env = tiny_env(frames=6, width=32, height=24)
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "sleep", timeout=1.5))
    result = run_offline_episode(env, est, seed=0)
    assert result.failed and result.failure.reason == "estimator_error"
    assert "timed out after 1.5 s" in result.failure.detail


def test_nonzero_exit_fails_the_episode_with_the_process_output(standin, tmp_path):
    env = tiny_env(frames=6, width=32, height=24)
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "fail"))
    result = run_offline_episode(env, est, seed=0)
    assert result.failed
    assert "exited with code 3" in result.failure.detail
    assert "cannot open the camera calibration" in result.failure.detail


def test_missing_trajectory_is_a_failure_naming_the_path(tmp_path):
    env = tiny_env(frames=4, width=32, height=24)
    spec = {"name": "silent", "command": [sys.executable, "-c", "pass"],
            "trajectory": {"path": "{output}/nothing.txt"}}
    result = run_offline_episode(env, ExternalProcess(spec), seed=0)
    assert result.failed and "wrote no trajectory" in result.failure.detail


def test_command_must_be_an_argument_list():
    with pytest.raises(EstimatorError, match="never a shell string") as err:
        parse_spec({"name": "x", "command": "roslaunch ov_msckf serial.launch", "trajectory": {"path": "t"}})
    assert err.value.field == "command"


def test_unknown_placeholder_is_named(tmp_path):
    env = tiny_env(frames=3, width=32, height=24)
    spec = {"name": "x", "command": [sys.executable, "{bagfile}"], "trajectory": {"path": "{output}/t.txt"}}
    result = run_offline_episode(env, ExternalProcess(spec), seed=0)
    assert result.failed and "unknown placeholder {bagfile}" in result.failure.detail


@pytest.mark.parametrize("name", ["openvins", "schurvins", "airslam", "orbslam3_upstream"])
def test_shipped_specs_parse_and_openvins_keeps_online_calibration_off(name):
    spec = load_spec(name)
    assert spec.name == name and isinstance(spec.command, tuple) and len(spec.command) > 1
    if name == "openvins":
        assert spec.input_format == "bag" and spec.dialect == "openvins"
        assert spec.dialect_options == {"calib_cam_extrinsics": False, "calib_cam_intrinsics": False,
                                        "calib_cam_timeoffset": False}
    if name == "airslam":
        assert spec.trajectory.keyframes_only


def test_shipped_systems_say_why_they_are_unavailable():
    from vio_gym.estimators import estimator_status

    status = estimator_status()
    for name in ("openvins_ros", "schurvins_ros", "airslam", "orbslam3_upstream"):
        ok, why = status[name]
        assert ok or "not found on PATH" in why


def test_a_work_folder_with_glob_characters_in_its_name_is_a_literal_path(standin, tmp_path):
    # the filled-in placeholders are paths, not patterns: "[a]" in a folder name must not
    # turn the trajectory lookup into a character class ("wrote no trajectory")
    env = tiny_env(frames=8, width=48, height=36)
    est = ExternalProcess(_spec(standin, _truth_file(env, tmp_path), "bag"), workdir=tmp_path / "runs[a]*?")
    result = est.play(env, seed=0)
    assert not result.failed, result.failure
    assert len(result.final) == 8
