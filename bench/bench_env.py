"""Stepping overhead of VioEnv: a full episode vs iterating the same cached frames directly.

Run: ``/work/venv/bin/python bench/bench_env.py [--duration 20] [--repeat 5]``

The frames of a synthetic tunnel are rendered into the frame cache first (once; the cache
root is ``VIO_GYM_CACHE`` or ``~/.cache/vio_gym``), then each variant plays every frame:

- ``views``: ``seq.images(i)`` (read-only views of the cache) and ``seq.imu_between`` —
  the lower bound, nothing is read;
- ``owned``: the same, plus a copy of both images into arrays the consumer owns — the
  least work that hands an agent its data (the environment must do this: it may not
  return buffers it keeps). This is the baseline of the <= 5 % target;
- ``env, do-nothing``: ``VioEnv`` (built once, outside the timed region; each episode is
  ``reset`` + every step) stepped by an agent answering NOT_INITIALIZED (with
  ``init_timeout=inf`` so the episode runs to the end);
- ``env, constant pose``: an agent answering one fixed OK pose: parsing, per-step
  alignment-free scoring and the failure rule run every frame;
- ``run_episode, do-nothing``: the do-nothing agent through ``run_episode`` (adds the
  runner's timing, scoring with vio_gym.metrics at the end).

Best of ``--repeat`` runs of each (variants interleaved), so machine load is seen by all.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from vio_gym.data import open_sequence
from vio_gym.env import VioEnv
from vio_gym.estimator import Estimate
from vio_gym.run import run_episode


def iterate_views(seq) -> None:
    times = seq.frame_times
    dt = times[1] - times[0]
    t_prev = times[0] - dt
    for i in range(len(seq)):
        cam0, cam1 = seq.images(i)
        seq.imu_between(t_prev, times[i])
        t_prev = times[i]


def iterate_owned(seq) -> None:
    times = seq.frame_times
    dt = times[1] - times[0]
    t_prev = times[0] - dt
    for i in range(len(seq)):
        cam0, cam1 = seq.images(i)
        np.array(cam0, copy=True)
        np.array(cam1, copy=True)
        seq.imu_between(t_prev, times[i])
        t_prev = times[i]


def env_episode(env, action) -> None:
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(action)
        done = term or trunc


class DoNothing:
    def reset(self, calibration, seed=None):
        pass

    def step(self, observation):
        return Estimate.not_initialized()

    def close(self):
        pass


def runner_episode(env) -> None:
    run_episode(env, DoNothing(), seed=0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of tunnel (20 Hz frames)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    seq = open_sequence("synthetic/tunnel", duration=args.duration)
    t = time.perf_counter()
    for i in range(len(seq)):
        seq.images(i)
    warm = time.perf_counter() - t
    n = len(seq)
    h, w = seq.calibration.cameras[0].height, seq.calibration.cameras[0].width
    print(f"synthetic/tunnel {args.duration:g} s: {n} frames {w}x{h} stereo, "
          f"cache filled/checked in {warm:.1f} s; load average {os.getloadavg()[0]:.1f}")

    nothing = Estimate.not_initialized().to_action()
    pose = Estimate(np.eye(4)).to_action()
    # built once (outside the timed region): construction interpolates the truth at the
    # frame times and builds the spaces, a per-sequence cost, not a per-step one
    env = VioEnv(seq, init_timeout=math.inf)
    variants = {
        "views": lambda: iterate_views(seq),
        "owned": lambda: iterate_owned(seq),
        "env, do-nothing": lambda: env_episode(env, nothing),
        "env, constant pose": lambda: env_episode(env, pose),
        "run_episode, do-nothing": lambda: runner_episode(env),
    }
    best = dict.fromkeys(variants, math.inf)
    for _ in range(args.repeat):
        for name, fn in variants.items():
            t = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t)
    base = best["owned"]
    print(f"\n{'variant':26s} {'total ms':>9s} {'us/frame':>9s} {'vs owned':>9s}")
    for name, v in best.items():
        print(f"{name:26s} {1e3 * v:9.1f} {1e6 * v / n:9.1f} {100 * (v / base - 1):+8.1f}%")
    overhead = best["env, do-nothing"] / base - 1
    print(f"\nenv overhead (do-nothing agent) vs owned frames: {100 * overhead:+.1f}% "
          f"(target <= 5%): {'met' if overhead <= 0.05 else 'NOT met'}; "
          f"load average {os.getloadavg()[0]:.1f}")
    seq.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
