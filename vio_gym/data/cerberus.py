"""The CERBERUS DARPA SubT Final dataset (ANYmal C robots, Alphasense Core, Louisville Mega Cavern).

The archive cannot be downloaded by vio_gym: the user gives its local path once, by
option (``archive=``), environment variable ``VIO_GYM_CERBERUS``, or the config file
``$VIO_GYM_CONFIG`` / ``~/.config/vio_gym/config.yaml`` (key ``cerberus: {archive: PATH}``).

Layout, as published (dataset page, ETH Research Collection): per robot, the sensor bags
(Alphasense Core images and IMU, VLP16 point clouds), the trajectory folders
``CompSLAM/``, ``CompSLAM_post/`` and ``M3RM/`` (each an estimate *and* its synchronised
ground truth as CSV, ROS 1 bag and ROS 2 bag), ``gt_ros1.bag`` / ``gt_ros2.bag`` (the
unsynchronised ground truth: the robot base in the DARPA frame at the VLP16 point-cloud
times, TUM layout in the CSVs) and the calibration (camera intrinsics, extrinsics
relative to the robot's main frames). Discovery follows it, by content, not by name:

- every sub-folder holding bags is one robot's mission;
- its **sensor bags** are the bags (ROS 1 files, ROS 2 folders, .mcap files) whose
  topics include images or an IMU — never the trajectory folders' bags, never the
  ground-truth or point-cloud bags (ROS 1 preferred where both flavours exist);
- its **ground truth** is ``gt_ros1.bag`` (else ``gt_ros2.bag``, else a TUM/CSV file
  named ``gt``/``ground_truth`` at the mission level; its one pose topic is read), never
  an estimate of a trajectory folder;
- its **calibration** is the first YAML in a dialect vio_gym reads (the Alphasense's own
  ``7s_sensors.yaml`` included), outside the trajectory folders.

An archive laid out otherwise lists its missions in ``cerberus.yaml`` at its root::

    missions:
      - robot: anymal_1
        bags: ["anymal_1/*.bag"]             # globs relative to the root (split bags)
        ground_truth: anymal_1/gt_ros1.bag   # a bag with one pose topic, or TUM/CSV
        calibration: anymal_1/7s_sensors.yaml  # Sevensense or Kalibr
        imu_calibration: null
        stereo: [cam0, cam1]                 # the pair, by label or topic (default: front pair)
    topics: cerberus                         # preset or {cam0, cam1, imu}
    T_B_G: [[...4x4...]]                     # robot base in the IMU frame, if the calibration lacks it

Sequences ``seq0``..``seq7``: the paper curated eight "active locomotion" segments
(~22 min) by hand; here they are re-derived from the ground truth by
:func:`cut_segments` (speed above a threshold, short pauses bridged, a minimum length),
then the two longest segments of each robot (robots in name order, segments in time
order) become seq0..seq7. ``vio-gym cerberus segments`` prints them and their rule.
Ground truth is the robot base in the DARPA frame at LiDAR times, so a sequence carries
``T_B_G`` (identity unless given) and metrics should interpolate.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.errors import SequenceError
from vio_gym.trajectory import Trajectory

ENV_VAR = "VIO_GYM_CERBERUS"
N_SEQUENCES = 8
SEGMENTS_PER_ROBOT = 2


@dataclass(frozen=True)
class SegmentRule:
    """How "active locomotion" is cut from a mission's ground truth.

    Args:
        min_speed: a pose is active when the smoothed speed is at least this (m/s).
        smooth: width of the moving-average window of the speed (s).
        max_gap: inactive stretches shorter than this inside activity are bridged (s).
        min_duration: shorter active segments are dropped (s).
        max_duration: longer segments are cut to this length from their start (s; None: no cap).
    """

    min_speed: float = 0.15
    smooth: float = 2.0
    max_gap: float = 5.0
    min_duration: float = 60.0
    max_duration: float | None = 240.0


@dataclass(frozen=True)
class Segment:
    """One active segment: ``[t0, t1]`` in ground-truth seconds."""

    t0: float
    t1: float
    distance: float
    mean_speed: float
    robot: str = ""

    @property
    def duration(self) -> float:
        return self.t1 - self.t0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"duration": self.duration}


#: The trajectory folders of a robot in the archive (estimate and synchronised ground truth).
TRAJECTORY_FOLDERS = ("CompSLAM", "CompSLAM_post", "M3RM")


@dataclass(frozen=True)
class Mission:
    """One robot's recording in the archive.

    Attributes:
        robot: the robot's folder name.
        bags: the sensor bags (images and IMU), one flavour, in name order.
        ground_truth: the ground-truth file or bag.
        calibration: the calibration file (None if none was found).
        imu_calibration: a separate IMU calibration file, if listed.
        options: ``topics``, ``T_B_G``, ``stereo`` from ``cerberus.yaml``.
        trajectories: the trajectory folders found (not read as data).
        other_bags: bags that are neither sensor bags nor the ground truth (point clouds,
            trajectory bags, the other flavour of the ground truth).
    """

    robot: str
    bags: tuple[Path, ...]
    ground_truth: Path
    calibration: Path | None
    imu_calibration: Path | None = None
    options: dict[str, Any] = field(default_factory=dict)
    trajectories: tuple[Path, ...] = ()
    other_bags: tuple[Path, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"robot": self.robot, "sensor_bags": [str(p) for p in self.bags],
                "ground_truth": str(self.ground_truth),
                "calibration": None if self.calibration is None else str(self.calibration),
                "trajectory_folders": [str(p) for p in self.trajectories],
                "other_bags": [str(p) for p in self.other_bags], "options": dict(self.options)}


def speed_profile(gt: Trajectory, smooth: float = 2.0) -> np.ndarray:
    """(N,) speed of the ground truth (m/s), moving-averaged over ``smooth`` seconds."""
    if len(gt) < 2:
        return np.zeros(len(gt))
    p = gt.positions
    t = gt.t
    v = np.linalg.norm(np.gradient(p, t, axis=0), axis=1)
    if smooth <= 0:
        return v
    cd = np.concatenate([[0.0], np.cumsum(np.diff(t) * 0.5 * (v[1:] + v[:-1]))])  # integral of speed
    lo = np.clip(t - smooth / 2, t[0], t[-1])
    hi = np.clip(t + smooth / 2, t[0], t[-1])
    width = np.maximum(hi - lo, 1e-9)
    return (np.interp(hi, t, cd) - np.interp(lo, t, cd)) / width


def cut_segments(gt: Trajectory, rule: SegmentRule | None = None, *, robot: str = "") -> list[Segment]:
    """Active-locomotion segments of a mission, in time order (see :class:`SegmentRule`)."""
    rule = rule or SegmentRule()
    if len(gt) < 2:
        return []
    t = gt.t
    active = speed_profile(gt, rule.smooth) >= rule.min_speed
    runs: list[list[float]] = []
    i = 0
    n = len(t)
    while i < n:
        if not active[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and active[j + 1]:
            j += 1
        if runs and t[i] - runs[-1][1] < rule.max_gap:
            runs[-1][1] = t[j]
        else:
            runs.append([t[i], t[j]])
        i = j + 1
    cd = gt.cumulative_distance()
    out = []
    for t0, t1 in runs:
        if rule.max_duration is not None and t1 - t0 > rule.max_duration:
            t1 = t0 + rule.max_duration
        if t1 - t0 < rule.min_duration:
            continue
        dist = float(np.interp(t1, t, cd) - np.interp(t0, t, cd))
        out.append(Segment(float(t0), float(t1), dist, dist / (t1 - t0), robot))
    return out


def select_sequences(segments_by_robot: dict[str, list[Segment]], *, per_robot: int = SEGMENTS_PER_ROBOT) -> list[Segment]:
    """The catalog: the ``per_robot`` longest segments of each robot, robot then time order."""
    out: list[Segment] = []
    for robot in sorted(segments_by_robot):
        segs = sorted(segments_by_robot[robot], key=lambda s: (-s.duration, s.t0))[:per_robot]
        out.extend(sorted(segs, key=lambda s: s.t0))
    return out


# -- the archive -----------------------------------------------------------------------
def archive_root(archive: str | os.PathLike[str] | None = None) -> Path:
    """The archive folder from the option, ``VIO_GYM_CERBERUS`` or the config file."""
    if archive is None:
        archive = os.environ.get(ENV_VAR)
    if archive is None:
        cfg = Path(os.environ.get("VIO_GYM_CONFIG") or Path.home() / ".config" / "vio_gym" / "config.yaml")
        if cfg.is_file():
            from vio_gym.yaml_input import load_yaml

            d = load_yaml(cfg.read_text(encoding="utf-8"), error=SequenceError, file=cfg) or {}
            archive = (d.get("cerberus") or {}).get("archive") if isinstance(d, dict) else None
    if archive is None:
        raise SequenceError(
            f"CERBERUS archive not configured: pass archive=PATH, set {ENV_VAR}=PATH, or put "
            "'cerberus: {archive: PATH}' in ~/.config/vio_gym/config.yaml",
            field="archive",
        )
    root = Path(archive).expanduser()
    if not root.is_dir():
        raise SequenceError("CERBERUS archive folder not found", file=root, field="archive")
    return root


def _first(paths: list[Path]) -> Path | None:
    return sorted(paths)[0] if paths else None


def find_missions(root: Path) -> list[Mission]:
    """The missions of the archive (from ``cerberus.yaml`` or by discovery)."""
    from vio_gym.yaml_input import load_yaml

    cfg = root / "cerberus.yaml"
    if cfg.is_file():
        d = load_yaml(cfg.read_text(encoding="utf-8"), error=SequenceError, file=cfg) or {}
        missions = []
        common = {k: d[k] for k in ("topics", "T_B_G", "stereo") if k in d}
        for i, m in enumerate(d.get("missions") or []):
            where = f"missions[{i}]"
            for key in ("robot", "bags", "ground_truth"):
                if key not in m:
                    raise SequenceError("missing key", file=cfg, field=f"{where}.{key}")
            bags = [Path(p) for g in m["bags"] for p in sorted(root.glob(g))]
            if not bags:
                raise SequenceError(f"no bag matches {m['bags']}", file=cfg, field=f"{where}.bags")
            opts = common | {k: m[k] for k in ("topics", "T_B_G", "stereo") if k in m}
            missions.append(Mission(
                robot=str(m["robot"]), bags=tuple(bags), ground_truth=root / m["ground_truth"],
                calibration=root / m["calibration"] if m.get("calibration") else None,
                imu_calibration=root / m["imu_calibration"] if m.get("imu_calibration") else None,
                options=opts,
            ))
        return missions
    missions = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        m = _discover(sub)
        if m is not None:
            missions.append(m)
    if not missions:
        raise SequenceError("no mission folders with sensor bags (images and IMU) in the CERBERUS archive",
                            file=root)
    return missions


def _bag_units(folder: Path) -> list[Path]:
    """ROS 1 bag files, ROS 2 bag folders (even named ``*.bag``) and bare .mcap files."""
    out: list[Path] = []

    def walk(d: Path) -> None:
        for p in sorted(d.iterdir()):
            if p.is_dir():
                if (p / "metadata.yaml").is_file():
                    out.append(p)
                else:
                    walk(p)
            elif p.suffix in (".bag", ".mcap"):
                out.append(p)

    walk(folder)
    return out


def _bag_kind(path: Path) -> str:
    """``sensor`` (images or IMU), ``pose`` (poses only), ``other``, by the topics' types."""
    from vio_gym.data.rosbag.messages import IMAGE_TYPES, IMU, POSE_TYPES
    from vio_gym.data.rosbag.reader import open_reader
    from vio_gym.errors import warn_data

    try:
        reader = open_reader([path])
    except SequenceError as exc:
        warn_data(f"not read as part of the archive ({exc.message})", file=path, stacklevel=4)
        return "unreadable"
    try:
        types = {c.msgtype for c in reader.connections}
    finally:
        reader.close()
    if types & set(IMAGE_TYPES) or IMU in types:
        return "sensor"
    if types & set(POSE_TYPES):
        return "pose"
    return "other"


