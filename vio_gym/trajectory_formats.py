"""Trajectory files: TUM, EuRoC CSV, KITTI and ROS bag topics, with format detection.

- TUM: ``t x y z qx qy qz qw`` (s), whitespace separated, ``#`` comments
  (:meth:`vio_gym.trajectory.Trajectory.from_tum`). Stamps above 1e14 are taken as
  nanoseconds (ORB-SLAM3's ``SaveTrajectoryEuRoC`` writes that layout).
- EuRoC CSV: comma separated, ``#timestamp [ns], p x, p y, p z, q w, q x, q y, q z`` and
  optionally more columns (the ground truth's velocity and biases), which are ignored.
- KITTI: 12 numbers a line, the row-major 3x4 matrix [R | p]; no time: the poses get
  stamps 0, 1, 2, ... so two KITTI files pair by index.
- ROS bag topic ``BAG:TOPIC`` (or ``BAG:TOPIC:CHILD_FRAME`` for ``/tf``):
  ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped``,
  ``nav_msgs/Odometry`` or ``tf2_msgs/TFMessage`` (the transforms to ``CHILD_FRAME``),
  stamped by ``header.stamp``.

Every malformed file raises one :class:`~vio_gym.errors.TrajectoryError` naming the file
and the line.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

from vio_gym.errors import BagError, TrajectoryError
from vio_gym.geometry import T_from_pq, make_T, nearest_rotation
from vio_gym.trajectory import Trajectory

FORMATS = ("tum", "euroc", "kitti", "bag")
_NS_THRESHOLD = 1e14  # a stamp above this is nanoseconds (1e14 s is 3 million years)


def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrajectoryError("file not found", file=path) from None
    except (UnicodeDecodeError, IsADirectoryError) as exc:
        raise TrajectoryError(f"not a text trajectory file ({exc.__class__.__name__})",
                              file=path) from None
    out = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if s and not s.startswith("#"):
            out.append((lineno, s))
    return out


def split_bag_spec(spec: str) -> tuple[Path, str, str | None] | None:
    """``(bag, topic, child_frame)`` if ``spec`` is ``BAG:TOPIC[:CHILD]``, else None."""
    if Path(spec).exists():
        return None
    for k, ch in enumerate(spec):
        if ch != ":" or k == 0:
            continue
        left, rest = spec[:k], spec[k + 1:]
        if rest.startswith("/") and Path(left).exists():
            topic, _, child = rest.partition(":")
            return Path(left), topic, (child or None)
    return None


def detect_format(path: str | PathLike[str]) -> str:
    """``tum``, ``euroc``, ``kitti`` (from the first data line) or ``bag`` (BAG:TOPIC)."""
    spec = str(path)
    if split_bag_spec(spec) is not None:
        return "bag"
    p = Path(spec)
    if p.suffix in (".bag", ".mcap", ".db3") or (p.is_dir() and (p / "metadata.yaml").exists()):
        raise TrajectoryError("a bag needs a topic: give BAG:TOPIC", file=p)
    lines = _data_lines(p)
    if not lines:
        raise TrajectoryError("no poses in file", file=p)
    lineno, first = lines[0]
    if "," in first:
        return "euroc"
    n = len(first.split())
    if n == 8:
        return "tum"
    if n == 12:
        return "kitti"
    raise TrajectoryError(
        f"cannot tell the format from {n} columns (TUM has 8, KITTI 12, EuRoC CSV is "
        "comma separated)", file=p, line=lineno)


def _table(path: Path, lines: list[tuple[int, str]], sep: str | None, ncols: int,
           min_cols: bool = False) -> tuple[np.ndarray, list[int]]:
    rows, linenos = [], []
    for k, (lineno, s) in enumerate(lines):
        parts = [x.strip() for x in s.split(sep)] if sep else s.split()
        if (len(parts) < ncols) if min_cols else (len(parts) != ncols):
            want = f"at least {ncols}" if min_cols else f"{ncols}"
            raise TrajectoryError(f"expected {want} columns, got {len(parts)}",
                                  file=path, line=lineno)
        try:
            vals = [float(x) for x in parts[:ncols]]
        except ValueError:
            if k == 0:  # a header line without '#'
                continue
            raise TrajectoryError(f"not a number in {s!r}", file=path, line=lineno) from None
        if not np.all(np.isfinite(vals)):
            raise TrajectoryError("NaN or infinite value", file=path, line=lineno)
        rows.append(vals)
        linenos.append(lineno)
    if not rows:
        raise TrajectoryError("no poses in file", file=path)
    return np.array(rows), linenos


def _check_increasing(path: Path, t: np.ndarray, linenos: list[int]) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise TrajectoryError(
            f"timestamp {t[i]:.9f} does not increase (previous {t[i - 1]:.9f})",
            file=path, line=linenos[i])


def _check_quaternions(path: Path, q: np.ndarray, linenos: list[int]) -> None:
    bad = np.flatnonzero(np.linalg.norm(q, axis=1) < 1e-12)
    if bad.size:
        raise TrajectoryError("zero quaternion", file=path, line=linenos[int(bad[0])])


def _fast_table(path: Path, delimiter: str | None, ncols: int, min_cols: bool = False,
                skip_header: bool = False) -> np.ndarray | None:
    """The numbers of a clean file in one C pass, or None if anything looks wrong.

    Only a fast path: on None the caller re-reads line by line, which names the bad line.
    """
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(path, comments="#", delimiter=delimiter, ndmin=2,
                           skiprows=1 if skip_header else 0)
    except (ValueError, OSError):
        return None
    if a.shape[0] == 0 or (a.shape[1] < ncols if min_cols else a.shape[1] != ncols):
        return None
    a = a[:, :ncols]
    if not np.all(np.isfinite(a)):
        return None
    return a


def _has_text_header(path: Path) -> bool:
    """True if the file's first line is a header without '#' (starts with a letter)."""
    try:
        with open(path, encoding="utf-8") as fh:
            first = fh.readline().lstrip()
    except (OSError, UnicodeDecodeError):
        return False
    return first[:1].isalpha()


