"""Small recordings for the data tests: an in-memory sequence and hand-written bags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.memory import ArraySequence
from vio_gym.data.rosbag.messages import MessageFactory
from vio_gym.geometry import make_T
from vio_gym.trajectory import Trajectory

W, H = 64, 48
FRAME_NS = 50_000_000  # 20 Hz
IMU_NS = 5_000_000  # 200 Hz
T0_NS = 1_600_000_000 * 1_000_000_000  # a plausible ROS epoch time


def calibration(width: int = W, height: int = H) -> Calibration:
    cam0 = CameraCalibration(width, height, (50.0, 51.0, 32.5, 23.5), "radtan", (-0.1, 0.01, 1e-4, -2e-4),
                             T_B_C=make_T(Rotation.from_euler("xyz", [-90, 0, -90], degrees=True), [0.05, 0.02, 0.0]),
                             name="cam0")
    cam1 = cam0.replace(T_B_C=cam0.T_B_C @ make_T(np.eye(3), [0.11, 0.0, 0.0]), name="cam1")
    return Calibration(cameras=(cam0, cam1), imu=ImuCalibration(rate=200.0),
                       T_B_G=make_T(Rotation.from_rotvec([0, 0, 0.3]), [0.1, 0.0, -0.2]))


def tiny_sequence(n: int = 12, seed: int = 0, t0_ns: int = T0_NS) -> ArraySequence:
    """Random images, random IMU, a smooth ground truth; all times whole nanoseconds."""
    rng = np.random.default_rng(seed)
    ft = (t0_ns + np.arange(n) * FRAME_NS) / 1e9
    frames = rng.integers(0, 256, (n, 2, H, W), dtype=np.uint8)
    ti = (t0_ns - 20 * IMU_NS + np.arange(n * 10 + 30) * IMU_NS) / 1e9
    imu = np.c_[ti, rng.normal(size=(len(ti), 6))]
    tg = (t0_ns - 3 * 7_000_000 + np.arange(n * 8) * 7_000_000) / 1e9
    k = np.arange(len(tg))
    T = np.stack([make_T(Rotation.from_rotvec([0.01 * i, -0.02 * i, 0.05 * i]), [0.03 * i, np.sin(i / 5), 0.1])
                  for i in k])
    gt = Trajectory(tg, T)
    return ArraySequence(ft, frames, imu, calibration(), gt, id="memory/tiny")


def write_raw_bag(path: Path, messages: list[tuple[str, str, int, object]], ros_version: int = 1) -> Path:
    """Write ``(topic, msgtype, record_ns, msg)`` messages with rosbags (a bag we control exactly)."""
    fac = MessageFactory(ros_version)
    if ros_version == 1:
        from rosbags.rosbag1 import Writer

        w = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    conns = {}
    with w:
        for topic, mt, ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mt, typestore=fac.typestore)
            w.write(conns[topic], ns, fac.serialize(msg, mt))
    return path


def image_msg(fac: MessageFactory, img: np.ndarray, ns: int, encoding: str = "mono8", bigendian: bool = False):
    """An Image message with any encoding (data laid out as ROS does)."""
    img = np.ascontiguousarray(img)
    h, w = img.shape[:2]
    data = img.astype(">u2" if bigendian else "<u2").view(np.uint8) if img.dtype == np.uint16 else img.view(np.uint8)
    step = data.reshape(h, -1).shape[1]
    return fac._Image(header=fac.header(ns, "cam"), height=h, width=w, encoding=encoding,
                      is_bigendian=int(bigendian), step=step, data=data.reshape(-1))


def stereo_messages(fac: MessageFactory, n: int = 6, *, encoding: str = "mono8", jitter_ns: int = 0,
                    imu_nan_at: int | None = None, backwards_at: int | None = None, size=(W, H),
                    topics=("/alphasense_driver_ros/cam0", "/alphasense_driver_ros/cam1", "/alphasense_driver_ros/imu")):
    """Messages of a small stereo recording, optionally with one defect."""
    rng = np.random.default_rng(1)
    out = []
    w, h = size
    for i in range(n):
        ns = T0_NS + i * FRAME_NS
        if backwards_at is not None and i == backwards_at:
            ns = T0_NS + (i - 2) * FRAME_NS
        for side, topic in enumerate(topics[:2]):
            stamp = ns + (jitter_ns if side == 1 else 0)
            if encoding == "mono16":
                img = rng.integers(0, 65536, (h, w), dtype=np.uint16)
            elif encoding in ("bgr8", "rgb8"):
                img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
            else:
                img = rng.integers(0, 256, (h, w), dtype=np.uint8)
            out.append((topic, "sensor_msgs/msg/Image", T0_NS + i * FRAME_NS + side, image_msg(fac, img, stamp, encoding)))
        for j in range(10):
            k = i * 10 + j
            row = np.r_[0.0, rng.normal(size=6)]
            if imu_nan_at is not None and k == imu_nan_at:
                row[5] = np.nan
            ins = T0_NS + k * IMU_NS - 40 * IMU_NS + 400 * IMU_NS // 10
            out.append((topics[2], "sensor_msgs/msg/Imu", ins, fac.imu(row, ins, "imu")))
    out.sort(key=lambda m: m[2])
    return out
