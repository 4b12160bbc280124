"""The CERBERUS archive as it is published, written by vio_gym from the synthetic tunnel.

Per robot: split ROS 1 sensor bags with four Alphasense camera topics, a VLP16 bag, the
vendor calibration (ncameras as a list, pinhole + equidistant as the Alphasense manual
documents, the IMU under ``sensors``, the second camera of the pair rolled by 180 deg),
ground truth only at 10 Hz LiDAR times off the frames as ``gt_ros1.bag`` and
``gt_ros2.bag`` (a ROS 2 folder named ``.bag``), and the CompSLAM, CompSLAM_post and M3RM
trajectory folders (estimates!) beside them. The catalog must find the sensor bags and
the ground truth by content, never a trajectory folder's estimate; the images must be
rendered through the equidistant calibration the archive holds, and msckf must track on
the front pair (cam0 and the rolled cam1, what a run reads); the paper's scenarios, cut
down, must run on it with msckf and give real ATE numbers.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from vio_gym.data import open_sequence
from vio_gym.data.calibration_files import load_calibration
from vio_gym.data.cerberus_archive import ALPHASENSE_EQUIDISTANT, TRAJECTORY_FOLDERS, UPRIGHT_PAIR
from vio_gym.data.groundtruth import read_ground_truth
from vio_gym.data.synthetic import GT_OFFSET
from vio_gym.trajectory_formats import read_trajectory

ROOT = Path(__file__).resolve().parents[1]
MANUAL = ROOT.parent / "shared" / "data" / "calibration" / "alphasense_7s_sensors_example.yaml"
#: the segment rule scaled to a few seconds per robot (the archive's robots stand, then walk)
RULE = {"min_speed": 0.15, "smooth": 0.5, "max_gap": 1.0, "min_duration": 1.0, "max_duration": None}
RULE_ARGS = ["--min-speed", "0.15", "--smooth", "0.5", "--max-gap", "1", "--min-duration", "1", "--max-duration", "0"]


def cli(*args, timeout=900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vio_gym.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    out = tmp_path_factory.mktemp("cerberus") / "archive"
    proc = cli("synth", "tunnel", "--layout", "cerberus", "--out", out, "--duration", "3", "-p", "width=128",
               "-p", "height=96", "-p", "standstill=1.0", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


def test_the_archive_is_laid_out_as_published(archive):
    # beside the robots only vio-gym's hidden marker (what `synth --force` may replace)
    assert sorted(p.name for p in archive.iterdir()) == [".vio_gym_output", "anymal_1", "anymal_2"]
    robot = archive / "anymal_1"
    assert sorted(p.name for p in robot.glob("alphasense_*.bag")) == ["alphasense_anymal_1_0.bag",
                                                                     "alphasense_anymal_1_1.bag"]
    assert (robot / "gt_ros1.bag").is_file() and (robot / "gt_ros2.bag" / "metadata.yaml").is_file()
    for name in TRAJECTORY_FOLDERS:
        d = robot / name
        assert {p.name for p in d.iterdir()} == {"estimate.csv", "ground_truth.csv", "ros1.bag", "ros2.bag"}
    vendor = yaml.safe_load((robot / "calibration" / "7s_sensors.yaml").read_text())
    assert isinstance(vendor["ncameras"], list) and len(vendor["ncameras"][0]["cameras"]) == 4
    assert [s["sensor_type"] for s in vendor["sensors"]] == ["IMU", "ODOMETRY_6DOF"]
    from vio_gym.cli.inspect import inspect_bag

    topics = {r["topic"]: r for r in inspect_bag([str(p) for p in sorted(robot.glob("alphasense_*.bag"))])["topics"]}
    assert sorted(topics) == [f"/alphasense_driver_ros/cam{i}" for i in range(4)] + ["/alphasense_driver_ros/imu"]
    assert topics["/alphasense_driver_ros/cam2"]["rate_hz"] == pytest.approx(20.0, abs=0.05)
    assert topics["/alphasense_driver_ros/cam0"]["size"] == "128x96"


def test_ground_truth_is_at_lidar_times_off_the_frames_for_the_robot_base(archive):
    robot = archive / "anymal_1"
    gt = read_ground_truth(robot / "gt_ros1.bag")
    assert np.median(np.diff(gt.t)) == pytest.approx(0.1, abs=1e-6)  # the VLP16's 10 Hz
    seq = open_sequence("cerberus/seq0", archive=archive, rule=RULE)
    frames = seq.frame_stamps_ns
    off = np.abs(gt.ns[:, None] - frames[None, :]).min(axis=1)
    assert off.min() >= 24_000_000  # never within 24 ms of a camera frame
    np.testing.assert_array_equal(read_ground_truth(robot / "gt_ros2.bag").ns, gt.ns)  # both flavours agree
    synced = read_trajectory(robot / "CompSLAM_post" / "ground_truth.csv")  # TUM layout CSV, seconds
    np.testing.assert_allclose(synced.t, gt.t, rtol=0, atol=5e-7)
    np.testing.assert_allclose(synced.positions, gt.positions, atol=1e-12)
    # the ground-truth frame is the robot base, stated by the calibration, not the IMU
    np.testing.assert_allclose(seq.calibration.T_B_G, GT_OFFSET, atol=1e-15)


def test_the_vendor_calibration_has_the_rolled_second_camera(archive):
    cal = load_calibration(archive / "anymal_1" / "calibration" / "7s_sensors.yaml")
    c0, c1, c2, c3 = cal.cameras
    assert [c.name for c in cal.cameras] == [f"/alphasense_driver_ros/cam{i}" for i in range(4)]
    R01 = c0.T_B_C[:3, :3].T @ c1.T_B_C[:3, :3]
    assert np.degrees(np.arccos((np.trace(R01) - 1) / 2)) == pytest.approx(180.0, abs=1e-6)  # rolled
    np.testing.assert_allclose(R01[:, 2], [0, 0, 1], atol=1e-12)  # about the optical axis
    np.testing.assert_allclose(c0.T_B_C[:3, :3], c2.T_B_C[:3, :3], atol=1e-15)  # cam2 upright
    assert c3.T_B_C[1, 2] == pytest.approx(1.0)  # cam3 looks to the left
    assert cal.imu.rate == 200.0
    np.testing.assert_allclose(cal.T_B_G, GT_OFFSET, atol=1e-15)


def test_the_vendor_calibration_is_equidistant_as_the_alphasense_manual_documents(archive):
    path = archive / "anymal_1" / "calibration" / "7s_sensors.yaml"
    vendor = yaml.safe_load(path.read_text())
    assert [c["camera"]["distortion"]["type"] for c in vendor["ncameras"][0]["cameras"]] == ["equidistant"] * 4
    cal = load_calibration(path)
    assert [c.distortion_model for c in cal.cameras] == ["equidistant"] * 4
    # each camera its own coefficients, stored as the file's k2..k5 (= OpenCV k1..k4), rolled cam1 too
    assert [c.distortion for c in cal.cameras] == list(ALPHASENSE_EQUIDISTANT)
    if MANUAL.is_file():  # they are the manual's example's cam0..cam3
        from vio_gym.errors import DataWarning

        with pytest.warns(DataWarning, match="no IMU rate"):  # the example gives none
            manual = load_calibration(MANUAL)
        assert [c.distortion for c in manual.cameras[:4]] == list(ALPHASENSE_EQUIDISTANT)
        assert {c.distortion_model for c in manual.cameras} == {"equidistant"}


def test_the_images_are_rendered_through_the_calibration_the_archive_holds(archive):
    """Bit for bit: every image of the pair (and of cam2) is the scene seen through the
    equidistant camera the vendor file states, so ground truth and calibration are honest."""
    from vio_gym.data.cerberus_archive import EPOCH, ArchiveSpec, robot_sequence
    from vio_gym.data.sevensense import find_camera

    full = load_calibration(archive / "anymal_1" / "calibration" / "7s_sensors.yaml")
    spec = ArchiveSpec(duration=3.0, width=128, height=96, standstill=1.0)  # the fixture's archive
    synth = robot_sequence(spec, 0)
    for pair in (["cam0", "cam1"], ["cam0", "cam2"]):
        seq = open_sequence("cerberus/seq0", archive=archive, rule=RULE, stereo=pair)
        assert [c.distortion_model for c in seq.calibration.cameras] == ["equidistant"] * 2
        for j in (0, len(seq) // 2, len(seq) - 1):
            i = round((int(seq.frame_stamps_ns[j]) - EPOCH * 1_000_000_000) / 5e7)  # 20 Hz from the epoch
            for cam, img in zip(seq.calibration.cameras, seq.images(j)):
                c = find_camera(full, cam.name)
                np.testing.assert_array_equal(img, synth.render_view(i, cam, c))
    # the distortion is visible: the same camera without it renders another image
    cam0 = full.cameras[0]
    plain = synth.render_view(40, cam0.replace(distortion_model="none", distortion=()), 0).astype(int)
    assert np.abs(plain - synth.render_view(40, cam0, 0).astype(int)).mean() > 2.0


@pytest.fixture(scope="module")
def walk_archive(tmp_path_factory):
    """One robot, 4 s of walking at 256x192: enough for msckf to track."""
    out = tmp_path_factory.mktemp("cerberus_walk") / "archive"
    proc = cli("synth", "tunnel", "--layout", "cerberus", "--out", out, "--robots", "1", "--duration", "5",
               "-p", "width=256", "-p", "height=192", "-p", "standstill=1.0", "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


def test_msckf_tracks_on_the_equidistant_front_pair(walk_archive):
    """The equidistant path end to end: vendor file -> bag sequence -> msckf's front end
    (undistortion, the rolled cam1) -> ATE against the interpolated LiDAR-timed truth."""
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run import run_episode

    seq = open_sequence("cerberus/seq0", archive=walk_archive, rule=RULE)  # the default pair: what a run reads
    assert [c.name for c in seq.calibration.cameras] == ["/alphasense_driver_ros/cam0", "/alphasense_driver_ros/cam1"]
    assert [c.distortion_model for c in seq.calibration.cameras] == ["equidistant"] * 2
    assert seq.frame_times[-1] - seq.frame_times[0] > 3.0
    res = run_episode(VioEnv(seq), make_estimator("msckf"), seed=0)
    assert not res.failed and res.exception is None and res.metrics["gt_interpolated"] and res.metrics["coverage"] == 1.0
    path = res.metrics["path_length"]
    assert path > 1.2  # it walked
    assert res.metrics["ate_rmse"] < min(0.04, 0.03 * path), res.metrics  # measured 14 mm over 1.7 m


def test_cerberus_list_finds_sensor_bags_and_ground_truth_not_the_trajectory_folders(archive):
    proc = cli("cerberus", "list", "--archive", archive, "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert [m["robot"] for m in rep["missions"]] == ["anymal_1", "anymal_2"]
    for m in rep["missions"]:
        robot = archive / m["robot"]
        assert m["sensor_bags"] == [str(robot / f"alphasense_{m['robot']}_{k}.bag") for k in (0, 1)]
        assert m["ground_truth"] == str(robot / "gt_ros1.bag")
        assert m["calibration"] == str(robot / "calibration" / "7s_sensors.yaml")
        assert [Path(p).name for p in m["trajectory_folders"]] == sorted(TRAJECTORY_FOLDERS)
        assert not any(name in b for b in m["sensor_bags"] + [m["ground_truth"]] for name in TRAJECTORY_FOLDERS)
        assert str(robot / "velodyne_" f"{m['robot']}.bag") in m["other_bags"]
    text = cli("cerberus", "list", "--archive", archive)
    assert text.returncode == 0 and "ground truth  anymal_2/gt_ros1.bag" in text.stdout
    assert "cerberus/seq7" in text.stdout
    assert "catalog names (which of them an archive yields: `vio-gym cerberus segments`)" in text.stdout


def test_cerberus_segments_cut_the_walks_from_the_ground_truth(archive):
    proc = cli("cerberus", "segments", "--archive", archive, *RULE_ARGS, "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert [c["robot"] for c in rep["catalog"]] == ["anymal_1", "anymal_2"]
    gt = read_ground_truth(archive / "anymal_1" / "gt_ros1.bag")
    first = rep["catalog"][0]
    assert first["t0"] >= gt.t[0] + 0.8 and first["t1"] <= gt.t[-1] + 1e-6  # after the standstill
    assert first["mean_speed"] > 0.4


def test_sequences_choose_the_stereo_pair_by_label(archive):
    front = open_sequence("cerberus/seq0", archive=archive, rule=RULE)
    assert front.topics.cam0 == "/alphasense_driver_ros/cam0" and front.topics.cam1 == "/alphasense_driver_ros/cam1"
    assert [c.name for c in front.calibration.cameras] == ["/alphasense_driver_ros/cam0", "/alphasense_driver_ros/cam1"]
    upright = open_sequence("cerberus/seq0", archive=archive, rule=RULE, stereo=list(UPRIGHT_PAIR))
    assert upright.topics.cam1 == "/alphasense_driver_ros/cam2"
    assert upright.calibration.cameras[1].name == "/alphasense_driver_ros/cam2"
    a, b = front.images(5)[1], upright.images(5)[1]
    assert a.shape == b.shape == (96, 128)
    from vio_gym.errors import SequenceError

    with pytest.raises(SequenceError, match="no camera 'cam9' in the calibration"):
        open_sequence("cerberus/seq0", archive=archive, rule=RULE, stereo=["cam0", "cam9"])


def test_a_run_on_the_archive_scores_against_interpolated_ground_truth(archive, capsys):
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run import run_episode

    seq = open_sequence("cerberus/seq0", archive=archive, rule=RULE)
    res = run_episode(VioEnv(seq), make_estimator("gt_replay"), seed=0)
    assert res.metrics["gt_interpolated"] and np.isfinite(res.metrics["ate_rmse"])
    assert res.metrics["ate_rmse"] < 0.01  # the replay of the interpolated truth


# -- the paper's scenarios, cut down, with msckf on a larger archive --------------------------------------
def cut_down(name: str, archive: Path, out: Path) -> Path:
    """``scenarios/NAME.yaml`` reduced to two levels per parameter (the two nearest the
    nominal), msckf, the archive's two sequences on the default (front) pair."""
    src = ROOT / "scenarios" / f"{name}.yaml"
    d = yaml.safe_load(src.read_text())
    d["name"] = f"{name}_cut"
    d["levels"] = str(ROOT / "scenarios" / d["levels"])
    opts = {"archive": str(archive), "rule": RULE}
    d["sequences"] = [{"id": f"cerberus/seq{k}", "options": opts} for k in (0, 1)]
    d["estimators"] = ["msckf"]
    d["seeds"] = [0]
    levels = yaml.safe_load((ROOT / "scenarios" / "levels" / "paper.yaml").read_text())["tables"]
    for proto in d["protocols"].values():
        if proto["kind"] == "oat":
            for par in proto["parameters"]:
                values = _levels(levels[par])
                nominal = min(values, key=lambda v: abs(v - _nominal(levels[par], values)))
                k = values.index(nominal)
                proto["parameters"][par] = {"levels": [values[max(k - 1, 0)], values[min(k + 1, len(values) - 1)]]}
        else:
            proto["axes"] = {"rate": [10, 20], "dynamics": [0.5, 1]}
    path = out / f"{name}_cut.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def _levels(table) -> list[float]:
    lv = table.get("levels")
    if isinstance(lv, dict):
        (values,) = lv.values()
        values = values["values"] if isinstance(values, dict) else values
    else:
        values = lv
    return [float(v) for v in values]


