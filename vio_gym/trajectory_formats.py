"""Trajectory files: TUM, EuRoC CSV, KITTI, header-named CSV and ROS bag topics.

The one reader of trajectory files in vio_gym: metrics, ground-truth loading of every
sequence source and ``vio-gym eval`` all come here. The layout is told from the
content, never from the file name:

- **header**: a last comment line (``#``/``%``) or a first line starting with a letter
  that names as many columns as the data has. Names are matched to time, position and
  quaternion (``timestamp``, ``#time(ns)``, ``%time``, ``field.header.stamp``; ``x``,
  ``tx``, ``px``, ``p_RS_R_x``, ``field.pose.position.x``; ``qx``, ``q_RS_x``, ...), so a
  EuRoC ``state_groundtruth_estimate0``, an OpenVINS ``#time(ns),px,...,qw,qx,...`` file,
  a TUM file with its ``# timestamp tx ty tz qx qy qz qw`` header and ``rostopic echo -p``
  output are all read by name. A unit in the time column's name (``[ns]``, ``(ns)``,
  ``(s)``) gives the time unit.
- **no usable header**: space-separated with 12 numbers a line is KITTI (``[R | p]``
  row-major; no time: stamps 0, 1, 2, ... so two KITTI files pair by index), with 8 or
  more is TUM (``t x y z qx qy qz qw``, extra columns such as OpenVINS's covariance
  ignored). Comma-separated with 8 or more: EuRoC order ``t, p, qw qx qy qz`` when the
  stamps are nanoseconds (the EuRoC convention), TUM order when they are seconds (the
  CERBERUS ground-truth CSV "in TUM format"); either way a note says so.
- **time unit**: stamps with a fraction are seconds; integer stamps are nanoseconds when
  the header says so or, without a unit in the header, when they exceed 1e14 or step by
  1000 or more (no trajectory steps by 1000 s, none by 1 us). Integer nanoseconds are
  parsed exactly and kept (``Trajectory.ns``) so writers put the file's stamps back.
- **ROS bag topic** ``BAG:TOPIC`` (or ``BAG:TOPIC:CHILD_FRAME`` for ``/tf``), the topic
  with or without its leading ``/``; a bare ``BAG`` when it holds exactly one pose topic:
  ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``TransformStamped``,
  ``nav_msgs/Odometry`` or ``tf2_msgs/TFMessage``, stamped by ``header.stamp``.

Where detection had to assume something, one :class:`~vio_gym.errors.DataWarning` says
what and how to say otherwise (``format=``/``--format``, ``time_unit=``). Stamps must not
decrease; repeated stamps are kept, as evo keeps them, with one warning naming the file
and the count. KITTI rotation blocks are used as stored, as evo does
(``project_rotations=True`` projects them onto SO(3) by SVD). Every malformed file raises
one :class:`~vio_gym.errors.TrajectoryError` naming the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from vio_gym.errors import BagError, TrajectoryError, warn_data
from vio_gym.geometry import make_T, nearest_rotation
from vio_gym.trajectory import Trajectory

FORMATS = ("tum", "euroc", "kitti", "csv", "bag")
TIME_UNITS = ("s", "ns")
#: Columns of the two positional layouts: t, x, y, z, qx, qy, qz, qw.
TUM_COLUMNS = (0, 1, 2, 3, 4, 5, 6, 7)
EUROC_COLUMNS = (0, 1, 2, 3, 5, 6, 7, 4)
_NS_MAGNITUDE = 1e14  # a stamp above this is nanoseconds (1e14 s is 3 million years)
_NS_STEP = 1e3  # a median step of this or more is nanoseconds (1 us, or 17 min if seconds)
_INT = re.compile(r"^[+-]?\d+$")
_INTS = re.compile(r"[+-]?\d+(?:\n[+-]?\d+)*")  # integer stamps, one a line
_TIME_NAMES = ("timestamp", "time", "t", "stamp", "field.header.stamp", "%time", "sec",
               "seconds", "ts", "time_s", "time_ns", "timestamp_ns", "timestamp_s")


@dataclass(frozen=True)
class TrajectoryLayout:
    """What detection decided about a trajectory file.

    Attributes:
        format: ``tum``, ``euroc``, ``kitti``, ``csv`` (columns found by name in another
            order) or ``bag``.
        delimiter: ``","`` or None (whitespace).
        columns: indices of t, x, y, z, qx, qy, qz, qw (empty for KITTI).
        time_unit: ``s`` or ``ns``.
        notes: what was assumed, each with how to say otherwise.
    """

    format: str
    delimiter: str | None = None
    columns: tuple[int, ...] = ()
    time_unit: str = "s"
    notes: tuple[str, ...] = ()


# -- text files ------------------------------------------------------------------------
def _lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is not part of line 1
    except FileNotFoundError:
        raise TrajectoryError("file not found", file=path) from None
    except (UnicodeDecodeError, IsADirectoryError, PermissionError) as exc:
        raise TrajectoryError(f"not a text trajectory file ({exc.__class__.__name__})",
                              file=path) from None
    return text.splitlines()


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _split(s: str, delimiter: str | None) -> list[str]:
    return [x.strip() for x in s.split(delimiter)] if delimiter else s.split()


@dataclass(frozen=True)
class _Text:
    """A text file split into its header candidate and its data lines."""

    path: Path
    header: str | None  # the header line's text (comment marker removed)
    lines: list[str]  # the data lines, stripped
    linenos: range | list[int]  # their 1-based line numbers
    delimiter: str | None

    @property
    def data(self) -> list[tuple[int, str]]:
        """(1-based line number, stripped text) of each data line."""
        return list(zip(self.linenos, self.lines))

    @property
    def body(self) -> str:
        """The data lines joined by newlines (what numpy's parser and the regexes read)."""
        cached = self.__dict__.get("_body")
        if cached is None:
            cached = "\n".join(self.lines)
            object.__setattr__(self, "_body", cached)
        return cached


def _is_header(s: str) -> bool:
    return s[0] in "#%" or not _is_number(_split(s.replace(",", " "), None)[0])


def _scan_text(path: Path) -> _Text:
    raw = _lines(path)
    stripped = [r.strip() for r in raw]
    header = None
    k = 0  # the lines before the first data line: blanks, comments and a header
    while k < len(stripped):
        s = stripped[k]
        if s:
            if not _is_header(s):
                break
            header = s.lstrip("#").strip() if s[0] == "#" else s
        k += 1
    rest = stripped[k:]
    # the common file: after its header only data lines (checked in C passes, not per line)
    joined = "\n".join(rest)
    if "" not in rest and "#" not in joined and "%" not in joined:
        lines, linenos = rest, range(k + 1, k + 1 + len(rest))
    else:
        pairs = [(k + 1 + j, s) for j, s in enumerate(rest) if s and s[0] not in "#%"]
        lines = [s for _, s in pairs]
        linenos = [n for n, _ in pairs]
        joined = None
    if not lines:
        raise TrajectoryError("no poses in file", file=path)
    delimiter = "," if "," in lines[0] else None
    text = _Text(path, header, lines, linenos, delimiter)
    if joined is not None:
        object.__setattr__(text, "_body", joined)
    return text


def _norm(name: str) -> tuple[str, str | None]:
    """A column name without units and spaces, lower case; and its time unit if it says one."""
    raw = name.strip().lower()
    unit = None
    m = re.search(r"[\[(]\s*(ns|nsec|nanoseconds?|s|sec|seconds?)\s*[\])]", raw)
    if m:
        unit = "ns" if m.group(1).startswith("n") else "s"
    elif re.search(r"(^|[_.])n(s|sec)$", raw):
        unit = "ns"
    elif raw in ("%time", "field.header.stamp"):
        unit = "ns"  # rostopic echo -p writes integer nanoseconds
    n = re.sub(r"\[.*?\]|\(.*?\)", "", raw).strip().lstrip("#").strip().replace(" ", "")
    return n, unit


def _axis_column(names: list[str], kind: str, axis: str) -> int | None:
    """Index of the position (``p``) or quaternion (``q``) column of ``axis``."""
    for i, n in enumerate(names):
        if kind == "p":
            if n in (axis, f"t{axis}", f"p_{axis}", f"pos_{axis}", f"p{axis}", f"position_{axis}",
                     f"position.{axis}") \
                    or n.endswith(f"position.{axis}") or n.endswith(f"translation.{axis}") \
                    or re.fullmatch(rf"p_[a-z]+_[a-z]+_{axis}", n):
                return i
        else:
            if n in (f"q{axis}", f"q_{axis}", f"rot_{axis}", f"quat_{axis}", f"orientation_{axis}",
                     f"orientation.{axis}") \
                    or n.endswith(f"orientation.{axis}") or n.endswith(f"rotation.{axis}") \
                    or re.fullmatch(rf"q_[a-z]+_{axis}", n):
                return i
    return None


def _named_columns(header: str, delimiter: str | None, ncols: int) -> tuple[tuple[int, ...], str | None] | None:
    """Column indices (t, x, y, z, qx, qy, qz, qw) and the header's time unit, or None."""
    tokens = _split(header, delimiter)
    if delimiter is None and len(tokens) == 1 and "," in header:
        tokens = _split(header, ",")
    if len(tokens) != ncols:
        return None
    normed = [_norm(tok) for tok in tokens]
    names = [n for n, _ in normed]
    it = None
    for want in ("field.header.stamp", *_TIME_NAMES):
        if want in names:
            it = names.index(want)
            break
    if it is None:
        return None
    cols = [_axis_column(names, "p", a) for a in "xyz"] + [_axis_column(names, "q", a) for a in "xyzw"]
    if any(c is None for c in cols) or it in cols:
        return None
    return (it, *cols), normed[it][1]


def _time_unit(path: Path, t_text: list[str], header_unit: str | None, forced: str | None,
               notes: list[str], t_lines: list[int] | None = None) -> str:
    if forced is not None:
        if forced not in TIME_UNITS:
            raise TrajectoryError(f"time unit must be s or ns, got {forced!r}", field="time_unit")
        if forced == "ns":
            frac = next((k for k, s in enumerate(t_text) if not _INT.match(s) and _is_number(s)), None)
            if frac is not None:  # nanoseconds have no fraction: 1.5 ns is a file in seconds
                raise TrajectoryError(
                    f"time unit ns asked for, but stamp {t_text[frac]!r} has a fraction "
                    "(nanosecond stamps are integers): give time unit s or leave it to detection",
                    file=path, line=t_lines[frac] if t_lines else None, field="time_unit")
        else:
            big = next((k for k, s in enumerate(t_text) if _is_number(s) and abs(float(s)) > _NS_MAGNITUDE),
                       None)
            if big is not None:  # 1e14 s is 3 million years: such stamps are nanoseconds
                raise TrajectoryError(
                    f"time unit s asked for, but stamp {t_text[big]!r} is beyond 1e14 s (3 million "
                    "years): nanoseconds read as seconds; give time unit ns or leave it to detection",
                    file=path, line=t_lines[big] if t_lines else None, field="time_unit")
        return forced
    integers = _INTS.fullmatch("\n".join(t_text)) is not None
    if not integers:
        if header_unit == "ns":
            notes.append("the header says ns but the stamps have fractions: read as seconds "
                         "(time_unit=/--time-unit to say otherwise)")
        return "s"
    if header_unit is not None:
        return header_unit
    try:
        v = np.array([float(s) for s in t_text[:2000]])
    except ValueError:
        return "s"  # the number check below names the line
    steps = np.abs(np.diff(v))
    if np.max(np.abs(v)) > _NS_MAGNITUDE:
        return "ns"  # certain: 1e14 s is 3 million years
    if steps.size and np.median(steps) >= _NS_STEP:
        notes.append(f"integer stamps without a unit, median step {np.median(steps):g}: read as "
                     "nanoseconds (time_unit=/--time-unit s to say otherwise)")
        return "ns"
    notes.append("integer stamps without a unit: read as seconds (time_unit=/--time-unit ns "
                 "to say otherwise)")
    return "s"


def detect_layout(spec: str | PathLike[str], format: str = "auto", *,
                  time_unit: str | None = None) -> TrajectoryLayout:
    """The layout of a trajectory file or ``BAG[:TOPIC[:CHILD]]`` (see the module docstring).

    Args:
        spec: the file, bag or bag topic.
        format: ``auto`` or one of :data:`FORMATS` to force the positional layout.
        time_unit: ``s`` or ``ns`` to force the unit of the stamps.
    """
    if format not in ("auto", *FORMATS):
        raise TrajectoryError(f"unknown format {format!r}; use auto or one of {FORMATS}", field="format")
    s = str(spec)
    if format == "bag" or split_bag_spec(s) is not None or _is_bag_path(Path(s)):
        return TrajectoryLayout("bag", time_unit="ns")
    if format == "csv":
        raise TrajectoryError("format csv needs a header naming the columns: give auto", field="format")
    text = _scan_text(Path(s))
    return _layout(text, format, time_unit)


def _time_column(text: _Text, t_col: int) -> tuple[list[str], list[int] | range]:
    """The time column's text of every data line that has it, with the line numbers."""
    if t_col == 0:  # the usual case: the first field of every (non-empty, stripped) line
        if text.delimiter is None:
            return [line.split(None, 1)[0] for line in text.lines], text.linenos
        return [line.split(text.delimiter, 1)[0].strip() for line in text.lines], text.linenos
    t_text, t_lines = [], []
    for lineno, line in zip(text.linenos, text.lines):
        parts = _split(line, text.delimiter)
        if len(parts) > t_col:
            t_text.append(parts[t_col])
            t_lines.append(lineno)
    return t_text, t_lines


def _layout(text: _Text, format: str, time_unit: str | None) -> TrajectoryLayout:
    path, delim = text.path, text.delimiter
    first_line, first = text.linenos[0], text.lines[0]
    ncols = len(_split(first, delim))
    notes: list[str] = []
    named = _named_columns(text.header, delim, ncols) if (text.header and format == "auto") else None
    if format == "kitti" or (format == "auto" and named is None and delim is None and ncols == 12):
        return TrajectoryLayout("kitti", delim, (), "s", ())
    if ncols < 8:
        raise TrajectoryError(
            f"cannot tell the format from {ncols} columns (TUM has 8 't x y z qx qy qz qw', "
            "KITTI 12, EuRoC CSV 't,x,y,z,qw,qx,qy,qz' and more)", file=path, line=first_line)
    t_col = named[0][0] if named else 0
    t_text, t_lines = _time_column(text, t_col)
    unit = _time_unit(path, t_text, named[1] if named else None, time_unit, notes, t_lines)
    if named is not None:
        cols = named[0]
        fmt = "tum" if cols == TUM_COLUMNS else "euroc" if cols == EUROC_COLUMNS else "csv"
    elif format == "tum":
        cols, fmt = TUM_COLUMNS, "tum"
    elif format == "euroc":
        cols, fmt = EUROC_COLUMNS, "euroc"
    elif delim is None:
        cols, fmt = TUM_COLUMNS, "tum"
        if ncols != 8:
            notes.append(f"{ncols} space-separated columns: read the first 8 as TUM "
                         "'t x y z qx qy qz qw' (--format to say otherwise)")
    elif unit == "ns":
        cols, fmt = EUROC_COLUMNS, "euroc"
        notes.append("comma-separated without a header, nanosecond stamps: read as EuRoC "
                     "'t,x,y,z,qw,qx,qy,qz' (--format tum for qx qy qz qw order)")
    else:
        cols, fmt = TUM_COLUMNS, "tum"
        notes.append("comma-separated without a header, stamps in seconds: read as TUM "
                     "'t,x,y,z,qx,qy,qz,qw' (--format euroc for qw first)")
    return TrajectoryLayout(fmt, delim, tuple(cols), unit, tuple(notes))


def _parse_fast(text: _Text, layout: TrajectoryLayout, cols: list[int]):
    """The numbers of a clean file in C passes (numpy's parser), or None if anything is off;
    only a fast path: on None the line-by-line parser below names the bad line."""
    import io
    import warnings

    body = text.body
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(io.StringIO(body), delimiter=layout.delimiter, ndmin=2, dtype=np.float64)
            if a.shape[0] != len(text.lines) or a.shape[1] <= max(cols):
                return None
            ns = None
            if layout.format != "kitti" and layout.time_unit == "ns":
                ns = np.loadtxt(io.StringIO(body), delimiter=layout.delimiter, usecols=cols[0], ndmin=1,
                                dtype=np.int64)
    except (ValueError, OverflowError):
        return None
    vals = a[:, cols]
    if not np.all(np.isfinite(vals)):
        return None
    return vals, ns, np.asarray(text.linenos, dtype=np.int64)


def _parse(text: _Text, layout: TrajectoryLayout) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """(values (N, k) float64, exact ns stamps or None, line numbers) of the needed columns."""
    path, delim = text.path, layout.delimiter
    fast = _parse_fast(text, layout, list(range(12)) if layout.format == "kitti" else list(layout.columns))
    if fast is not None:
        return fast
    kitti = layout.format == "kitti"
    cols = list(range(12)) if kitti else list(layout.columns)
    need = max(cols) + 1
    n0 = len(_split(text.lines[0], delim))
    rows: list[list[str]] = []
    linenos = np.empty(len(text.lines), dtype=np.int64)
    for k, (lineno, s) in enumerate(text.data):
        parts = _split(s, delim)
        if delim is None and len(parts) != n0:
            raise TrajectoryError(f"expected {n0} columns, got {len(parts)}", file=path, line=lineno)
        if len(parts) < need:  # too few for the layout (a forced --format on another file)
            what = ("KITTI needs 12 numbers a line (3x4 [R | p], row-major)" if kitti
                    else f"expected at least {need} columns for format {layout.format}")
            raise TrajectoryError(f"{what}, got {len(parts)}", file=path, line=lineno)
        rows.append([parts[c] for c in cols])
        linenos[k] = lineno
    try:
        vals = np.array(rows, dtype=np.float64)
    except ValueError:
        for (lineno, s), r in zip(text.data, rows):
            for x in r:
                if not _is_number(x):
                    raise TrajectoryError(f"not a number in {s!r}", file=path, line=lineno) from None
        raise
    ns = None
    if not kitti and layout.time_unit == "ns":
        t_text = [r[0] for r in rows]
        if all(_INT.match(x) for x in t_text):
            ns = np.array([int(x) for x in t_text], dtype=np.int64)
    finite = np.isfinite(vals).all(axis=1)
    if not finite.all():
        raise TrajectoryError("NaN or infinite value", file=path, line=int(linenos[np.argmin(finite)]))
    return vals, ns, linenos


def _repeats_note(repeats: int, unique: bool) -> str:
    what = "kept the first pose of each" if unique else "kept, as evo keeps them"
    return f"{repeats} repeated timestamp{'s' if repeats > 1 else ''} ({{where}}); {what}"


def _stamped(path: Path, t: np.ndarray, p: np.ndarray, q_xyzw: np.ndarray, linenos: np.ndarray,
             ns: np.ndarray | None = None, unique: bool = False) -> Trajectory:
    d = np.diff(t)
    if np.any(d < 0):
        i = int(np.flatnonzero(d < 0)[0]) + 1
        raise TrajectoryError(f"timestamp {t[i]:.9f} does not increase (previous {t[i - 1]:.9f})",
                              file=path, line=int(linenos[i]))
    zero = np.linalg.norm(q_xyzw, axis=1) < 1e-12
    if zero.any():
        raise TrajectoryError("zero quaternion", file=path, line=int(linenos[np.argmax(zero)]))
    repeats = int(np.count_nonzero(d == 0))
    tr = Trajectory.from_pq(t, p, q_xyzw, ns)
    if repeats:
        first = int(linenos[int(np.flatnonzero(d == 0)[0]) + 1])
        warn_data(_repeats_note(repeats, unique).format(where=f"first at line {first}"), file=path,
                  stacklevel=4)
    return tr.unique() if unique else tr


def _read_text(path: Path, layout: TrajectoryLayout, text: _Text, *,
               project_rotations: bool, unique: bool) -> Trajectory:
    for note in layout.notes:
        warn_data(note, file=path, stacklevel=4)
    vals, ns, linenos = _parse(text, layout)
    if layout.format == "kitti":
        M = vals.reshape(-1, 3, 4)
        R = M[:, :, :3]
        bad = np.flatnonzero(np.abs(np.linalg.det(R) - 1.0) > 0.1)
        if bad.size:
            raise TrajectoryError("rotation block is not a rotation (det far from 1)",
                                  file=path, line=int(linenos[int(bad[0])]))
        if project_rotations:
            R = nearest_rotation(R)
        return Trajectory(np.arange(len(vals), dtype=np.float64), make_T(R, M[:, :, 3]))
    t = ns / 1e9 if ns is not None else vals[:, 0] * (1e-9 if layout.time_unit == "ns" else 1.0)
    return _stamped(path, t, vals[:, 1:4], vals[:, 4:8], linenos, ns, unique)


# -- bags --------------------------------------------------------------------------------
#: First bytes of the bag files rosbags reads: ROS 1, MCAP, SQLite (ROS 2 .db3).
BAG_MAGICS = (b"#ROSBAG V2.0", b"\x89MCAP", b"SQLite format 3\x00")
_BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def _magic(p: Path) -> bytes:
    try:
        with open(p, "rb") as fh:
            return fh.read(16)
    except OSError:
        return b""


def _is_bag_path(p: Path, *, warn: bool = False) -> bool:
    """A bag by its content (the first bytes), whatever its name; a ROS 2 folder.

    A text file named ``.bag`` is not a bag (with ``warn``, one warning says it is read as
    text); a binary file named so without a bag header is a :class:`BagError`."""
    if p.is_dir():
        return (p / "metadata.yaml").exists()
    if not p.is_file():
        return False
    head = _magic(p)
    if any(head.startswith(m) for m in BAG_MAGICS):
        return True
    if p.suffix.lower() in _BAG_SUFFIXES and head:
        if b"\x00" in head:  # binary but no bag magic: a damaged or foreign file
            raise BagError(f"not a ROS bag (the file does not start with a bag header: {head[:12]!r})",
                           file=p)
        if warn:
            warn_data(f"named {p.suffix} but holds no bag header: read as a text trajectory file",
                      file=p, stacklevel=4)
    return False


def split_bag_spec(spec: str) -> tuple[Path, str, str | None] | None:
    """``(bag, topic, child_frame)`` if ``spec`` is ``BAG:TOPIC[:CHILD]``, else None.

    The topic may be given with or without its leading ``/`` (ROS 1 bags written by some
    tools have topics like ``groundtruth``); ROS names hold no ``:``.
    """
    if Path(spec).exists():
        return None
    for k, ch in enumerate(spec):
        if ch != ":" or k == 0:
            continue
        left, rest = spec[:k], spec[k + 1:]
        if rest and Path(left).exists():
            topic, _, child = rest.partition(":")
            if topic:
                return Path(left), topic, (child or None)
    return None


def _topic_in(topic: str, topics) -> str | None:
    """``topic`` as the bag spells it: exact, else with/without the leading ``/``."""
    if topic in topics:
        return topic
    alt = topic[1:] if topic.startswith("/") else "/" + topic
    return alt if alt in topics else None


def read_bag_topic(bag: str | PathLike[str], topic: str | None = None,
                   child_frame: str | None = None, *, unique: bool = False) -> Trajectory:
    """Poses on ``topic`` of a ROS 1 bag / ROS 2 folder or .mcap, by ``header.stamp``.

    ``topic`` may be None when the bag holds exactly one pose topic. For
    ``tf2_msgs/TFMessage`` topics the transforms whose ``child_frame_id`` is
    ``child_frame`` are used (it may be omitted if only one child frame appears).
    Messages are ordered by stamp (stable); repeated stamps are kept with a warning.
    """
    from vio_gym.data.rosbag.messages import POSE_TYPES, TF_TYPES, pose_of
    from vio_gym.data.rosbag.reader import open_reader

    path = Path(bag)
    stamps: list[int] = []
    xyz: list[tuple[float, float, float]] = []
    quat: list[tuple[float, float, float, float]] = []
    children: set[str] = set()
    reader = open_reader([path])
    try:
        types = {c.topic: c.msgtype for c in reader.connections}
        if topic is None:
            poses = sorted(t for t, m in types.items() if m in POSE_TYPES)
            if len(poses) != 1:
                raise BagError(f"give BAG:TOPIC; pose topics in the bag: {poses or 'none'} "
                               f"(all topics: {sorted(types)})", file=path, field="topic")
            name = poses[0]
        else:
            name = _topic_in(topic, types)
            if name is None:
                listing = ", ".join(f"{t} [{m.replace('/msg/', '/')}]" for t, m in sorted(types.items()))
                raise BagError(f"no topic {topic!r}; the bag has {listing or 'no topics'}",
                               file=path, field=topic)
        msgtype = types[name]
        if msgtype not in POSE_TYPES:
            raise BagError(f"{msgtype} is not a pose type (PoseStamped, Odometry, "
                           "TransformStamped, TFMessage)", file=path, field=name)
        conns = [c for c in reader.connections if c.topic == name]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype in TF_TYPES:
                for tf in msg.transforms:
                    children.add(tf.child_frame_id.lstrip("/"))
                items = pose_of(msg, conn.msgtype, frames=(None, child_frame) if child_frame else None)
            else:
                items = pose_of(msg, conn.msgtype)
            for st, pos, ori in items:
                stamps.append(st)
                xyz.append(pos)
                quat.append(ori)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises many types for truncated or foreign files
        raise BagError(f"cannot read bag: {exc}", file=path, field=topic) from None
    finally:
        reader.close()
    if child_frame is None and len(children) > 1:
        raise BagError(f"several child frames {sorted(children)} on {name}: give "
                       "BAG:TOPIC:CHILD_FRAME", file=path, field=name)
    if not stamps:
        raise BagError("no poses on topic" + (f" for child frame {child_frame!r}"
                                              if child_frame else ""), file=path, field=name)
    ns = np.asarray(stamps, dtype=np.int64)
    order = np.argsort(ns, kind="stable")
    ns = ns[order]
    p = np.asarray(xyz)[order]
    q = np.asarray(quat)[order]
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise BagError("NaN or infinite pose", file=path, field=name)
    if np.any(np.linalg.norm(q, axis=1) < 1e-12):
        raise BagError("zero quaternion", file=path, field=name)
    repeats = int(np.count_nonzero(np.diff(ns) == 0))
    tr = Trajectory.from_pq(ns / 1e9, p, q, ns)
    if repeats:
        warn_data(_repeats_note(repeats, unique).format(where="header stamps"), file=path, field=name,
                  stacklevel=2)
    return tr.unique() if unique else tr


# -- entry points --------------------------------------------------------------------------
def detect_format(path: str | PathLike[str]) -> str:
    """``tum``, ``euroc``, ``kitti``, ``csv`` (named columns) or ``bag``, from the content."""
    return detect_layout(path).format


def read_trajectory(spec: str | PathLike[str], format: str = "auto", *,
                    time_unit: str | None = None, project_rotations: bool = False,
                    unique: bool = False) -> Trajectory:
    """Read a trajectory file or ``BAG[:TOPIC[:CHILD]]`` (format detected if ``auto``).

    Args:
        spec: the file or bag topic.
        format: ``auto`` or one of :data:`FORMATS` (forces the positional layout: ``tum``
            ``t x y z qx qy qz qw``, ``euroc`` ``t x y z qw qx qy qz``, ``kitti``).
        time_unit: ``s`` or ``ns`` to override the detected unit of the stamps.
        project_rotations: project KITTI rotation blocks onto SO(3) (evo does not).
        unique: of repeated stamps keep only the first pose (a sequence's ground truth);
            by default they are all kept, as evo keeps them.
    """
    if format not in ("auto", *FORMATS):
        raise TrajectoryError(f"unknown format {format!r}; use auto or one of {FORMATS}", field="format")
    s = str(spec)
    parts = split_bag_spec(s)
    if parts is not None:
        return read_bag_topic(*parts, unique=unique)
    p = Path(s)
    if _is_bag_path(p, warn=True):
        return read_bag_topic(p, unique=unique)
    if format == "bag":
        raise TrajectoryError("expected BAG:TOPIC with an existing bag", file=spec)
    text = _scan_text(p)
    layout = _layout(text, "auto" if format == "csv" else format, time_unit)
    return _read_text(p, layout, text, project_rotations=project_rotations, unique=unique)


def read_tum(path: str | PathLike[str]) -> Trajectory:
    """A TUM file ``t x y z qx qy qz qw`` (seconds, or integer nanoseconds detected)."""
    return read_trajectory(path, "tum")


def read_euroc_csv(path: str | PathLike[str]) -> Trajectory:
    """EuRoC CSV: ns stamps, position, quaternion ``w x y z`` (extra columns ignored)."""
    return read_trajectory(path, "euroc")


def read_kitti(path: str | PathLike[str], *, project_rotations: bool = False) -> Trajectory:
    """KITTI poses: 3x4 row-major per line; stamps are the pose indices 0, 1, 2, ..."""
    return read_trajectory(path, "kitti", project_rotations=project_rotations)