def read_tum(path: str | PathLike[str]) -> Trajectory:
    """TUM file (seconds; nanosecond stamps are detected and converted)."""
    a = _fast_table(Path(path), None, 8)
    if (a is not None and np.all(np.diff(a[:, 0]) > 0)
            and np.all(np.linalg.norm(a[:, 4:8], axis=1) >= 1e-12)):
        tr = Trajectory.from_pq(a[:, 0], a[:, 1:4], a[:, 4:8])
    else:
        tr = Trajectory.from_tum(path)  # names the offending line
    if len(tr) and tr.t[0] > _NS_THRESHOLD:
        tr = Trajectory(tr.t * 1e-9, tr.T)
    return tr


def read_euroc_csv(path: str | PathLike[str]) -> Trajectory:
    """EuRoC CSV: ns stamps, position, quaternion ``w x y z`` (extra columns ignored)."""
    p = Path(path)
    a = _fast_table(p, ",", 8, min_cols=True)
    if a is None and _has_text_header(p):
        a = _fast_table(p, ",", 8, min_cols=True, skip_header=True)
    if a is None or not np.all(np.diff(a[:, 0]) > 0) or np.any(
            np.linalg.norm(a[:, 4:8], axis=1) < 1e-12):
        a, linenos = _table(p, _data_lines(p), ",", 8, min_cols=True)
    else:
        linenos = []
    t = a[:, 0] * 1e-9
    _check_increasing(p, t, linenos)
    q_wxyz = a[:, 4:8]
    _check_quaternions(p, q_wxyz, linenos)
    return Trajectory(t, T_from_pq(a[:, 1:4], q_wxyz[:, [1, 2, 3, 0]]))


def read_kitti(path: str | PathLike[str]) -> Trajectory:
    """KITTI poses: 3x4 row-major per line; stamps are the pose indices 0, 1, 2, ...

    The rotation blocks (printed with few digits) are projected onto SO(3) by SVD.
    """
    p = Path(path)
    a = _fast_table(p, None, 12)
    if a is None or np.any(np.abs(np.linalg.det(a.reshape(-1, 3, 4)[:, :, :3]) - 1.0) > 0.1):
        a, linenos = _table(p, _data_lines(p), None, 12)
    else:
        linenos = []
    M = a.reshape(-1, 3, 4)
    R = nearest_rotation(M[:, :, :3])
    bad = np.flatnonzero(np.abs(np.linalg.det(M[:, :, :3]) - 1.0) > 0.1)
    if bad.size:
        raise TrajectoryError("rotation block is not a rotation (det far from 1)",
                              file=p, line=linenos[int(bad[0])])
    return Trajectory(np.arange(len(a), dtype=np.float64), make_T(R, M[:, :, 3]))


