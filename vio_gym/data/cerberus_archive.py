"""A CERBERUS-faithful archive written from the synthetic tunnel (``vio-gym synth --layout cerberus``).

The real archive cannot ship with vio_gym; this writes one laid out as it is published,
so the catalog, discovery, the vendor calibration reader and the ground-truth
interpolation meet the archive's real shapes in tests and on a laptop::

    ARCHIVE/
      anymal_1/                                 one folder per robot (ANYmal C)
        alphasense_anymal_1_0.bag ... _1.bag    sensor bags, ROS 1, split in time: four
                                                /alphasense_driver_ros/cam0..cam3 (mono8
                                                Image) and /alphasense_driver_ros/imu
        velodyne_anymal_1.bag                   VLP16 point clouds (PointCloud2) at 10 Hz
        calibration/7s_sensors.yaml             the Alphasense vendor layout: ncameras as a
                                                list, pinhole + equidistant cameras, IMU
                                                sigmas under sensors, the robot base
                                                (ground-truth frame) as an ODOMETRY_6DOF
                                                sensor with its extrinsic
        gt_ros1.bag                             unsynchronised ground truth, ROS 1
                                                (PoseStamped /ground_truth at the LiDAR times)
        gt_ros2.bag/                            the same as a ROS 2 bag (sqlite3)
        CompSLAM/  CompSLAM_post/  M3RM/        estimate + synchronised ground truth as
                                                CSV (TUM layout, comma-separated), ROS 1
                                                bag and ROS 2 bag (MCAP)

Faithful in what matters to a VIO benchmark: ground truth only at 10 Hz LiDAR times
offset from the camera frames (``lidar_offset``, 25 ms) and given for the robot base,
not the IMU (``T_B_G`` = :data:`~vio_gym.data.synthetic.GT_OFFSET`, stated in the
calibration); more camera topics than the stereo pair; pinhole cameras with the
Alphasense factory's equidistant (Kannala-Brandt) distortion, each with the four
coefficients of the matching camera of the Alphasense Core manual's example calibration
(:data:`ALPHASENSE_EQUIDISTANT`; they act on the ray's angle, whatever the image size),
every image rendered through exactly the calibration written; the pair's second camera rolled by 180 deg about its optical axis
as on real Alphasense units (its intrinsics and ``T_B_C`` transformed with it).

A run reads two cameras, the stereo pair: by default ``cam0`` and the rolled ``cam1``
(the front pair; the estimators' front end matches a rolled camera). ``cam2`` is an
upright camera 2 cm below ``cam1`` (:data:`UPRIGHT_PAIR` ``= (cam0, cam2)`` is a pair
without a rolled camera, for comparison), ``cam3`` looks to the left (a side camera);
both are in the bags but read only when ``stereo=`` names them. The file and topic names
inside the robot folders are vio_gym's: the archive's own are not documented.

Everything is deterministic from the seed; the archive is written under a temporary
name and renamed into place.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.data.cerberus import TRAJECTORY_FOLDERS
from vio_gym.errors import SequenceError
from vio_gym.geometry import make_T, pq_from_T
from vio_gym.trajectory import Trajectory

CAMERA_TOPIC = "/alphasense_driver_ros/cam{}"
IMU_TOPIC = "/alphasense_driver_ros/imu"
LIDAR_TOPIC = "/velodyne_points"
GT_TOPIC = "/ground_truth"
#: 2021-09-23 16:00 UTC, the day of the SubT Final prize round (s since the epoch)
EPOCH = 1632412800
#: the pair a run reads by default: the front pair, ``cam1`` rolled (the topic preset's cam0/cam1)
FRONT_PAIR = ("cam0", "cam1")
#: a pair without the rolled camera (``cam2`` upright below ``cam1``), for comparison
UPRIGHT_PAIR = ("cam0", "cam2")
#: equidistant coefficients (OpenCV/Kalibr k1..k4, the values a Sevensense file stores as
#: its k2..k5) of cam0..cam3 of the Alphasense Core manual's example ``7s_sensors.yaml``
ALPHASENSE_EQUIDISTANT = (
    (-0.0416026702, 0.0022689289, -0.0027567794, 0.000401603),
    (-0.0401505666, -0.0043543854, 0.0037690653, -0.0016622367),
    (-0.0391856077, -0.002086056, 0.0011426976, -0.0007623923),
    (-0.0415514737, 0.0033150215, -0.0031847652, 0.0004627569),
)


@dataclass(frozen=True)
class ArchiveSpec:
    """What to write.

    Args:
        robots: robot folder names (one mission each, seeds ``seed + k``).
        duration: seconds of data per robot.
        standstill: seconds the robot stands before walking (the catalog cuts the walk).
        preset: synthetic preset.
        seed: base seed.
        width, height: image size (the focal length and principal point scale with it).
        lidar_rate: ground-truth (LiDAR) rate, Hz.
        lidar_offset: first LiDAR stamp after the first frame (s): never on a frame.
        splits: number of time-split sensor bag files per robot.
    """

    robots: tuple[str, ...] = ("anymal_1", "anymal_2")
    duration: float = 8.0
    standstill: float = 1.5
    preset: str = "tunnel"
    seed: int = 0
    width: int = 360
    height: int = 270
    lidar_rate: float = 10.0
    lidar_offset: float = 0.025
    splits: int = 2

    def __post_init__(self) -> None:
        from vio_gym.errors import check_number

        if not self.robots or len(set(self.robots)) != len(self.robots):
            raise SequenceError(f"robots must be distinct names, got {list(self.robots)}", field="robots")
        check_number(self.duration, "duration", error=SequenceError, low=1.0, high=600.0)
        check_number(self.standstill, "standstill", error=SequenceError, low=0.0, high=self.duration)
        if not isinstance(self.splits, int) or not 1 <= self.splits <= 16:
            raise SequenceError(f"must be an integer in 1..16, got {self.splits!r}", field="splits")


def rolled(cam: CameraCalibration, name: str) -> CameraCalibration:
    """``cam`` mounted upside down: turned 180 deg about its optical axis, intrinsics moved along.

    In the rolled frame x' = -x, y' = -y, so the principal point moves to
    ``(W - 1 - cx, H - 1 - cy)`` and radial-tangential ``p1, p2`` change sign (radial and
    equidistant terms are even in (x, y)).
    """
    fx, fy, cx, cy = cam.intrinsics
    dist = cam.distortion
    if cam.distortion_model == "radtan":
        dist = (dist[0], dist[1], -dist[2], -dist[3])
    return cam.replace(T_B_C=cam.T_B_C @ make_T(np.diag([-1.0, -1.0, 1.0]), np.zeros(3)),
                       intrinsics=(fx, fy, cam.width - 1 - cx, cam.height - 1 - cy), distortion=dist, name=name)


def archive_rig(base: Calibration) -> Calibration:
    """The archive's four cameras from the synthetic rig's pair (see the module docstring):
    the pair's intrinsics and mounting, each camera with its equidistant coefficients."""
    left, right = (c.replace(distortion_model="equidistant", distortion=ALPHASENSE_EQUIDISTANT[0])
                   for c in base.cameras[:2])

    def own(c: CameraCalibration, k: int) -> CameraCalibration:
        return c.replace(distortion=ALPHASENSE_EQUIDISTANT[k], name=CAMERA_TOPIC.format(k))

    c0 = own(left, 0)
    c1 = rolled(own(right, 1), CAMERA_TOPIC.format(1))
    c2 = own(right.replace(T_B_C=make_T(np.eye(3), [0.0, 0.0, -0.02]) @ right.T_B_C), 2)
    R_side = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # looks along +y (left)
    c3 = own(left.replace(T_B_C=make_T(R_side, [0.0, 0.06, 0.05])), 3)
    return base.replace(cameras=(c0, c1, c2, c3))


