"""Benchmark of the perturbation wrappers against the unwrapped environment, same run.

1. Occlusion: time to composite the occluder into one 720x540 stereo pair (both
   cameras), per style and rate, against copying the pair (the least any pixel-changing
   wrapper must do).
2. The whole environment: stepping the synthetic tunnel (720x540 stereo, 200 Hz IMU,
   frames read from the warm frame cache) unwrapped, then wrapped in every measurement
   wrapper, each at a paper-like level; the overhead is the extra time per step.
   Each wrapper alone is timed as well.

Run: .venv/bin/python bench/bench_wrappers.py [--duration 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--wall", action="store_true", help="time wall clock instead of process CPU")
    args = ap.parse_args()
    global CLOCK
    if args.wall:
        CLOCK = time.perf_counter
    print(f"clock: {'wall (perf_counter)' if args.wall else 'process CPU time (process_time)'}")
    print(f"load average: {os.getloadavg()[0]:.2f} (2 cores)")
    print("\n1. Occlusion per 720x540 stereo pair (best of repeats, 200 frames each)")
    for name, ms, ratio in bench_occlusion(args.repeats):
        print(f"  {name:42s} {ms:7.3f} ms   x{ratio:6.1f} of a pair copy")
    base, rows = bench_stack(args.duration, args.repeats)
    print(f"\n2. Environment step, synthetic tunnel {args.duration:g} s, 720x540 stereo")
    print(f"  {'unwrapped VioEnv (baseline)':42s} {base * 1e3:7.3f} ms")
    for name, ms, overhead in rows:
        print(f"  {name[:60]:60s} {ms:7.3f} ms   overhead {overhead * 100:+7.1f} % (median of pairs)")


if __name__ == "__main__":
    main()
