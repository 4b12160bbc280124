"""Writing sequences out: EuRoC/ASL folders and ROS 1 / ROS 2 bags.

External estimators (OpenVINS, SchurVINS, AirSLAM, ORB-SLAM3 binaries) read EuRoC folders
or bags, so anything vio_gym can step — a :class:`Sequence`, or the perturbed measurement
stream an environment produces — can be written in those layouts.

The source is either a :class:`Sequence` (all its frames and all its IMU rows) or an
iterable of :class:`Frame` (one stereo pair plus the IMU samples since the previous
frame: exactly a VioEnv observation, see :meth:`Frame.from_observation`), then with
``calibration=`` (and optionally ``ground_truth=``) given.

Files are written into a temporary sibling and renamed into place at the end: a crash
leaves no half-written output, and an existing target is never overwritten.
Times are written as int64 nanoseconds: a sequence's own (``frame_stamps_ns``,
``imu_stamps_ns``, ``Trajectory.stamps_ns`` — the file's stamps for EuRoC folders and
bags), ``round(t * 1e9)`` for a frame stream. A monocular sequence (one camera in its
calibration) is written with cam0 only.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.data.rosbag.messages import MessageFactory, to_ns
from vio_gym.data.rosbag.topics import TopicMap
from vio_gym.data.sequence import Sequence
from vio_gym.errors import SequenceError
from vio_gym.geometry import pq_from_T
from vio_gym.trajectory import Trajectory


@dataclass(frozen=True)
class Frame:
    """One step of a measurement stream.

    Args:
        t: frame time (s).
        cam0, cam1: uint8 (H, W) images.
        imu: (n, 7) IMU rows with times in (t_previous_frame, t].
    """

    t: float
    cam0: np.ndarray
    cam1: np.ndarray
    imu: np.ndarray

    @classmethod
    def from_observation(cls, obs: Mapping[str, Any]) -> Frame:
        """From a VioEnv observation dict (``cam0, cam1, imu, t``)."""
        return cls(float(np.asarray(obs["t"])), np.asarray(obs["cam0"]), np.asarray(obs["cam1"]),
                   np.asarray(obs["imu"], dtype=np.float64).reshape(-1, 7))


def frames_of(seq: Sequence) -> Iterator[Frame]:
    """A sequence as a stream: the first frame carries every IMU row up to its time."""
    ft = seq.frame_times
    prev = -np.inf
    for i, t in enumerate(ft):
        cam0, cam1 = seq.images(i)
        yield Frame(float(t), cam0, cam1, seq.imu_between(prev, float(t)))
        prev = float(t)


def _events(source: Sequence | Iterable[Frame]) -> Iterator[tuple[str, int, Any]]:
    """Time-ordered ``("imu", ns, row)`` and ``("frame", ns, (cam0, cam1))`` events."""
    if isinstance(source, Sequence):
        imu = source.imu
        imu_ns = source.imu_stamps_ns.tolist()
        j = 0
        for i, (t, ns) in enumerate(zip(source.frame_times, source.frame_stamps_ns.tolist())):
            while j < len(imu) and imu[j, 0] <= t:
                yield "imu", imu_ns[j], imu[j]
                j += 1
            yield "frame", ns, source.images(i)
        for k in range(j, len(imu)):
            yield "imu", imu_ns[k], imu[k]
        return
    for fr in source:
        for row in np.asarray(fr.imu, dtype=np.float64).reshape(-1, 7):
            yield "imu", to_ns(row[0]), row
        yield "frame", to_ns(fr.t), (fr.cam0, fr.cam1)


def _meta(source: Any, calibration: Calibration | None, ground_truth: Trajectory | None):
    if isinstance(source, Sequence):
        return calibration or source.calibration, source.ground_truth if ground_truth is None else ground_truth, source.id
    if calibration is None:
        raise SequenceError("exporting a frame stream needs calibration=", field="calibration")
    return calibration, ground_truth if ground_truth is not None else Trajectory.empty(), None


class _Staged:
    """A temporary sibling of ``target`` renamed into place on success."""

    def __init__(self, target: Path) -> None:
        self.target = target
        if target.exists() or target.is_symlink():
            raise SequenceError("exists already, not overwriting", file=target)
        target.parent.mkdir(parents=True, exist_ok=True)
        self.dir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))

    def path(self, name: str | None = None) -> Path:
        return self.dir / (name or self.target.name)

    def publish(self, *names: str) -> None:
        for name in names:  # every one checked before any is moved: nothing is replaced
            dst = self.target.with_name(name)
            if dst.exists() or dst.is_symlink():
                raise SequenceError("exists already, not overwriting", file=dst)
        for name in names:
            (self.dir / name).rename(self.target.with_name(name))
        shutil.rmtree(self.dir, ignore_errors=True)

    def discard(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


# -- bags --------------------------------------------------------------------------------
def export_bag(
    source: Sequence | Iterable[Frame],
    path: str | PathLike[str],
    *,
    ros_version: int = 1,
    storage: str = "mcap",
    topics: TopicMap | Mapping[str, Any] | str = "cerberus",
    image_format: str = "raw",
    jpeg_quality: int = 95,
    compression: str | None = None,
    ground_truth_topic: str | None = "/ground_truth",
    calibration: Calibration | None = None,
    ground_truth: Trajectory | None = None,
    frame_ids: Mapping[str, str] | None = None,
    sidecar: bool = True,
) -> Path:
    """Write ``source`` as a ROS 1 bag file or a ROS 2 bag folder.

    Args:
        path: ``.bag`` file (ROS 1) or bag folder (ROS 2).
        ros_version: 1 or 2.
        storage: ROS 2 storage plugin, ``mcap`` or ``sqlite3``.
        topics: topic map or preset; image topics get ``/compressed`` appended for
            compressed formats (the image_transport convention).
        image_format: ``raw`` (mono8 Image), ``png`` or ``jpeg`` (CompressedImage).
        compression: ROS 1 chunk compression ``lz4`` or ``bz2``.
        ground_truth_topic: PoseStamped topic for the ground truth (None: not written).
        sidecar: write ``<bag>.vio_gym.yaml`` (calibration, topics, id) beside the bag so
            ``bag:PATH`` opens it with no options.
    Returns the bag path.
    """
    if ros_version not in (1, 2):
        raise SequenceError(f"ros_version must be 1 or 2, got {ros_version!r}", field="ros_version")
    if image_format not in ("raw", "png", "jpeg"):
        raise SequenceError(f"image_format must be raw, png or jpeg, got {image_format!r}", field="image_format")
    tm = TopicMap.from_any(topics)
    cal, gt, seq_id = _meta(source, calibration, ground_truth)
    suffix = "" if image_format == "raw" else "/compressed"
    stereo = tm.cam1 is not None and len(cal.cameras) >= 2  # never cam0's images as cam1
    cam_topics = [tm.cam0 + suffix, (tm.cam1 + suffix) if stereo else None]
    gt_topic = ground_truth_topic if len(gt) else None
    fid = {"cam0": "cam0", "cam1": "cam1", "imu": "imu", "world": "world"} | dict(frame_ids or {})
    target = Path(path)
    stage = _Staged(target)
    try:
        fac = MessageFactory(ros_version)
        writer = open_bag_writer(stage.path(), ros_version, storage, compression)
        with writer:
            img_type = "sensor_msgs/msg/Image" if image_format == "raw" else "sensor_msgs/msg/CompressedImage"
            c_cam = [writer.add_connection(t, img_type, typestore=fac.typestore) if t else None for t in cam_topics]
            c_imu = writer.add_connection(tm.imu, "sensor_msgs/msg/Imu", typestore=fac.typestore)
            c_gt = writer.add_connection(gt_topic, "geometry_msgs/msg/PoseStamped", typestore=fac.typestore) if gt_topic else None
            gt_i = 0
            gt_ns = gt.stamps_ns.tolist() if gt_topic else []
            gt_p, gt_q = pq_from_T(gt.T) if gt_topic else (None, None)
            last_ns = -1
            for kind, ns, payload in _events(source):
                while c_gt is not None and gt_i < len(gt_ns) and gt_ns[gt_i] <= ns:
                    msg = fac.pose(gt_p[gt_i], gt_q[gt_i], gt_ns[gt_i], fid["world"])
                    writer.write(c_gt, max(gt_ns[gt_i], 0), fac.serialize(msg, "geometry_msgs/msg/PoseStamped"))
                    gt_i += 1
                if kind == "imu":
                    msg = fac.imu(payload, ns, fid["imu"])
                    writer.write(c_imu, max(ns, 0), fac.serialize(msg, "sensor_msgs/msg/Imu"))
                else:
                    for side, img in enumerate(payload):
                        if c_cam[side] is None:
                            continue
                        frame_id = fid[f"cam{side}"]
                        msg = (fac.image(img, ns, frame_id) if image_format == "raw"
                               else fac.compressed(img, ns, frame_id, image_format, jpeg_quality))
                        writer.write(c_cam[side], max(ns, 0), fac.serialize(msg, img_type))
                last_ns = ns
            while c_gt is not None and gt_i < len(gt_ns):
                msg = fac.pose(gt_p[gt_i], gt_q[gt_i], gt_ns[gt_i], fid["world"])
                writer.write(c_gt, max(gt_ns[gt_i], last_ns, 0), fac.serialize(msg, "geometry_msgs/msg/PoseStamped"))
                gt_i += 1
        names = [target.name]
        if sidecar:
            from vio_gym.data.rosbag.source import SIDECAR_SUFFIX

            _write_sidecar(stage.path(target.name + SIDECAR_SUFFIX), cal, TopicMap(
                cam0=tm.cam0, cam1=tm.cam1 if stereo else None, imu=tm.imu, ground_truth=gt_topic), seq_id)
            names.append(target.name + SIDECAR_SUFFIX)
        stage.publish(*names)
    except BaseException:
        stage.discard()
        raise
    return target


def open_bag_writer(path: Path, ros_version: int, storage: str, compression: str | None) -> Any:
    """An unopened rosbags writer: ROS 1 (optionally lz4/bz2 chunks) or ROS 2 (mcap/sqlite3)."""
    if ros_version == 1:
        from rosbags.rosbag1 import Writer

        w = Writer(path)
        if compression:
            fmt = {"lz4": Writer.CompressionFormat.LZ4, "bz2": Writer.CompressionFormat.BZ2}.get(compression)
            if fmt is None:
                raise SequenceError(f"ROS 1 compression must be lz4 or bz2, got {compression!r}", field="compression")
            w.set_compression(fmt)
        return w
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
    if storage not in plugins:
        raise SequenceError(f"ROS 2 storage must be mcap or sqlite3, got {storage!r}", field="storage")
    if compression:
        raise SequenceError("compression is only supported for ROS 1 bags here", field="compression")
    return Writer(path, version=9, storage_plugin=plugins[storage])


def _write_sidecar(path: Path, cal: Calibration, tm: TopicMap, seq_id: str | None) -> None:
    import yaml

    from vio_gym.atomic import atomic_write

    d: dict[str, Any] = {"topics": tm.to_dict(), "calibration": cal.to_dict()}
    if seq_id:
        d["id"] = seq_id
    atomic_write(path, yaml.safe_dump(d, sort_keys=False))


# -- EuRoC ---------------------------------------------------------------------------------
_IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
               "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")


def _matrix_block(T: np.ndarray) -> dict[str, Any]:
    return {"cols": 4, "rows": 4, "data": [float(x) for x in np.asarray(T).reshape(-1)]}


def export_euroc(
    source: Sequence | Iterable[Frame],
    folder: str | PathLike[str],
    *,
    calibration: Calibration | None = None,
    ground_truth: Trajectory | None = None,
) -> Path:
    """Write ``source`` as an EuRoC/ASL folder (``folder/mav0/...``); returns ``folder``.

    Images are PNG (lossless), IMU and ground truth are CSV with exact float text,
    ``sensor.yaml`` files hold intrinsics, distortion, ``T_BS`` (= ``T_B_C``) and the IMU
    noise; the ground truth's ``sensor.yaml`` holds ``T_BS`` = ``T_B_G``.
    """
    import cv2
    import yaml

    from vio_gym.data.groundtruth import euroc_groundtruth_csv

    cal, gt, _ = _meta(source, calibration, ground_truth)
    target = Path(folder)
    stage = _Staged(target)
    try:
        mav = stage.path() / "mav0"
        ncam = min(2, len(cal.cameras))
        cam_rows: list[list[str]] = [[], []]
        imu_lines = [_IMU_HEADER]
        for i in range(ncam):
            (mav / f"cam{i}" / "data").mkdir(parents=True)
        (mav / "imu0").mkdir(parents=True)
        last_t = None
        for kind, ns, payload in _events(source):
            t = ns
            if kind == "imu":
                imu_lines.append(f"{ns}," + ",".join(repr(float(v)) for v in payload[1:7]))
                continue
            for side in range(ncam):
                name = f"{ns}.png"
                ok = cv2.imwrite(str(mav / f"cam{side}" / "data" / name), np.ascontiguousarray(payload[side]))
                if not ok:
                    raise SequenceError("cannot write image", file=mav / f"cam{side}" / "data" / name)
                cam_rows[side].append(f"{ns},{name}")
            last_t = t
        if last_t is None:
            raise SequenceError("nothing to export: the source has no frames")
        rate = _rate(source)
        for side in range(ncam):
            c = cal.cameras[side]
            (mav / f"cam{side}" / "data.csv").write_text("#timestamp [ns],filename\n" + "\n".join(cam_rows[side]) + "\n")
            (mav / f"cam{side}" / "sensor.yaml").write_text(yaml.safe_dump({
                "sensor_type": "camera", "comment": f"vio_gym export of {c.name}",
                "T_BS": _matrix_block(c.T_B_C), "rate_hz": rate,
                "resolution": [c.width, c.height], "camera_model": "pinhole",
                "intrinsics": list(c.intrinsics),
                "distortion_model": {"radtan": "radial-tangential", "none": "radial-tangential"}.get(
                    c.distortion_model, c.distortion_model),
                "distortion_coefficients": list(c.distortion) or [0.0, 0.0, 0.0, 0.0],
            }, sort_keys=False))
        (mav / "imu0" / "data.csv").write_text("\n".join(imu_lines) + "\n")
        imu = cal.imu
        (mav / "imu0" / "sensor.yaml").write_text(yaml.safe_dump({
            "sensor_type": "imu", "comment": "vio_gym export", "T_BS": _matrix_block(np.eye(4)),
            "rate_hz": imu.rate, "gyroscope_noise_density": imu.gyro_noise_density,
            "gyroscope_random_walk": imu.gyro_random_walk,
            "accelerometer_noise_density": imu.accel_noise_density,
            "accelerometer_random_walk": imu.accel_random_walk,
        }, sort_keys=False))
        if len(gt):
            g = mav / "state_groundtruth_estimate0"
            g.mkdir()
            (g / "data.csv").write_text(euroc_groundtruth_csv(gt))
            (g / "sensor.yaml").write_text(yaml.safe_dump({
                "sensor_type": "visual-inertial", "comment": "vio_gym export; T_BS is T_B_G",
                "T_BS": _matrix_block(cal.T_B_G)}, sort_keys=False))
        if cal.time_offset:
            (mav / "vio_gym.yaml").write_text(yaml.safe_dump({"time_offset": cal.time_offset}))
        stage.publish(target.name)
    except BaseException:
        stage.discard()
        raise
    return target


def _rate(source: Any) -> float:
    if isinstance(source, Sequence) and len(source) > 1:
        return float(round((len(source) - 1) / source.duration, 6))
    return 20.0