def _scaled(spec: ArchiveSpec) -> dict[str, Any]:
    from vio_gym.data.synthetic.presets import preset

    p = preset(spec.preset)
    s = spec.width / p.width
    return {"width": spec.width, "height": spec.height, "focal": p.focal * s,
            "cx": (p.cx + 0.5) * s - 0.5, "cy": (p.cy + 0.5) * spec.height / p.height - 0.5}


def write_cerberus_archive(out: str | PathLike[str], spec: ArchiveSpec | None = None, *,
                           progress: Callable[[str], None] | None = None) -> Path:
    """Write a CERBERUS-faithful archive to ``out`` (which must not exist); returns it."""
    spec = spec or ArchiveSpec()
    out = Path(out)
    if out.exists():
        raise SequenceError("exists already, not overwriting", file=out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for k, robot in enumerate(spec.robots):
            _write_robot(tmp / robot, spec, k, progress)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def robot_sequence(spec: ArchiveSpec, k: int):
    """The synthetic sequence robot ``k`` of the archive is written from (its ground truth,
    IMU and motion; its images are rendered through :func:`archive_rig`'s cameras by
    ``render_view(i, rig.cameras[c], c)``)."""
    from vio_gym.data.synthetic import SyntheticSequence

    return SyntheticSequence(spec.preset, seed=spec.seed + k, duration=spec.duration, gt_frame="offset",
                             gt_rate=spec.lidar_rate, gt_offset=spec.lidar_offset, cache=False,
                             standstill=spec.standstill, distortion_model="equidistant",
                             k1=ALPHASENSE_EQUIDISTANT[0][0], k2=ALPHASENSE_EQUIDISTANT[0][1], **_scaled(spec))


def _write_robot(folder: Path, spec: ArchiveSpec, k: int, progress) -> None:
    from vio_gym.data.sevensense import write_sevensense
    from vio_gym.data.synthetic import GT_OFFSET

    seq = robot_sequence(spec, k)
    rig = archive_rig(seq.calibration)
    assert np.array_equal(rig.T_B_G, GT_OFFSET)
    t0_ns = (EPOCH + 3600 * k) * 1_000_000_000  # each robot starts an hour after the previous
    folder.mkdir(parents=True)
    (folder / "calibration").mkdir()
    write_sevensense(rig, folder / "calibration" / "7s_sensors.yaml")
    _sensor_bags(folder, seq, rig, spec, t0_ns, progress)
    gt = seq.ground_truth
    gt_ns = t0_ns + np.round(gt.t * 1e9).astype(np.int64)
    truth = Trajectory(gt_ns / 1e9, gt.T, gt_ns)
    _lidar_bag(folder / f"velodyne_{folder.name}.bag", gt_ns, spec.seed + k)
    _pose_bag(folder / "gt_ros1.bag", {GT_TOPIC: truth}, ros_version=1)
    _pose_bag(folder / "gt_ros2.bag", {GT_TOPIC: truth}, ros_version=2, storage="sqlite3")
    rng = np.random.default_rng([spec.seed + k, 77])
    for j, name in enumerate(TRAJECTORY_FOLDERS):
        est = _estimate(truth, rng, drift=(0.02, 0.005, 0.01)[j])
        d = folder / name
        d.mkdir()
        _tum_csv(d / "estimate.csv", est)
        _tum_csv(d / "ground_truth.csv", truth)
        _pose_bag(d / "ros1.bag", {"/estimate": est, GT_TOPIC: truth}, ros_version=1)
        _pose_bag(d / "ros2.bag", {"/estimate": est, GT_TOPIC: truth}, ros_version=2, storage="mcap")


def _sensor_bags(folder: Path, seq, rig: Calibration, spec: ArchiveSpec, t0_ns: int, progress) -> None:
    from rosbags.rosbag1 import Writer

    from vio_gym.data.rosbag.messages import IMAGE, IMU, MessageFactory

    fac = MessageFactory(1)
    n = len(seq)
    bounds = np.linspace(0, n, spec.splits + 1).round().astype(int)
    imu = seq.imu
    imu_ns = t0_ns + np.round(imu[:, 0] * 1e9).astype(np.int64)
    frame_ns = t0_ns + np.round(seq.frame_times * 1e9).astype(np.int64)
    j = 0
    for part in range(spec.splits):
        lo, hi = bounds[part], bounds[part + 1]
        path = folder / f"alphasense_{folder.name}_{part}.bag"
        with Writer(path) as w:
            cams = [w.add_connection(c.name, IMAGE, typestore=fac.typestore) for c in rig.cameras]
            c_imu = w.add_connection(IMU_TOPIC, IMU, typestore=fac.typestore)
            def imu_until(stop_ns: float, writer=w, conn=c_imu) -> None:
                nonlocal j
                while j < len(imu) and imu_ns[j] <= stop_ns:
                    writer.write(conn, int(imu_ns[j]), fac.serialize(fac.imu(imu[j], int(imu_ns[j]), "imu"), IMU))
                    j += 1

            for i in range(lo, hi):
                imu_until(frame_ns[i])
                for c, (conn, cam) in enumerate(zip(cams, rig.cameras)):
                    img = seq.render_view(i, cam, c)
                    msg = fac.image(img, int(frame_ns[i]), f"cam{c}_sensor_frame")
                    w.write(conn, int(frame_ns[i]) + c, fac.serialize(msg, IMAGE))
                if progress is not None and (i % 20 == 0 or i == n - 1):
                    progress(f"{folder.name}: frame {i + 1}/{n}")
            if part == spec.splits - 1:
                imu_until(np.inf)


def _lidar_bag(path: Path, stamps_ns: np.ndarray, seed: int) -> None:
    from rosbags.rosbag1 import Writer

    from vio_gym.data.rosbag.messages import MessageFactory

    fac = MessageFactory(1)
    rng = np.random.default_rng([seed, 78])
    with Writer(path) as w:
        conn = w.add_connection(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2", typestore=fac.typestore)
        for ns in stamps_ns.tolist():
            ang = rng.uniform(0, 2 * np.pi, 64)
            pts = np.column_stack([2.0 * np.cos(ang), 2.0 * np.sin(ang), rng.uniform(-0.5, 1.5, 64)])
            w.write(conn, ns, fac.serialize(fac.point_cloud(pts, ns, "velodyne"), "sensor_msgs/msg/PointCloud2"))


def _pose_bag(path: Path, topics: dict[str, Trajectory], *, ros_version: int, storage: str = "mcap") -> None:
    from vio_gym.data.export import open_bag_writer
    from vio_gym.data.rosbag.messages import MessageFactory

    fac = MessageFactory(ros_version)
    kind = "geometry_msgs/msg/PoseStamped"
    w = open_bag_writer(path, ros_version, storage, None)
    with w:
        for name, tr in topics.items():
            conn = w.add_connection(name, kind, typestore=fac.typestore)
            p, q = pq_from_T(tr.T)
            for ns, pi, qi in zip(tr.stamps_ns.tolist(), p, q):
                w.write(conn, ns, fac.serialize(fac.pose(pi, qi, ns, "darpa"), kind))


def _tum_csv(path: Path, tr: Trajectory) -> None:
    """The archive's CSV: TUM layout (ts x y z q_x q_y q_z q_w), comma-separated, seconds."""
    p, q = pq_from_T(tr.T)
    lines = ["#timestamp,x,y,z,q_x,q_y,q_z,q_w"]
    for ns, pi, qi in zip(tr.stamps_ns.tolist(), p, q):
        sec = f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"
        lines.append(",".join([sec] + [repr(float(v)) for v in (*pi, *qi)]))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _estimate(truth: Trajectory, rng: np.random.Generator, drift: float) -> Trajectory:
    """A SLAM estimate of ``truth``: a slow random-walk drift of ``drift`` m per sqrt(s)."""
    dt = np.diff(truth.t, prepend=truth.t[0])
    walk = np.cumsum(rng.normal(0.0, drift, (len(truth), 3)) * np.sqrt(dt)[:, None], axis=0)
    T = truth.T.copy()
    T[:, :3, 3] += walk
    return Trajectory(truth.t, T, truth.ns)


def print_progress(line: str) -> None:
    print(f"\r{line}", end="", file=sys.stderr, flush=True)
