"""The ORB-SLAM3 worker process: owns one ``pyorbslam3.Slam`` and answers over a socket.

Started by :class:`~vio_gym_adapters.orbslam3.process.SlamProcess` as
``python -m vio_gym_adapters.orbslam3.worker FD LOG``: requests and replies are pickled
tuples on the inherited socket ``FD``; ORB-SLAM3's own console output (C++ ``cout`` and
``cerr``) goes to the file ``LOG``, so it can neither corrupt the channel nor flood the
parent. ORB-SLAM3 calls ``exit()`` on a bad settings file, and may crash: that kills only
this process, which the parent sees as a closed socket and an exit code.

Requests: ``("open", vocab, settings)``, ``("track", t, left, right, imu)``,
``("finish", trajectory_path)``, ``("quit",)``. Replies: ``("ok", payload)`` or
``("error", message)``.
"""

from __future__ import annotations

import os
import sys
from multiprocessing.connection import Connection

import numpy as np


def _redirect_output(log_path: str) -> None:
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def serve(conn: Connection) -> None:
    import pyorbslam3

    slam = None
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            break
        kind = msg[0]
        try:
            if kind == "open":
                _, vocab, settings = msg
                slam = pyorbslam3.Slam(vocab, settings, pyorbslam3.Sensor.IMU_STEREO, use_viewer=False)
                conn.send(("ok", None))
            elif kind == "track":
                _, t, left, right, imu = msg
                r = slam.track_stereo(left, right, t, imu=imu)
                pose = np.asarray(r.pose_wc, dtype=np.float64) if r.pose_valid else None
                conn.send(("ok", (int(r.state), bool(r.pose_valid), pose, int(r.num_tracked_points),
                                  float(slam.time_from_imu_init()), bool(slam.map_changed()))))
            elif kind == "finish":
                _, path = msg
                slam.shutdown()
                slam.save_trajectory_euroc(path)
                conn.send(("ok", path))
            elif kind == "quit":
                if slam is not None and not slam.is_shutdown():
                    slam.shutdown()
                conn.send(("ok", None))
                break
            else:
                conn.send(("error", f"unknown request {kind!r}"))
        except Exception as exc:  # a Python-level error: report it, keep serving
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        sys.stdout.flush()


def main(argv: list[str]) -> int:
    fd, log_path = int(argv[1]), argv[2]
    _redirect_output(log_path)
    conn = Connection(fd)
    try:
        serve(conn)
    finally:
        conn.close()
    # skip interpreter teardown: ORB-SLAM3's static destructors can crash after shutdown
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
