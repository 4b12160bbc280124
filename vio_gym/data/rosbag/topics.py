"""Topic maps: which bag topics hold the cameras, the IMU and (optionally) ground truth.

A :class:`TopicMap` is given explicitly, by preset name (``cerberus``, ``euroc``), or
proposed from a bag's topics by :func:`propose_topic_map` (what ``vio-gym inspect``
prints). Names are matched exactly; a missing name raises :class:`BagError` listing the
topics that exist and the closest match.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from vio_gym.data.rosbag.messages import COMPRESSED, IMAGE, IMU, POSE_TYPES
from vio_gym.errors import BagError

ROLES = ("cam0", "cam1", "imu", "ground_truth")


@dataclass(frozen=True)
class TopicMap:
    """Topic names of one recording.

    Args:
        cam0: left camera (``sensor_msgs/Image`` or ``CompressedImage``).
        cam1: right camera, or None for a monocular recording.
        imu: ``sensor_msgs/Imu``.
        ground_truth: optional pose topic (PoseStamped, PoseWithCovarianceStamped,
            Odometry, TransformStamped or TF).
    """

    cam0: str
    cam1: str | None
    imu: str
    ground_truth: str | None = None

    def to_dict(self) -> dict[str, str | None]:
        return asdict(self)

    @classmethod
    def from_any(cls, value: TopicMap | Mapping[str, Any] | str, *, file: str | None = None) -> TopicMap:
        """From a TopicMap, a mapping with keys cam0/cam1/imu/ground_truth, or a preset name."""
        if isinstance(value, TopicMap):
            return value
        if isinstance(value, str):
            if value not in PRESETS:
                close = difflib.get_close_matches(value, list(PRESETS), n=1)
                hint = f"; closest: {close[0]}" if close else ""
                raise BagError(
                    f"unknown topic preset {value!r} (known: {', '.join(sorted(PRESETS))}){hint}",
                    file=file, field="topics",
                )
            return PRESETS[value]
        if not isinstance(value, Mapping):
            raise BagError(f"topic map must be a mapping or a preset name, got {value!r}", file=file, field="topics")
        unknown = set(value) - set(ROLES)
        if unknown:
            raise BagError(f"unknown role(s) {sorted(unknown)}; roles are {', '.join(ROLES)}", file=file, field="topics")
        for role in ("cam0", "imu"):
            if not value.get(role):
                raise BagError("missing topic", file=file, field=f"topics.{role}")
        return cls(
            cam0=str(value["cam0"]),
            cam1=None if value.get("cam1") in (None, "") else str(value["cam1"]),
            imu=str(value["imu"]),
            ground_truth=None if value.get("ground_truth") in (None, "") else str(value["ground_truth"]),
        )


PRESETS: dict[str, TopicMap] = {
    # Sevensense Alphasense Core ROS 1 driver defaults (CERBERUS ANYmal C robots); the
    # archive's exact names are unconfirmed: give a map or run `vio-gym inspect`.
    "cerberus": TopicMap(
        "/alphasense_driver_ros/cam0", "/alphasense_driver_ros/cam1", "/alphasense_driver_ros/imu"
    ),
    "euroc": TopicMap("/cam0/image_raw", "/cam1/image_raw", "/imu0"),
}
PRESETS["alphasense"] = PRESETS["cerberus"]


def closest_topic(name: str, topics: list[str]) -> str | None:
    """The existing topic most like ``name`` (or None)."""
    close = difflib.get_close_matches(name, topics, n=1, cutoff=0.3)
    if close:
        return close[0]
    tail = name.rstrip("/").rsplit("/", 1)[-1]
    hits = [t for t in topics if tail and tail in t]
    return hits[0] if hits else None


def missing_topic_error(name: str, role: str, topics: Mapping[str, str | None], file: str | None) -> BagError:
    """The error for a topic that is not in the bag: lists what exists and the closest match.

    The closest match is looked for among topics of the role's message type first (and,
    for a camera, on the same side: left/0 or right/1), then among all topics.
    """
    names = sorted(topics)
    allowed = {"cam0": (IMAGE, COMPRESSED), "cam1": (IMAGE, COMPRESSED), "imu": (IMU,)}.get(role, POSE_TYPES)
    typed = [t for t in names if topics[t] in allowed]
    if role in ("cam0", "cam1"):
        side = [t for t in typed if _camera_side(t) == int(role[-1])]
        typed = side or typed
    close = closest_topic(name, typed) or (typed[0] if len(typed) == 1 else None) or closest_topic(name, names)
    listing = ", ".join(f"{t} [{(topics[t] or '?').replace('/msg/', '/')}]" for t in names) or "none"
    hint = f"; closest match: {close}" if close else ""
    return BagError(f"topic {name!r} not in bag{hint}; topics: {listing}", file=file, field=f"topics.{role}")


_CAM_INDEX = [
    (0, re.compile(r"(cam|camera|image)[_/]?0(?!\d)|left|cam_?l\b|infra1", re.I)),
    (1, re.compile(r"(cam|camera|image)[_/]?1(?!\d)|right|cam_?r\b|infra2", re.I)),
]


def _camera_side(topic: str) -> int | None:
    for side, pat in _CAM_INDEX:
        if pat.search(topic):
            return side
    return None


def _image_score(topic: str, msgtype: str | None) -> float:
    score = 0.0
    if msgtype == IMAGE:
        score += 2.0
    elif msgtype == COMPRESSED:
        score += 1.0
    low = topic.lower()
    for word, w in (("raw", 0.3), ("mono", 0.3), ("alphasense", 0.5), ("rect", -0.2), ("depth", -3.0),
                    ("color", -0.3), ("debug", -1.0), ("thumbnail", -1.0)):
        if word in low:
            score += w
    return score


def propose_topic_map(topics: Mapping[str, str | None]) -> tuple[TopicMap | None, list[str]]:
    """Guess a topic map from ``{topic: msgtype}``; returns ``(map or None, notes)``.

    Cameras are image topics whose names say left/right or 0/1 (raw Image preferred
    over CompressedImage); the IMU is the ``sensor_msgs/Imu`` topic whose name looks most
    like an IMU; ground truth is a pose topic named like ground truth, if any.
    """
    notes: list[str] = []
    images = {t: m for t, m in topics.items() if m in (IMAGE, COMPRESSED)}
    cams: dict[int, str] = {}
    for side in (0, 1):
        cands = [t for t in images if _camera_side(t) == side]
        if cands:
            cams[side] = max(cands, key=lambda t: (_image_score(t, images[t]), -len(t)))
    if 0 not in cams and images:
        ranked = sorted(images, key=lambda t: (-_image_score(t, images[t]), t))
        cams[0] = ranked[0]
        if len(ranked) > 1 and 1 not in cams:
            cams[1] = ranked[1]
        notes.append("camera topics guessed by name order (no left/right or 0/1 in the names)")
    imus = [t for t, m in topics.items() if m == IMU]
    imu = None
    if imus:
        imu = max(imus, key=lambda t: (
            difflib.SequenceMatcher(None, t.lower(), "/alphasense_driver_ros/imu").ratio()
            + (0.5 if cams.get(0, "").split("/")[1:2] == t.split("/")[1:2] else 0.0),
            -len(t)))
        if len(imus) > 1:
            notes.append(f"{len(imus)} IMU topics; picked {imu} (others: {', '.join(t for t in imus if t != imu)})")
    poses = [t for t, m in topics.items() if m in POSE_TYPES and m not in ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")]
    gt = None
    gt_like = [t for t in poses if re.search(r"ground_?truth|gt\b|vicon|leica|compslam|mocap", t, re.I)]
    if gt_like:
        gt = sorted(gt_like)[0]
    if 0 not in cams:
        notes.append("no image topic found")
    if imu is None:
        notes.append("no sensor_msgs/Imu topic found")
    if 0 not in cams or imu is None:
        return None, notes
    return TopicMap(cam0=cams[0], cam1=cams.get(1), imu=imu, ground_truth=gt), notes
