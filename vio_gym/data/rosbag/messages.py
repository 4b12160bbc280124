"""ROS message <-> numpy: the one place that knows the fields of the messages we read and write.

Decoding turns ``sensor_msgs/Image`` (mono8, mono16, bgr8, rgb8, bgra8, rgba8) and
``sensor_msgs/CompressedImage`` (png, jpeg) into uint8 gray images, ``sensor_msgs/Imu``
into rows ``[t, wx, wy, wz, ax, ay, az]`` and pose messages (PoseStamped,
PoseWithCovarianceStamped, Odometry, TransformStamped) into ``(t, p, q_xyzw)``.
Encoding builds the same messages for the exporters. Times: float64 seconds in numpy,
``sec``/``nanosec`` in messages, converted through int64 nanoseconds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vio_gym.errors import BagError

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMU = "sensor_msgs/msg/Imu"
POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/TransformStamped",
    "tf2_msgs/msg/TFMessage",
    "tf/msg/tfMessage",
)
IMAGE_TYPES = (IMAGE, COMPRESSED)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")

_MONO8 = {"mono8", "8uc1"}
_MONO16 = {"mono16", "16uc1"}
_COLOR = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "8uc3": 3}
SUPPORTED_ENCODINGS = sorted(_MONO8 | _MONO16 | set(_COLOR))


def to_ns(t: float) -> int:
    """Seconds -> integer nanoseconds (rounded)."""
    return int(round(float(t) * 1e9))


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_seconds(stamp: Any) -> float:
    """A ``builtin_interfaces/Time`` as float64 seconds: ``ns / 1e9``, the conversion every
    nanosecond source uses (so a stamp read from a bag and from a CSV is the same float)."""
    return stamp_ns(stamp) / 1e9


#: Bit depths 16-bit camera data is read as: the smallest that holds its largest value.
MONO16_DEPTHS = (8, 10, 12, 14, 16)
#: Frames per camera whose largest value decides the bit depth of 16-bit data.
MONO16_PROBE_FRAMES = 10


def mono16_depth(peak: int) -> tuple[int, int]:
    """``(bits, shift)`` for 16-bit data whose largest value is ``peak``: the smallest of
    :data:`MONO16_DEPTHS` that holds it (a 12-bit sensor's 0..4095 is 12 bits, shift 4)."""
    bits = next(b for b in MONO16_DEPTHS if int(peak) < (1 << b))
    return bits, bits - 8


def mono16_note(peak: int, frames: int, how: str) -> str:
    """The warning that says which bit depth 16-bit data was read with, and how to say otherwise."""
    bits, shift = mono16_depth(peak)
    return (f"16-bit images with no declared bit depth: the largest value in the first {frames} "
            f"frame(s) is {int(peak)}, so {bits}-bit data is assumed (>> {shift} to 8 bit; pass "
            f"{how} to say otherwise)")


def check_shift(value: Any, *, error: type = BagError, file: Any = None) -> int | None:
    """``mono16_shift`` as an int in 0..8 (None: detect the bit depth from the data)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) <= 8:
        raise error(f"must be an integer 0..8 (bits dropped from 16-bit data), got {value!r}",
                    file=file, field="mono16_shift")
    return int(value)


def _to_gray8(img: np.ndarray, *, color: str, mono16_shift: int | None) -> np.ndarray:
    import cv2

    if img.dtype == np.uint16:
        img = np.clip(img >> (8 if mono16_shift is None else mono16_shift), 0, 255).astype(np.uint8)
    if img.ndim == 3:
        code = {
            ("bgr", 3): cv2.COLOR_BGR2GRAY,
            ("rgb", 3): cv2.COLOR_RGB2GRAY,
            ("bgr", 4): cv2.COLOR_BGRA2GRAY,
            ("rgb", 4): cv2.COLOR_RGBA2GRAY,
        }[(color, img.shape[2])]
        img = cv2.cvtColor(np.ascontiguousarray(img), code)
    return img


def decode_image(
    msg: Any, msgtype: str, *, topic: str, file: str | None = None, mono16_shift: int | None = 8
) -> np.ndarray:
    """An Image or CompressedImage message as a uint8 (H, W) gray image.

    mono8 comes back as a read-only view of the message buffer; everything else is a new
    array. 16-bit data is scaled by ``>> mono16_shift`` (8 keeps the high byte; the bag
    source detects the bit depth with :func:`image_peak` and :func:`mono16_depth`).
    Raises :class:`BagError` naming the topic for an unsupported encoding or bad data.
    """
    if msgtype == COMPRESSED:
        return _decode_compressed(msg, topic=topic, file=file, mono16_shift=mono16_shift)
    enc = str(msg.encoding).lower()
    if enc in _MONO8:
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        try:
            return msg.data.reshape(h, step)[:, :w]
        except ValueError as exc:
            raise _misfit(msg, enc, exc, topic, file) from None
    raw = _raw_image(msg, topic=topic, file=file)
    return _to_gray8(raw, color="rgb" if enc.startswith("rgb") else "bgr", mono16_shift=mono16_shift)


def image_peak(msg: Any, msgtype: str, *, topic: str, file: str | None = None) -> int | None:
    """The largest value of a 16-bit image message (None for 8-bit data)."""
    if msgtype == COMPRESSED:
        img = _imdecode(msg, topic=topic, file=file)
    else:
        if str(msg.encoding).lower() not in _MONO16:
            return None
        img = _raw_image(msg, topic=topic, file=file)
    return int(img.max(initial=0)) if img.dtype == np.uint16 else None


def _misfit(msg: Any, enc: str, exc: Exception, topic: str, file: str | None) -> BagError:
    return BagError(
        f"image data of {msg.data.size} bytes does not fit height={int(msg.height)} width={int(msg.width)} "
        f"step={int(msg.step)} encoding={enc!r} ({exc})",
        file=file, field=f"{topic}.data",
    )


def _raw_image(msg: Any, *, topic: str, file: str | None) -> np.ndarray:
    """An Image message's pixels as stored (uint16 for mono16, (H, W, C) uint8 for colour)."""
    enc = str(msg.encoding).lower()
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = msg.data
    try:
        if enc in _MONO8:
            return data.reshape(h, step)[:, :w]
        if enc in _MONO16:
            dt = ">u2" if msg.is_bigendian else "<u2"
            return np.frombuffer(data, dtype=dt).reshape(h, step // 2)[:, :w].astype(np.uint16)
        if enc in _COLOR:
            ch = _COLOR[enc]
            return data.reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    except ValueError as exc:
        raise _misfit(msg, enc, exc, topic, file) from None
    raise BagError(
        f"unsupported image encoding {msg.encoding!r}; supported: {', '.join(SUPPORTED_ENCODINGS)}",
        file=file, field=f"{topic}.encoding",
    )


def _decode_compressed(msg: Any, *, topic: str, file: str | None, mono16_shift: int | None) -> np.ndarray:
    # cv2.imdecode returns colour data in BGR order whatever the format string says
    return _to_gray8(_imdecode(msg, topic=topic, file=file), color="bgr", mono16_shift=mono16_shift)


def _imdecode(msg: Any, *, topic: str, file: str | None) -> np.ndarray:
    import cv2

    fmt = str(msg.format).lower()
    if "compresseddepth" in fmt or not any(k in fmt for k in ("png", "jpeg", "jpg")):
        raise BagError(
            f"unsupported CompressedImage format {msg.format!r} (supported: png, jpeg)",
            file=file, field=f"{topic}.format",
        )
    img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BagError(f"cannot decode {msg.format!r} image data", file=file, field=f"{topic}.data")
    return img


def imu_row(msg: Any) -> tuple[float, float, float, float, float, float, float]:
    """``(t, wx, wy, wz, ax, ay, az)`` of a ``sensor_msgs/Imu`` (t from ``header.stamp``)."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return (stamp_seconds(msg.header.stamp), w.x, w.y, w.z, a.x, a.y, a.z)


def pose_of(msg: Any, msgtype: str, *, frames: tuple[str | None, str | None] | None = None
            ) -> list[tuple[int, tuple, tuple]]:
    """Poses ``(t_ns, (x, y, z), (qx, qy, qz, qw))`` in a pose-like message (``header.stamp``).

    A TF message may hold several transforms: ``frames = (parent, child)`` picks one
    (either may be None: any); without it every transform is returned.
    """
    if msgtype in TF_TYPES:
        out = []
        for tr in msg.transforms:
            if frames is not None and (
                (frames[0] is not None and tr.header.frame_id.lstrip("/") != frames[0].lstrip("/"))
                or (frames[1] is not None and tr.child_frame_id.lstrip("/") != frames[1].lstrip("/"))
            ):
                continue
            out.extend(pose_of(tr, "geometry_msgs/msg/TransformStamped"))
        return out
    t = stamp_ns(msg.header.stamp)
    if msgtype == "geometry_msgs/msg/TransformStamped":
        p, q = msg.transform.translation, msg.transform.rotation
    elif msgtype == "geometry_msgs/msg/PoseStamped":
        p, q = msg.pose.position, msg.pose.orientation
    else:  # PoseWithCovarianceStamped, Odometry
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return [(t, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))]


# -- encoding (exporters) -------------------------------------------------------------
class MessageFactory:
    """Builds and serialises messages for one typestore (ROS 1 or ROS 2)."""

    def __init__(self, ros_version: int) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros_version = ros_version
        self.typestore = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
        types = self.typestore.types
        self._Time = types["builtin_interfaces/msg/Time"]
        self._Header = types["std_msgs/msg/Header"]
        self._Image = types[IMAGE]
        self._Compressed = types[COMPRESSED]
        self._Imu = types[IMU]
        self._Vec = types["geometry_msgs/msg/Vector3"]
        self._Quat = types["geometry_msgs/msg/Quaternion"]
        self._Point = types["geometry_msgs/msg/Point"]
        self._Pose = types["geometry_msgs/msg/Pose"]
        self._PoseStamped = types["geometry_msgs/msg/PoseStamped"]
        self._seq = 0

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros_version == 1:
            return self.typestore.serialize_ros1(msg, msgtype)
        return self.typestore.serialize_cdr(msg, msgtype)

    def header(self, t_ns: int, frame_id: str) -> Any:
        stamp = self._Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))
        if self.ros_version == 1:
            self._seq += 1
            return self._Header(seq=self._seq, stamp=stamp, frame_id=frame_id)
        return self._Header(stamp=stamp, frame_id=frame_id)

    def image(self, img: np.ndarray, t_ns: int, frame_id: str) -> Any:
        img = np.ascontiguousarray(img, dtype=np.uint8)
        h, w = img.shape
        return self._Image(
            header=self.header(t_ns, frame_id), height=h, width=w, encoding="mono8",
            is_bigendian=0, step=w, data=img.reshape(-1),
        )

    def compressed(self, img: np.ndarray, t_ns: int, frame_id: str, fmt: str, quality: int = 95) -> Any:
        import cv2

        ext, params = (".png", []) if fmt == "png" else (".jpg", [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        ok, buf = cv2.imencode(ext, np.ascontiguousarray(img, dtype=np.uint8), params)
        if not ok:  # pragma: no cover - cv2 encodes any uint8 image
            raise BagError(f"cannot encode image as {fmt}")
        return self._Compressed(
            header=self.header(t_ns, frame_id),
            format=f"mono8; {'png' if fmt == 'png' else 'jpeg'} compressed mono8",
            data=buf.reshape(-1),
        )

    def imu(self, row: np.ndarray, t_ns: int, frame_id: str) -> Any:
        cov = np.zeros(9)
        unknown = np.zeros(9)
        unknown[0] = -1.0  # REP 145: orientation not provided
        return self._Imu(
            header=self.header(t_ns, frame_id),
            orientation=self._Quat(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=unknown,
            angular_velocity=self._Vec(x=float(row[1]), y=float(row[2]), z=float(row[3])),
            angular_velocity_covariance=cov,
            linear_acceleration=self._Vec(x=float(row[4]), y=float(row[5]), z=float(row[6])),
            linear_acceleration_covariance=cov.copy(),
        )

    def pose(self, p: np.ndarray, q_xyzw: np.ndarray, t_ns: int, frame_id: str) -> Any:
        return self._PoseStamped(
            header=self.header(t_ns, frame_id),
            pose=self._Pose(
                position=self._Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=self._Quat(x=float(q_xyzw[0]), y=float(q_xyzw[1]), z=float(q_xyzw[2]), w=float(q_xyzw[3])),
            ),
        )

    def point_cloud(self, points: np.ndarray, t_ns: int, frame_id: str) -> Any:
        """A ``sensor_msgs/PointCloud2`` of (N, 3) points: fields x, y, z as float32."""
        types = self.typestore.types
        field = types["sensor_msgs/msg/PointField"]
        pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
        fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("xyz")]  # 7: FLOAT32
        return types["sensor_msgs/msg/PointCloud2"](
            header=self.header(t_ns, frame_id), height=1, width=len(pts), fields=fields, is_bigendian=False,
            point_step=12, row_step=12 * len(pts), data=pts.view(np.uint8).reshape(-1), is_dense=True)