def _is_ros1(p: Path) -> bool:
    return p.is_file() and p.suffix == ".bag"


def _gt_named(p: Path) -> bool:
    n = p.name.lower()
    return n.startswith("gt") or "ground_truth" in n or "groundtruth" in n or "_gt" in n


def _discover(sub: Path) -> Mission | None:
    """One robot's mission by content (see the module docstring), or None without sensor bags."""
    from vio_gym.data.calibration_files import calibration_dialect
    from vio_gym.data.kalibr import read_yaml

    trajectories = tuple(sorted(p for p in sub.rglob("*") if p.is_dir() and p.name in TRAJECTORY_FOLDERS))

    def in_trajectory(p: Path) -> bool:
        return any(t == p or t in p.parents for t in trajectories)

    units = _bag_units(sub)
    kinds = {u: ("trajectory" if in_trajectory(u) else _bag_kind(u)) for u in units}
    sensor = [u for u in units if kinds[u] == "sensor"]
    if not sensor:
        return None
    ros1 = [u for u in sensor if _is_ros1(u)]
    bags = ros1 or sensor[:1]  # ROS 1 files merge; ROS 2 bags are read one at a time
    gt_bags = [u for u in units if kinds[u] == "pose" and _gt_named(u)]
    gt_bags.sort(key=lambda u: (not _is_ros1(u), str(u)))  # gt_ros1.bag before gt_ros2.bag
    gt: Path | None = gt_bags[0] if gt_bags else None
    if gt is None:
        texts = sorted(p for p in sub.iterdir() if p.is_file() and p.suffix.lower() in (".tum", ".txt", ".csv")
                       and _gt_named(p))
        gt = texts[0] if texts else None
    if gt is None:
        raise SequenceError(
            "no ground truth in the mission folder (gt_ros1.bag, gt_ros2.bag or a gt*.csv/.tum file); "
            "the trajectory folders' files are estimates and their synchronised copies, not read",
            file=sub, field="ground_truth")
    cal = None
    for y in sorted(p for p in sub.rglob("*") if p.is_file() and p.suffix.lower() in (".yaml", ".yml")):
        if in_trajectory(y) or y.name == "metadata.yaml" or y.name.endswith(".vio_gym.yaml"):
            continue
        try:
            if calibration_dialect(read_yaml(y)) in ("kalibr", "sevensense"):
                cal = y
                break
        except Exception:  # an unrelated or broken YAML is not a calibration candidate
            continue
    others = tuple(u for u in units if u not in bags and u != gt)
    return Mission(robot=sub.name, bags=tuple(bags), ground_truth=gt, calibration=cal,
                   trajectories=trajectories, other_bags=others)