def _nominal(table, values) -> float:
    if "nominal" in table:
        return float(table["nominal"])
    return 1.0 if min(values) > 0 and max(values) < 3 else 0.0


@pytest.fixture(scope="module")
def big_archive(tmp_path_factory):
    out = tmp_path_factory.mktemp("cerberus_big") / "archive"
    proc = cli("synth", "tunnel", "--layout", "cerberus", "--out", out, "--duration", "8", "-p", "standstill=1.5",
               "--quiet", timeout=1800)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_oat", "paper_occlusion"])
def test_the_paper_scenarios_run_on_the_archive_with_real_ate(big_archive, tmp_path, name):
    from vio_gym.sweep import ResultStore

    scenario = cut_down(name, big_archive, tmp_path)
    # the cut scenario names the archive, a folder outside its own: the user's permission
    proc = cli("sweep", scenario, "--out", tmp_path / "res", "--workers", "2", "--quiet", "--allow-import",
               timeout=3600)
    assert proc.returncode == 0, proc.stderr
    with ResultStore(tmp_path / "res") as store:
        records = store.records()
    assert len(records) == (2 * (1 + 9 * 2) if name == "paper_oat" else 2 * (1 + 4))
    assert not [r.reason for r in records if r.status == "error"]
    base = [r for r in records if r.spec.tags.get("protocol") == "baseline"]
    assert len(base) == 2 and all(r.status == "ok" for r in base)
    for r in base:
        assert r.metrics["gt_interpolated"] == 1.0  # LiDAR-timed truth, interpolated
        assert 0.001 < r.metrics["ate_rmse"] < 0.2  # a real ATE: millimetres to centimetres, not n/a
        assert r.metrics["coverage"] == 1.0
    ok = [r for r in records if r.status == "ok"]
    assert len(ok) >= 0.7 * len(records) and all(np.isfinite(r.metrics["ate_rmse"]) for r in ok)
    for r in sorted(records, key=lambda r: (r.spec.sequence, str(dict(r.spec.tags)))):
        tags = {k: v for k, v in dict(r.spec.tags).items() if k != "label"}
        print(r.spec.sequence, tags, r.status, round(r.metrics.get("ate_rmse") or float("nan"), 4))
