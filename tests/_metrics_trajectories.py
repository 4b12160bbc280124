"""Trajectory generators shared by the metrics tests (smooth, random, reproducible)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.geometry import make_T
from vio_gym.trajectory import Trajectory


def smooth_trajectory(n: int, rate: float = 20.0, seed: int = 0, t0: float = 1000.0,
                      jitter: float = 0.0) -> Trajectory:
    """A wandering 3-D path with smoothly varying orientation, ``n`` poses at ``rate`` Hz."""
    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate
    if jitter:
        t = t + rng.uniform(-jitter, jitter, n) / rate
    s = np.arange(n) / rate
    freqs = rng.uniform(0.05, 0.4, (3, 3))
    amps = rng.uniform(0.5, 5.0, (3, 3))
    phases = rng.uniform(0, 2 * np.pi, (3, 3))
    p = np.stack([
        np.sum(amps[k] * np.sin(2 * np.pi * freqs[k] * s[:, None] + phases[k]), axis=1)
        for k in range(3)
    ], axis=1) + np.outer(s, rng.normal(0, 0.5, 3))
    rv = np.stack([
        0.8 * np.sin(2 * np.pi * freqs[k, 0] * s + phases[k, 1]) for k in range(3)
    ], axis=1)
    return Trajectory(t, make_T(Rotation.from_rotvec(rv).as_matrix(), p))


def random_rigid(seed: int, scale: float = 1.0) -> np.ndarray:
    """A random similarity [[s R, t], [0, 1]] as (R, t, s)."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    t = rng.normal(0, 10.0, 3)
    return R, t, scale


def perturbed_estimate(gt: Trajectory, seed: int, *, scale: float = 1.0, noise: float = 0.05,
                       rot_noise: float = 0.02, time_jitter: float = 0.004,
                       drop: float = 0.1) -> Trajectory:
    """``gt`` seen in another world frame (and scale), noisy, jittered in time, with gaps."""
    rng = np.random.default_rng(seed + 1000)
    R, t, s = random_rigid(seed, scale)
    keep = rng.random(len(gt)) > drop
    T = gt.T[keep]
    times = gt.t[keep] + rng.uniform(-time_jitter, time_jitter, keep.sum())
    p = T[:, :3, 3] + rng.normal(0, noise, (keep.sum(), 3))
    Rn = Rotation.from_rotvec(rng.normal(0, rot_noise, (keep.sum(), 3))).as_matrix()
    R_est = R.T @ T[:, :3, :3] @ Rn
    p_est = ((p - t) @ R) / s          # inverse of x -> s R x + t
    order = np.argsort(times)
    times, R_est, p_est = times[order], R_est[order], p_est[order]
    ok = np.concatenate([[True], np.diff(times) > 0])
    return Trajectory(times[ok], make_T(R_est[ok], p_est[ok]))


def to_evo(tr: Trajectory):
    """The same trajectory as an evo PoseTrajectory3D (oracle only)."""
    from evo.core.trajectory import PoseTrajectory3D

    q = tr.quaternions
    return PoseTrajectory3D(positions_xyz=tr.positions, orientations_quat_wxyz=q[:, [3, 0, 1, 2]],
                            timestamps=np.array(tr.t))


# ---- files in the formats vio-gym eval reads --------------------------------------

def write_euroc(path, tr, extra=True):
    q = tr.quaternions
    lines = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],"
             "q_RS_y [],q_RS_z []" + (",v_x,v_y,v_z,bw_x,bw_y,bw_z,ba_x,ba_y,ba_z" if extra else "")]
    for ti, pi, qi in zip(tr.t, tr.positions, q):
        row = [str(int(round(ti * 1e9)))] + [f"{v:.9f}" for v in (*pi, qi[3], qi[0], qi[1], qi[2])]
        if extra:
            row += ["0.0"] * 9
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")


def write_kitti(path, tr):
    rows = [" ".join(f"{v:.9e}" for v in T[:3, :].reshape(-1)) for T in tr.T]
    path.write_text("\n".join(rows) + "\n")


def stamp_msg(ts, t):
    sec = int(np.floor(t))
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))


def write_ros1_bag(path, tr):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                   "tf2_msgs/msg/TFMessage"))
    ty = ts.types
    p, q = tr.positions, tr.quaternions
    with Writer(path) as w:
        c_pose = w.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        c_odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_tf = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        for k, (ti, pi, qi) in enumerate(zip(tr.t, p, q)):
            hdr = ty["std_msgs/msg/Header"](seq=k, stamp=stamp_msg(ts, ti), frame_id="world")
            pose = ty["geometry_msgs/msg/Pose"](
                position=ty["geometry_msgs/msg/Point"](x=pi[0], y=pi[1], z=pi[2]),
                orientation=ty["geometry_msgs/msg/Quaternion"](x=qi[0], y=qi[1], z=qi[2], w=qi[3]))
            rec = int(round(ti * 1e9)) + 5_000_000   # record time differs from header.stamp
            w.write(c_pose, rec, ts.serialize_ros1(
                ty["geometry_msgs/msg/PoseStamped"](header=hdr, pose=pose), c_pose.msgtype))
            cov = np.zeros(36)
            odom = ty["nav_msgs/msg/Odometry"](
                header=hdr, child_frame_id="base",
                pose=ty["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=ty["geometry_msgs/msg/TwistWithCovariance"](
                    twist=ty["geometry_msgs/msg/Twist"](
                        linear=ty["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        angular=ty["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                    covariance=cov))
            w.write(c_odom, rec, ts.serialize_ros1(odom, c_odom.msgtype))
            tfs = []
            for child, dz in (("base", 0.0), ("camera", 1.0)):
                tfs.append(ty["geometry_msgs/msg/TransformStamped"](
                    header=hdr, child_frame_id=child,
                    transform=ty["geometry_msgs/msg/Transform"](
                        translation=ty["geometry_msgs/msg/Vector3"](x=pi[0], y=pi[1], z=pi[2] + dz),
                        rotation=ty["geometry_msgs/msg/Quaternion"](x=qi[0], y=qi[1], z=qi[2],
                                                                    w=qi[3]))))
            w.write(c_tf, rec, ts.serialize_ros1(ty["tf2_msgs/msg/TFMessage"](transforms=tfs),
                                                 c_tf.msgtype))


def evo_command(tool: str = "evo_ape") -> str:
    """An evo tool of the test extra, beside the interpreter when PATH lacks it (a missing
    one fails: it is part of the install)."""
    from _tools import installed_tool

    return installed_tool(tool)


def run_evo(tool: str, *args, home) -> str:
    """``TOOL ARGS`` (``evo_ape``, ``evo_rpe``) in a subprocess whose home is ``home`` (evo
    writes its settings file there on first use, never into the user's home); its stdout
    without evo's own "Initialized new settings" line."""
    import os
    import subprocess

    env = dict(os.environ, HOME=str(home), MPLBACKEND="Agg")
    out = subprocess.run([evo_command(tool), *map(str, args)], capture_output=True, text=True,
                         check=True, env=env).stdout
    return "\n".join(ln for ln in out.splitlines() if "Initialized new" not in ln) + "\n"