def shortfall(ground_truths: dict[str, Trajectory], rule: SegmentRule | None = None) -> str:
    """Why ``rule`` cuts fewer segments than wanted, for messages: the longest active
    stretch of the missions' ground truth (``{robot: trajectory}``) against ``min_duration``."""
    rule = rule or SegmentRule()
    loose = SegmentRule(min_speed=rule.min_speed, smooth=rule.smooth, max_gap=rule.max_gap,
                        min_duration=0.0, max_duration=None)
    runs = [s for r, gt in ground_truths.items() for s in cut_segments(gt, loose, robot=r)]
    if not runs:
        return f"no ground-truth pose moves at {rule.min_speed:g} m/s or faster (min_speed)"
    best = max(runs, key=lambda s: (s.duration, s.robot))
    return (f"the longest active stretch is {best.duration:.1f} s ({best.robot}); min_duration is "
            f"{rule.min_duration:g} s")


def _ground_truths(missions: dict[str, Mission]) -> dict[str, Trajectory]:
    from vio_gym.data.groundtruth import read_ground_truth

    return {r: read_ground_truth(m.ground_truth) for r, m in missions.items()}


def catalog(archive: str | os.PathLike[str] | None = None, rule: SegmentRule | None = None) -> list[tuple[Mission, Segment]]:
    """``(mission, segment)`` of seq0..seq7 (fewer if the archive yields fewer segments)."""
    root = archive_root(archive)
    missions = {m.robot: m for m in find_missions(root)}
    by_robot = {r: cut_segments(gt, rule, robot=r) for r, gt in _ground_truths(missions).items()}
    per_robot = max(SEGMENTS_PER_ROBOT, -(-N_SEQUENCES // max(len(missions), 1)))
    chosen = select_sequences(by_robot, per_robot=per_robot)[:N_SEQUENCES]
    return [(missions[s.robot], s) for s in chosen]


def sequence_names() -> list[str]:
    return [f"seq{i}" for i in range(N_SEQUENCES)]


def open_sequence(name: str, *, archive: str | os.PathLike[str] | None = None,
                  rule: SegmentRule | dict[str, Any] | None = None, **options: Any):
    """Open ``cerberus/seqK``: the K-th catalog segment as a bag sequence.

    Args:
        name: ``seq0`` .. ``seq7``.
        archive: the archive folder (default: ``VIO_GYM_CERBERUS`` or the config file).
        rule: the segment rule the catalog is cut by: a :class:`SegmentRule` or a mapping
            of some of its fields (the others keep their defaults); default the 60 s rule.
        **options: passed on to :class:`~vio_gym.data.rosbag.BagSequence` (``stereo=``
            chooses the pair a run reads; default the front pair cam0/cam1).
    """
    from vio_gym.data.catalog import check_options
    from vio_gym.data.rosbag import BagSequence

    check_options(BagSequence, options, what=f"cerberus/{name}")
    if name not in sequence_names():
        raise SequenceError(f"unknown CERBERUS sequence {name!r}; known: {', '.join(sequence_names())}", field="sequence")
    if isinstance(rule, dict):
        known = [f.name for f in fields(SegmentRule)]
        unknown = sorted(set(rule) - set(known))
        if unknown:
            raise SequenceError(f"unknown key(s) {unknown}; known: {', '.join(known)}", field="rule")
        rule = SegmentRule(**rule)
    k = int(name[3:])
    entries = catalog(archive, rule)
    if k >= len(entries):
        root = archive_root(archive)
        why = shortfall(_ground_truths({m.robot: m for m in find_missions(root)}), rule)
        raise SequenceError(
            f"the archive yields only {len(entries)} active segments; {name} does not exist ({why}; "
            "the segment rule is rule={min_speed, smooth, max_gap, min_duration, max_duration}; "
            "see `vio-gym cerberus segments`)",
            file=root, field="sequence",
        )
    mission, seg = entries[k]
    if mission.calibration is None and "calibration" not in options:
        raise SequenceError("no calibration file found for this mission; pass calibration=",
                            file=mission.bags[0].parent, field="calibration")
    opts: dict[str, Any] = {
        "topics": mission.options.get("topics", "cerberus"),
        "calibration": mission.calibration,
        "imu_calibration": mission.imu_calibration,
        "ground_truth": mission.ground_truth,
        "start": seg.t0,
        "end": seg.t1,
        "id": f"cerberus/{name}",
    }
    if "T_B_G" in mission.options:
        opts["T_B_G"] = np.asarray(mission.options["T_B_G"], dtype=np.float64)
    if "stereo" in mission.options:
        opts["stereo"] = mission.options["stereo"]
    opts.update(options)
    return BagSequence(list(mission.bags), **opts)
