"""Benchmark of the perturbation wrappers against the unwrapped environment, same run.

1. Occlusion: time to composite the occluder into one 720x540 stereo pair (both
   cameras), per style and rate, against copying the pair (the least any pixel-changing
   wrapper must do).
2. The whole environment: stepping the synthetic tunnel (720x540 stereo, 200 Hz IMU,
   frames read from the warm frame cache) unwrapped, then wrapped in every measurement
   wrapper, each at a paper-like level; the overhead is the extra time per step.
   Each wrapper alone is timed as well.

Run: /work/venv/bin/python bench/bench_wrappers.py [--duration 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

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
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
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


def step_time(env, actions, repeats: int) -> float:
    """Best mean seconds per step over whole episodes (actions precomputed)."""

    def episode():
        obs, _ = env.reset(seed=0)
        k = 0
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(actions[min(k, len(actions) - 1)])
            k += 1
            done = term or trunc
        episode.steps = k

    episode.steps = 0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        episode()
        best = min(best, (time.perf_counter() - t0) / episode.steps)
    return best


def bench_stack(duration: float, repeats: int) -> tuple[float, list[tuple[str, float, float]]]:
    import gymnasium as gym

    import vio_gym  # noqa: F401
    from vio_gym.wrappers import perturb
    from vio_gym.wrappers.testing import truth_action

    def make():
        return gym.make("vio_gym/SyntheticTunnel-v0", sequence_options={"duration": duration}).unwrapped

    env = make()
    actions = [truth_action(env, t) for t in env.frame_times]
    step_time(env, actions, 1)  # warm the frame cache (renders once)
    base = step_time(env, actions, repeats)
    rows = []
    for entry in MEASUREMENT_STACK:
        one = perturb(make(), [entry])
        t = step_time(one, actions, repeats)
        rows.append((f"{entry['name']} {({k: v for k, v in entry.items() if k != 'name'})}", t * 1e3, (t - base) / base))
    stack = perturb(make(), MEASUREMENT_STACK)
    t = step_time(stack, actions, repeats)
    rows.append(("all measurement wrappers stacked", t * 1e3, (t - base) / base))
    # the stack without the two per-pixel random/convolution stressors
    light = [e for e in MEASUREMENT_STACK if e["name"] not in ("ImageNoise", "MotionBlur")]
    t = step_time(perturb(make(), light), actions, repeats)
    rows.append(("stack without ImageNoise and MotionBlur", t * 1e3, (t - base) / base))
    return base, rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"load average: {os.getloadavg()[0]:.2f} (2 cores)")
    print("\n1. Occlusion per 720x540 stereo pair (best of repeats, 200 frames each)")
    for name, ms, ratio in bench_occlusion(args.repeats):
        print(f"  {name:42s} {ms:7.3f} ms   x{ratio:6.1f} of a pair copy")
    base, rows = bench_stack(args.duration, args.repeats)
    print(f"\n2. Environment step, synthetic tunnel {args.duration:g} s, 720x540 stereo")
    print(f"  {'unwrapped VioEnv (baseline)':42s} {base * 1e3:7.3f} ms")
    for name, ms, overhead in rows:
        print(f"  {name[:60]:60s} {ms:7.3f} ms   overhead {overhead * 100:+6.1f} %")


if __name__ == "__main__":
    main()
