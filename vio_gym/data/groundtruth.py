"""Ground-truth files: TUM text and CSV (EuRoC ``state_groundtruth_estimate0``, ``rostopic echo -p``,
or any CSV whose header names the time, position and quaternion columns).

All readers return a :class:`vio_gym.trajectory.Trajectory` of ``T_W_G`` in seconds.
Nanosecond timestamps (a ``[ns]`` unit in the header, or values above 1e12) are parsed as
integers so ``ns / 1e9`` is exact to the last bit.
"""

from __future__ import annotations

import csv
import re
from os import PathLike
from pathlib import Path

import numpy as np

from vio_gym.errors import TrajectoryError
from vio_gym.trajectory import Trajectory

_TIME_NAMES = {"timestamp", "time", "t", "stamp", "%time", "field.header.stamp", "sec", "seconds", "ts"}


def _norm(name: str) -> str:
    name = re.sub(r"\[.*?\]", "", name).strip().lstrip("#").strip().lower()
    return name.replace(" ", "")


def _axis_column(names: list[str], kind: str, axis: str) -> int | None:
    """Index of the position (kind 'p') or quaternion (kind 'q') column of ``axis``."""
    for i, n in enumerate(names):
        if kind == "p":
            if n in (axis, f"t{axis}", f"p_{axis}", f"pos_{axis}", f"p{axis}", f"position_{axis}") \
                    or n.endswith(f"position.{axis}") or n.endswith(f"translation.{axis}") \
                    or re.fullmatch(rf"p_[a-z]+_[a-z]+_{axis}", n):
                return i
        else:
            if n in (f"q{axis}", f"q_{axis}", f"rot_{axis}", f"quat_{axis}", f"orientation_{axis}") \
                    or n.endswith(f"orientation.{axis}") or n.endswith(f"rotation.{axis}") \
                    or re.fullmatch(rf"q_[a-z]+_{axis}", n):
                return i
    return None


def read_ground_truth(path: str | PathLike[str], *, time_unit: str | None = None) -> Trajectory:
    """Read a TUM (``.tum``/``.txt``; nanosecond stamps converted) or CSV (``.csv``) ground-truth file.

    Args:
        path: the file.
        time_unit: ``"s"`` or ``"ns"`` to override the unit detection of CSV timestamps.
    """
    path = Path(path)
    if not path.is_file():
        raise TrajectoryError("ground-truth file not found", file=path)
    if path.suffix.lower() == ".csv":
        return read_csv_trajectory(path, time_unit=time_unit)
    from vio_gym.trajectory_formats import read_tum  # the one TUM reader (also of `vio-gym eval`)

    return read_tum(path)


def read_csv_trajectory(path: str | PathLike[str], *, time_unit: str | None = None) -> Trajectory:
    """Read a CSV trajectory with a header naming its columns (or 8 TUM-ordered columns)."""
    path = Path(path)
    with open(path, encoding="utf-8", newline="") as fh:
        rows = [(i + 1, r) for i, r in enumerate(csv.reader(fh)) if r and any(c.strip() for c in r)]
    if not rows:
        raise TrajectoryError("empty file", file=path)
    first = rows[0][1]
    has_header = not _is_number(first[0])
    if has_header:
        raw_names = first
        names = [_norm(n) for n in raw_names]
        data = rows[1:]
        try:
            it = next(i for i, n in enumerate(names) if n in _TIME_NAMES)
        except StopIteration:
            raise TrajectoryError(f"no time column in header {raw_names}", file=path, line=rows[0][0]) from None
        cols = [_axis_column(names, "p", a) for a in "xyz"] + [_axis_column(names, "q", a) for a in "xyzw"]
        for c, label in zip(cols, ("x", "y", "z", "qx", "qy", "qz", "qw")):
            if c is None:
                raise TrajectoryError(f"no {label} column in header {raw_names}", file=path, line=rows[0][0])
        ns_hint = "[ns]" in raw_names[it] or names[it] in ("%time", "field.header.stamp")
    else:
        if len(first) < 8:
            raise TrajectoryError(f"expected 8 columns 't x y z qx qy qz qw', got {len(first)}", file=path, line=rows[0][0])
        data, it, cols, ns_hint = rows, 0, [1, 2, 3, 4, 5, 6, 7], False
    ts: list[float] = []
    vals: list[list[float]] = []
    unit = time_unit
    for lineno, r in data:
        try:
            t_raw = r[it].strip()
            v = [float(r[c]) for c in cols]
        except (ValueError, IndexError):
            raise TrajectoryError(f"not a number or missing column in {','.join(r)!r}", file=path, line=lineno) from None
        if unit is None:
            unit = "ns" if ns_hint or abs(float(t_raw)) > 1e12 else "s"
        try:
            t = int(t_raw) / 1e9 if unit == "ns" and re.fullmatch(r"-?\d+", t_raw) else (
                float(t_raw) / 1e9 if unit == "ns" else float(t_raw))
        except ValueError:
            raise TrajectoryError(f"bad timestamp {t_raw!r}", file=path, line=lineno) from None
        if not np.all(np.isfinite(v)) or not np.isfinite(t):
            raise TrajectoryError("NaN or infinite value", file=path, line=lineno)
        if ts and t <= ts[-1]:
            raise TrajectoryError(f"timestamp {t:.9f} does not increase (previous {ts[-1]:.9f})", file=path, line=lineno)
        ts.append(t)
        vals.append(v)
    if not ts:
        raise TrajectoryError("no poses in file", file=path)
    a = np.array(vals)
    return Trajectory.from_pq(np.array(ts), a[:, :3], a[:, 3:7])


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def euroc_groundtruth_csv(traj: Trajectory) -> str:
    """EuRoC ``state_groundtruth_estimate0/data.csv`` text (ns time, p, q as w x y z)."""
    from vio_gym.data.rosbag.messages import to_ns

    lines = ["#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"]
    p = traj.positions
    q = traj.quaternions
    for t, pi, qi in zip(traj.t, p, q):
        vals = (pi[0], pi[1], pi[2], qi[3], qi[0], qi[1], qi[2])
        lines.append(f"{to_ns(t)}," + ",".join(repr(float(v)) for v in vals))
    return "\n".join(lines) + "\n"
