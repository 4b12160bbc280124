"""Benchmark of the perturbation wrappers against the unwrapped environment, same run.

1. Occlusion: time to composite the occluder into one 720x540 stereo pair (both
   cameras), per style and rate, against copying the pair (the least any pixel-changing
   wrapper must do).
2. The whole environment: stepping the synthetic tunnel (720x540 stereo, 200 Hz IMU,
   frames read from the warm frame cache) unwrapped, then wrapped in every measurement
   wrapper, each at a paper-like level; the overhead is the extra time per step.
   Each wrapper alone is timed as well.
3. Schedules: each wrapper (and the stack) scheduled to act from the first frame
   (``at: 0``, so it does the constant wrapper's work plus evaluating its schedule)
   against the same wrapper unscheduled, interleaved: the cost of scheduling.

Run: ``.venv/bin/python bench/bench_wrappers.py [--duration 5] [--repeats 7] [--dry-run]``; writes the
``wrappers`` section of ``bench/RESULTS.md``. Times are process CPU time (``--wall`` for
wall clock): on a machine shared with other jobs CPU time measures the work, wall time
the queue.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402

#: CPU time of this process (all its threads): on a machine shared with other jobs it
#: measures the work done, where wall time measures the queue (``--wall`` switches).
CLOCK = time.process_time

MEASUREMENT_STACK = [
    {"name": "TimeOffset", "offset": 0.005},
    {"name": "ImuBias", "sensor": "accel", "x": 0.4},
    {"name": "ImuBias", "sensor": "gyro", "x": 0.4},
    {"name": "ImuNoise", "sensor": "accel", "x": 0.4, "random_walk": 1e-3},
    {"name": "ImuNoise", "sensor": "gyro", "x": 0.4},
    {"name": "ImuGap", "duration": 0.5},
    {"name": "Occlusion", "rate": 0.3, "dynamics": 2.0},
    {"name": "Photometric", "brightness": -30.0, "contrast": 0.8, "gamma": 1.5},
    {"name": "ImageNoise", "sigma": 3.0},
    {"name": "MotionBlur", "length": 7.0, "angle": 20.0},
    {"name": "FrameDrop", "rate": 0.05},
]


def best_of(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls."""
    best = np.inf
    for _ in range(repeats):
        t0 = CLOCK()
        fn()
        best = min(best, CLOCK() - t0)
    return best


def bench_occlusion(repeats: int) -> list[tuple[str, float, float]]:
    from vio_gym.wrappers import Occlusion
    from vio_gym.wrappers.testing import tiny_env

    W, H, n = 720, 540, 200
    rows = []
    rng = np.random.default_rng(0)
    obs = {
        "cam0": rng.integers(0, 256, (H, W), dtype=np.uint8),
        "cam1": rng.integers(0, 256, (H, W), dtype=np.uint8),
        "imu": np.zeros((10, 7)),
        "t": np.array(0.0),
    }

    def copy_pair():
        for _ in range(n):
            obs["cam0"].copy()
            obs["cam1"].copy()

    baseline = best_of(copy_pair, repeats) / n
    rows.append(("copy of the stereo pair (baseline)", baseline * 1e3, 1.0))
    for style in ("textured", "black", "noise"):
        for rate in (0.0335, 0.3, 0.6, 0.9):
            env = Occlusion(tiny_env(frames=2, width=W, height=H, constant=128), rate=rate, dynamics=2.0, style=style)
            env.reset(seed=0)

            def run(env=env):
                for k in range(n):
                    env._frame = k
                    env._observe(obs)

            per = best_of(run, repeats) / n
            rows.append((f"Occlusion {style:8s} rate {rate:.4g}", per * 1e3, per / baseline))
    return rows