_POSE_TYPES = {
    "geometry_msgs/msg/PoseStamped": lambda m: (m.pose.position, m.pose.orientation),
    "geometry_msgs/msg/PoseWithCovarianceStamped":
        lambda m: (m.pose.pose.position, m.pose.pose.orientation),
    "nav_msgs/msg/Odometry": lambda m: (m.pose.pose.position, m.pose.pose.orientation),
    "geometry_msgs/msg/TransformStamped":
        lambda m: (m.transform.translation, m.transform.rotation),
}


def read_bag_topic(bag: str | PathLike[str], topic: str, child_frame: str | None = None
                   ) -> Trajectory:
    """Poses on ``topic`` of a ROS 1 bag / ROS 2 folder or .mcap, by ``header.stamp``.

    For ``tf2_msgs/TFMessage`` topics the transforms whose ``child_frame_id`` is
    ``child_frame`` are used (it may be omitted if only one child frame appears).
    Repeated stamps keep the first message.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(bag)
    store = Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.ROS2_HUMBLE
    stamps: list[float] = []
    xyz: list[tuple[float, float, float]] = []
    quat: list[tuple[float, float, float, float]] = []
    children: set[str] = set()
    try:
        with AnyReader([path], default_typestore=get_typestore(store)) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                have = sorted({c.topic for c in reader.connections})
                raise BagError(f"no topic {topic!r}; the bag has {have}", file=path,
                               field=topic)
            msgtype = conns[0].msgtype
            if msgtype not in _POSE_TYPES and msgtype != "tf2_msgs/msg/TFMessage":
                raise BagError(f"{msgtype} is not a pose type (PoseStamped, Odometry, "
                               "TransformStamped, TFMessage)", file=path, field=topic)
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.msgtype == "tf2_msgs/msg/TFMessage":
                    items = []
                    for tf in msg.transforms:
                        children.add(tf.child_frame_id)
                        if child_frame is None or tf.child_frame_id == child_frame:
                            items.append((tf.header.stamp, tf.transform.translation,
                                          tf.transform.rotation))
                else:
                    pos, ori = _POSE_TYPES[conn.msgtype](msg)
                    items = [(msg.header.stamp, pos, ori)]
                for st, pos, ori in items:
                    stamps.append(st.sec + st.nanosec * 1e-9)
                    xyz.append((pos.x, pos.y, pos.z))
                    quat.append((ori.x, ori.y, ori.z, ori.w))
    except BagError:
        raise
    except Exception as exc:  # rosbags raises many types for truncated or foreign files
        raise BagError(f"cannot read bag: {exc}", file=path, field=topic) from None
    if child_frame is None and len(children) > 1:
        raise BagError(f"several child frames {sorted(children)} on {topic}: give "
                       "BAG:TOPIC:CHILD_FRAME", file=path, field=topic)
    if not stamps:
        raise BagError("no poses on topic" + (f" for child frame {child_frame!r}"
                                              if child_frame else ""), file=path, field=topic)
    t = np.asarray(stamps)
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.concatenate([[True], np.diff(t) > 0])
    p = np.asarray(xyz)[order][keep]
    q = np.asarray(quat)[order][keep]
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise BagError("NaN or infinite pose", file=path, field=topic)
    if np.any(np.linalg.norm(q, axis=1) < 1e-12):
        raise BagError("zero quaternion", file=path, field=topic)
    return Trajectory.from_pq(t[keep], p, q)


def read_trajectory(spec: str | PathLike[str], format: str = "auto") -> Trajectory:
    """Read a trajectory file (or ``BAG:TOPIC[:CHILD]``), detecting the format if ``auto``."""
    fmt = detect_format(spec) if format == "auto" else format
    if fmt not in FORMATS:
        raise TrajectoryError(f"unknown format {format!r}; use auto or one of {FORMATS}",
                              field="format")
    if fmt == "bag":
        parts = split_bag_spec(str(spec))
        if parts is None:
            raise TrajectoryError("expected BAG:TOPIC with an existing bag", file=spec)
        return read_bag_topic(*parts)
    return {"tum": read_tum, "euroc": read_euroc_csv, "kitti": read_kitti}[fmt](spec)
