"""Ground-truth trajectories of sequences: read by the one trajectory reader, written as EuRoC CSV.

:func:`read_ground_truth` is :func:`vio_gym.trajectory_formats.read_trajectory` (format
told from the content: TUM, EuRoC ``state_groundtruth_estimate0``, OpenVINS
``#time(ns)``, ``rostopic echo -p``, any CSV naming its columns, a bag topic) with one
pose per stamp, as a sequence's ground truth needs it for interpolation: of repeated
stamps the first pose is kept, with one warning. All readers return a
:class:`vio_gym.trajectory.Trajectory` of ``T_W_G`` in seconds; integer nanosecond stamps
are parsed exactly and kept in ``Trajectory.ns``.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from vio_gym.errors import TrajectoryError
from vio_gym.trajectory import Trajectory


def read_ground_truth(path: str | PathLike[str], *, time_unit: str | None = None,
                      format: str = "auto") -> Trajectory:
    """Read a ground-truth file (or ``BAG[:TOPIC]``), one pose per stamp.

    Args:
        path: the file or bag topic.
        time_unit: ``"s"`` or ``"ns"`` to override the detected unit of the stamps.
        format: ``auto`` (detected from the content) or a format of
            :data:`vio_gym.trajectory_formats.FORMATS`.
    """
    from vio_gym.trajectory_formats import read_trajectory, split_bag_spec

    p = Path(path)
    if not p.exists() and split_bag_spec(str(path)) is None:
        raise TrajectoryError("ground-truth file not found", file=p)
    return read_trajectory(path, format, time_unit=time_unit, unique=True)


def euroc_groundtruth_csv(traj: Trajectory) -> str:
    """EuRoC ``state_groundtruth_estimate0/data.csv`` text (ns time, p, q as w x y z)."""
    lines = ["#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"]
    p = traj.positions
    q = traj.quaternions
    for ns, pi, qi in zip(traj.stamps_ns.tolist(), p, q):
        vals = (pi[0], pi[1], pi[2], qi[3], qi[0], qi[1], qi[2])
        lines.append(f"{ns}," + ",".join(repr(float(v)) for v in vals))
    return "\n".join(lines) + "\n"