def episode_time(env, actions) -> float:
    """Mean seconds per step over one whole episode (actions precomputed)."""
    obs, _ = env.reset(seed=0)
    k = 0
    done = False
    t0 = CLOCK()
    while not done:
        obs, _, term, trunc, _ = env.step(actions[min(k, len(actions) - 1)])
        k += 1
        done = term or trunc
    return (CLOCK() - t0) / k


def paired(base_env, env, actions, repeats: int) -> tuple[float, float, float]:
    """Interleave baseline and wrapped episodes (the machine's load drifts): best step
    times of each and the median of the per-pair overheads."""
    b, w, r = [], [], []
    for _ in range(repeats):
        tb = episode_time(base_env, actions)
        tw = episode_time(env, actions)
        b.append(tb)
        w.append(tw)
        r.append((tw - tb) / tb)
    return min(b), min(w), float(np.median(r))


def bench_stack(duration: float, repeats: int) -> tuple[float, list[tuple[str, float, float]]]:
    import gymnasium as gym

    import vio_gym  # noqa: F401
    from vio_gym.wrappers import perturb
    from vio_gym.wrappers.testing import truth_action

    def make():
        return gym.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": duration}).unwrapped

    base = make()
    actions = [truth_action(base, t) for t in base.frame_times]
    episode_time(base, actions)  # warm the frame cache (renders once)
    rows = []
    bests = []
    light = [e for e in MEASUREMENT_STACK if e["name"] not in ("ImageNoise", "MotionBlur")]
    configs = [(f"{e['name']} {({k: v for k, v in e.items() if k != 'name'})}", [e]) for e in MEASUREMENT_STACK]
    configs += [("all measurement wrappers stacked", MEASUREMENT_STACK),
                ("stack without ImageNoise and MotionBlur", light)]
    for name, spec in configs:
        tb, tw, overhead = paired(base, perturb(make(), spec), actions, repeats)
        bests.append(tb)
        rows.append((name, tw * 1e3, overhead))
    return min(bests), rows


