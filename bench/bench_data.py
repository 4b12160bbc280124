"""Bag source throughput vs a bare rosbags loop, and frame-cache reads vs the bag.

Writes a CERBERUS-like bag (720x540 mono8 stereo at 20 Hz, IMU at 200 Hz) with rosbags,
then, in the same process and on the same bag:

- baseline: a bare ``AnyReader`` loop deserialising every camera and IMU message and
  reshaping the image buffers (what any rosbags user writes);
- bag source: ``BagSequence`` opening the bag with a cold frame cache (one pass that
  reads IMU, pairs stereo frames by stamp and decodes them into the cache), then every
  frame read;
- bag source streaming without cache (``cache=False``, ``iter_images``);
- cache reads: a second open of the same bag (warm cache) reading every frame as a copy.

Each measurement is the best of ``--repeat`` runs (the machine is shared: the best run
is the least disturbed). Rates are stereo frames per second.

Usage: ``.venv/bin/python bench/bench_data.py [--frames 200] [--repeat 5] [--dry-run]``; writes the
``data`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402


def _clock() -> float:
    """CPU seconds of this process (all its threads): on a shared, overloaded machine the
    wall clock mostly measures the other tenants; ``--wall`` switches to it."""
    return time.perf_counter() if WALL else time.process_time()


WALL = False


def make_sequence(n: int):
    from vio_gym.calibration import Calibration, CameraCalibration
    from vio_gym.data.memory import ArraySequence
    from vio_gym.geometry import make_T

    rng = np.random.default_rng(0)
    W, H = 720, 540
    base = rng.integers(0, 256, (H + 64, W + 64), dtype=np.uint8)
    frames = np.empty((n, 2, H, W), np.uint8)
    for i in range(n):
        frames[i, 0] = base[i % 64: i % 64 + H, :W]
        frames[i, 1] = base[i % 64: i % 64 + H, 8: 8 + W]
    t0 = 1_600_000_000_000_000_000
    ft = (t0 + np.arange(n) * 50_000_000) / 1e9
    ti = (t0 + np.arange(n * 10) * 5_000_000) / 1e9
    imu = np.c_[ti, rng.normal(size=(n * 10, 6))]
    cam = CameraCalibration(W, H, (348.13, 348.13, 353.86, 264.06), name="cam0")
    cal = Calibration(cameras=(cam, cam.replace(T_B_C=make_T(np.eye(3), [0.0994, 0, 0]), name="cam1")))
    return ArraySequence(ft, frames, imu, cal, id="bench/cerberus_like")


def bare_loop(path: Path) -> tuple[float, int]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    t = _clock()
    n_img = 0
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        conns = [c for c in reader.connections if c.topic.startswith("/alphasense_driver_ros/")]
        for conn, _ts, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == "sensor_msgs/msg/Image":
                msg.data.reshape(msg.height, msg.width)
                n_img += 1
            elif conn.msgtype == "sensor_msgs/msg/CompressedImage":
                import cv2

                cv2.imdecode(msg.data, cv2.IMREAD_UNCHANGED)
                n_img += 1
    return _clock() - t, n_img // 2


def source_cold(path: Path, cache_dir: Path) -> tuple[float, int]:
    from vio_gym.data.rosbag import BagSequence

    shutil.rmtree(cache_dir, ignore_errors=True)
    t = _clock()
    seq = BagSequence(path)
    s = 0
    for i in range(len(seq)):
        a, b = seq.images(i)
        s += int(a[0, 0]) + int(b[0, 0])
    dt = _clock() - t
    n = len(seq)
    seq.close()
    return dt, n


def source_stream(path: Path) -> tuple[float, int]:
    from vio_gym.data.rosbag import BagSequence

    t = _clock()
    seq = BagSequence(path, cache=False)
    n = sum(1 for _ in seq.iter_images())
    dt = _clock() - t
    seq.close()
    return dt, n


def cache_reads(path: Path) -> tuple[float, int]:
    from vio_gym.data.rosbag import BagSequence

    seq = BagSequence(path)  # warm: the previous cold run filled the cache
    t = _clock()
    for i in range(len(seq)):
        a, b = seq.images(i)
        a.copy(), b.copy()  # what VioEnv does for every observation
    dt = _clock() - t
    n = len(seq)
    seq.close()
    return dt, n


def interleaved(jobs, repeat: int) -> list[tuple[float, int]]:
    """Best time of each job over ``repeat`` rounds, the jobs taking turns within a round,
    so a burst of load from other tenants hits all of them alike."""
    best: list[tuple[float, int] | None] = [None] * len(jobs)
    for _ in range(repeat):
        for k, (fn, fargs) in enumerate(jobs):
            r = fn(*fargs)
            if best[k] is None or r[0] < best[k][0]:
                best[k] = r
    return best  # type: ignore[return-value]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--wall", action="store_true", help="wall-clock time instead of process CPU time")
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    global WALL
    WALL = args.wall
    from vio_gym.data.export import export_bag

    work = Path(tempfile.mkdtemp(prefix="vio_gym_bench_data_"))
    os.environ["VIO_GYM_CACHE"] = str(work / "cache")
    try:
        seq = make_sequence(args.frames)
        print(f"{'bag':<22} {'bare fps':>9} {'source fps':>11} {'ratio':>6} {'stream fps':>11} "
              f"{'ratio':>6} {'cache fps':>10} {'cache/bag':>10}")
        rows = []
        for label, kw in (("ros1 plain", dict(ros_version=1)),
                          ("ros1 lz4", dict(ros_version=1, compression="lz4")),
                          ("ros2 mcap", dict(ros_version=2)),
                          ("ros1 png", dict(ros_version=1, image_format="png"))):
            path = work / (label.replace(" ", "_") + (".bag" if kw["ros_version"] == 1 else ""))
            export_bag(seq, path, ground_truth_topic=None, **kw)
            bare_loop(path)  # warm the page cache
            (tb, nb), (tc, nc), (ts, ns), (tr, nr) = interleaved(
                [(bare_loop, (path,)), (source_cold, (path, work / "cache")), (source_stream, (path,)),
                 (cache_reads, (path,))], args.repeat)
            assert nb == nc == ns == nr == args.frames, (nb, nc, ns, nr)
            bare, src, stream, cache = nb / tb, nc / tc, ns / ts, nr / tr
            rows.append((label, bare, src, stream, cache))
            print(f"{label:<22} {bare:>9.0f} {src:>11.0f} {src / bare:>6.2f} {stream:>11.0f} "
                  f"{stream / bare:>6.2f} {cache:>10.0f} {cache / src:>10.1f}")
            shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink()
        missed = [r[0] for r in rows if not (r[2] / r[1] >= 0.8 and r[4] / r[2] >= 10)]
        ok = not missed
        table_rows = [[label, f"{bare:,.0f}", f"{src:,.0f}", f"**{src / bare:.2f}**", f"{stream / bare:.2f}",
                       f"{cache:,.0f}", f"**{cache / src:.0f}x**"] for label, bare, src, stream, cache in rows]
        body = f"""## Data: bag source and frame cache (`bench/bench_data.py`)