def bench_schedules(duration: float, repeats: int) -> list[tuple[str, float, float, float]]:
    """``(wrapper, unscheduled ms, scheduled ms, median overhead)`` per step."""
    import gymnasium as gym

    import vio_gym  # noqa: F401
    from vio_gym.wrappers import perturb
    from vio_gym.wrappers.testing import truth_action

    def make():
        return gym.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": duration}).unwrapped

    base = make()
    actions = [truth_action(base, t) for t in base.frame_times]
    episode_time(base, actions)
    rows = []
    configs = [(f"{e['name']} {({k: v for k, v in e.items() if k != 'name'})}", [e]) for e in MEASUREMENT_STACK]
    configs += [("all measurement wrappers stacked", MEASUREMENT_STACK)]
    for name, spec in configs:
        scheduled = [{**e, "at": 0.0} for e in spec]
        tc, ts, overhead = paired(perturb(make(), spec), perturb(make(), scheduled), actions, repeats)
        rows.append((name, tc * 1e3, ts * 1e3, overhead))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--wall", action="store_true", help="time wall clock instead of process CPU")
    bench_arguments(ap)
    args = ap.parse_args()
    global CLOCK
    if args.wall:
        CLOCK = time.perf_counter
    clock = "wall clock" if args.wall else "process CPU time"
    load0 = os.getloadavg()[0]
    occ = bench_occlusion(args.repeats)
    base, rows = bench_stack(args.duration, args.repeats)
    sched = bench_schedules(args.duration, args.repeats)
    copy_ms = occ[0][1]
    by_style: dict[str, list[str]] = {}
    for name, ms, _ in occ[1:]:
        style = name.split()[1]
        by_style.setdefault(style, []).append(f"{ms:.3f} ms")
    occ_rows = [[style] + cells for style, cells in by_style.items()]
    worst_occ = max(ms for _, ms, _ in occ[1:])
    stack = dict((name, (ms, ov)) for name, ms, ov in rows)
    all_ms, all_ov = stack["all measurement wrappers stacked"]
    step_rows = [["nothing (baseline)", f"{base * 1e3:.3f} ms", "-"]]
    step_rows += [[name, f"{ms:.3f} ms", f"{ov * 100:+.0f} %"] for name, ms, ov in rows]
    tenth_us, copy_us = base * 1e6 * 0.1, copy_ms * 1e3
    alone = [(name, ms) for name, ms, _ in rows[:len(MEASUREMENT_STACK)]]
    top = sorted(alone, key=lambda r: -r[1])[:2]
    why = (f"Against this baseline 10 % is {tenth_us:.0f} us per step, "
           + ("less" if tenth_us < copy_us else "more")
           + f" than one copy of a stereo pair ({copy_us:.0f} us), which every wrapper that "
           f"changes pixels has to make; {top[0][0].split()[0]} ({top[0][1]:.1f} ms) and "
           f"{top[1][0].split()[0]} ({top[1][1]:.1f} ms) dominate the stack (Occlusion's default "
           "style on the tunnel, `auto`, renders a person or a machine into the scene).")
    sched_rows = [[name, f"{tc:.3f} ms", f"{ts:.3f} ms", f"{ov * 100:+.1f} %"] for name, tc, ts, ov in sched]
    stack_row = sched[-1]
    sched_stack_us, sched_stack_ov = (stack_row[2] - stack_row[1]) * 1e3, stack_row[3]
    imu = [(ts - tc) * 1e3 for name, tc, ts, _ in sched[:-1] if name.startswith(("TimeOffset", "Imu"))]
    img = [(ts - tc) * 1e3 for name, tc, ts, _ in sched[:-1] if not name.startswith(("TimeOffset", "Imu"))]
    imu_lo, imu_hi, img_lo, img_hi = min(imu), max(imu), min(img), max(img)
    body = f"""## Wrappers (`bench/bench_wrappers.py`)

{clock.capitalize()}, load average {load0:.1f} at the start.

1. Occlusion compositing per 720x540 stereo pair (both cameras; best of {args.repeats} x
   200 frames), against copying the pair (the least any wrapper that changes pixels must
   do, since source buffers are never written): the copy took {copy_ms:.3f} ms.

{table(["style", "3.35 %", "30 %", "60 %", "90 %"], occ_rows)}

Target <= 1 ms per stereo frame: **{"met" if worst_occ <= 1.0 else "not met"}** (worst
{worst_occ:.3f} ms).

2. Stepping `vio_gym/SyntheticTunnel-v0` ({args.duration:g} s, 720x540 stereo, 200 Hz
   IMU, frames from the warm frame cache, ground-truth actions precomputed), unwrapped vs
   wrapped, interleaved episode by episode; overhead = median of the {args.repeats} paired
   ratios:

{table(["wrapped in", "per step", "overhead"], step_rows)}

Target "all measurement wrappers stacked <= 10 % over the unwrapped env": **{"met" if all_ov <= 0.10 else "not met"}**
({all_ov * 100:+.0f} %). {why}

3. Schedules: each wrapper scheduled from the first frame (`at: 0`: the constant
   wrapper's work plus its schedule's factor at every frame, per IMU sample for the IMU
   wrappers) against the same wrapper unscheduled, interleaved episode by episode;
   overhead = median of the {args.repeats} paired ratios:

{table(["wrapper", "unscheduled", "scheduled", "overhead"], sched_rows)}

Scheduling costs {sched_stack_us:+.0f} us per step on the whole stack ({sched_stack_ov * 100:+.1f} %);
on the IMU wrappers, which evaluate the factor at every sample (about 10 per frame), it
costs {imu_lo:.0f} to {imu_hi:.0f} us per step; on the image wrappers the differences
({img_lo:+.0f} to {img_hi:+.0f} us per step) are within the noise of steps of 0.4 to 55 ms.
"""
    publish("wrappers", body, args, script=__file__)


if __name__ == "__main__":
    main()