A CERBERUS-like recording ({args.frames} stereo pairs 720x540 mono8 at 20 Hz, IMU at
200 Hz, topics `/alphasense_driver_ros/{{cam0,cam1,imu}}`) written by rosbags as ROS 1
plain, ROS 1 lz4, ROS 2 MCAP and ROS 1 with png `CompressedImage`s; in the same process,
on the same bag (page cache warm), the jobs take turns round by round and each keeps its
best of {args.repeat}; {"wall clock" if WALL else "process CPU time"}, load average
{load0:.1f} at the start. **bare** (baseline): `AnyReader` + `deserialize` of every
camera and IMU message, image buffers reshaped (png: `cv2.imdecode`); **source**:
`BagSequence(path)` with a cold cache, then every frame read; **stream**:
`BagSequence(path, cache=False)` + `iter_images()`; **cache**: a second
`BagSequence(path)` (warm) reading every frame and copying it. Rates are stereo frames
per second.

{table(["bag", "bare", "source", "source / bare", "stream / bare", "cache", "cache / source"], table_rows)}

Targets: bag source >= 0.8x the bare loop and cache reads >= 10x the bag source:
**{"met on every bag" if ok else "not met on " + ", ".join(missed)}**.
"""
        publish("data", body, args, script=__file__, synthetic=False)
        return 0
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
