"""Stepping overhead of VioEnv: a full episode vs iterating the same cached frames directly.

Run: ``.venv/bin/python bench/bench_env.py [--duration 20] [--repeat 9] [--dry-run]``; writes the
``env`` section of ``bench/RESULTS.md``.

The frames of a synthetic tunnel are rendered into the frame cache first (once; the cache
root is ``VIO_GYM_CACHE`` or ``~/.cache/vio_gym``), then each variant plays every frame:

- ``views``: ``seq.images(i)`` (read-only views of the cache) and ``seq.imu_between`` —
  the lower bound, nothing is read;
- ``owned``: the same, plus a copy of both images into arrays the consumer owns and holds
  until the next frame — the least work that hands an agent its data (the environment must do this: it may not
  return buffers it keeps). This is the baseline of the <= 5 % target;
- ``env, do-nothing``: ``VioEnv`` (built once, outside the timed region; each episode is
  ``reset`` + every step) stepped by an agent answering NOT_INITIALIZED (with
  ``init_timeout=inf`` so the episode runs to the end);
- ``env, constant pose``: an agent answering one fixed OK pose: parsing, per-step
  alignment-free scoring and the failure rule run every frame;
- ``run_episode, do-nothing``: the do-nothing agent through ``run_episode`` (adds the
  runner's timing, scoring with vio_gym.metrics at the end).

Each frame is timed on its own and the best time of each frame over ``--repeat`` runs is
summed (variants interleaved in random order), so preemption by other jobs on a loaded
machine does not decide the comparison. ``run_episode`` is timed as a whole (best run),
and compared with the best whole run of the bare environment.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.data import open_sequence
from vio_gym.env import VioEnv
from vio_gym.estimator import Estimate
from vio_gym.run import run_episode

# Each variant returns the wall time of every frame (and of the reset, as frame -1), so the
# comparison can take, per frame, the best over repeats: under heavy machine load a whole
# 100 ms episode is always preempted somewhere, a single 0.2 ms frame mostly is not.


def iterate_views(seq) -> np.ndarray:
    times = seq.frame_times
    out = np.zeros(len(seq) + 1)
    t_prev = times[0] - (times[1] - times[0])
    clock = time.perf_counter
    for i in range(len(seq)):
        t0 = clock()
        cam0, cam1 = seq.images(i)
        seq.imu_between(t_prev, times[i])
        out[i + 1] = clock() - t0
        t_prev = times[i]
    return out


def iterate_owned(seq) -> np.ndarray:
    times = seq.frame_times
    out = np.zeros(len(seq) + 1)
    t_prev = times[0] - (times[1] - times[0])
    clock = time.perf_counter
    for i in range(len(seq)):
        t0 = clock()
        cam0, cam1 = seq.images(i)
        frame = (np.array(cam0, copy=True), np.array(cam1, copy=True), seq.imu_between(t_prev, times[i]))
        out[i + 1] = clock() - t0
        del frame
        t_prev = times[i]
    return out


def env_episode(env, action) -> np.ndarray:
    """Frame 0 is handed over by reset, frame i+1 by the step answering frame i."""
    out = np.zeros(len(env.sequence) + 1)
    clock = time.perf_counter
    t0 = clock()
    obs, _ = env.reset(seed=0)
    out[0] = clock() - t0
    i = 1
    while True:
        t0 = clock()
        obs, _, term, trunc, _ = env.step(action)
        out[i] = clock() - t0
        i += 1
        if term or trunc:
            return out


class DoNothing:
    def reset(self, calibration, seed=None):
        pass

    def step(self, observation):
        return Estimate.not_initialized()

    def close(self):
        pass


def runner_episode(env) -> np.ndarray:
    out = np.zeros(len(env.sequence) + 1)
    t0 = time.perf_counter()
    run_episode(env, DoNothing(), seed=0)
    out[0] = time.perf_counter() - t0  # one number: the whole episode
    return out


def _best(variants: dict, repeat: int) -> tuple[dict[str, float], dict[str, float]]:
    """Per variant: (sum over frames of each frame's best time over ``repeat`` runs,
    best whole-run time)."""
    frames = {name: None for name in variants}
    whole = dict.fromkeys(variants, math.inf)
    order = np.random.default_rng(0)
    for _ in range(repeat):
        for name in order.permutation(list(variants)):  # no variant always runs first
            times = variants[name]()
            frames[name] = times if frames[name] is None else np.minimum(frames[name], times)
            whole[name] = min(whole[name], float(times.sum()))
    return {name: float(v.sum()) for name, v in frames.items()}, whole


def _small_copy(seq):
    """The same timeline, IMU and truth with 32x24 frames (in memory)."""
    from vio_gym.data.memory import ArraySequence

    cal = seq.calibration
    cams = tuple(c.replace(width=32, height=24) for c in cal.cameras)
    frames = np.random.default_rng(0).integers(0, 256, (len(seq), 2, 24, 32), dtype=np.uint8)
    return ArraySequence(seq.frame_times, frames, seq.imu, cal.replace(cameras=cams),
                         seq.ground_truth, id=seq.id + "-small")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of tunnel (20 Hz frames)")
    ap.add_argument("--repeat", type=int, default=9)
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]

    seq = open_sequence("synthetic/tunnel", duration=args.duration)
    for i in range(len(seq)):
        seq.images(i)
    n = len(seq)
    h, w = seq.calibration.cameras[0].height, seq.calibration.cameras[0].width

    nothing = Estimate.not_initialized().to_action()
    pose = Estimate(np.eye(4)).to_action()
    # built once (outside the timed region): construction interpolates the truth at the
    # frame times and builds the spaces, a per-sequence cost, not a per-step one
    env = VioEnv(seq, init_timeout=math.inf)
    variants = {
        "views (lower bound)": lambda: iterate_views(seq),
        "owned (baseline)": lambda: iterate_owned(seq),
        "env, do-nothing agent": lambda: env_episode(env, nothing),
        "env, constant OK pose": lambda: env_episode(env, pose),
        "run_episode, do-nothing": lambda: runner_episode(env),
    }
    best, whole = _best(variants, args.repeat)
    base = best["owned (baseline)"]
    rows = []
    for name, v in best.items():
        if name == "run_episode, do-nothing":
            rows.append([name, "-", "-", f"{1e3 * whole[name]:.0f} ms "
                         f"({100 * (whole[name] / whole['env, do-nothing agent'] - 1):+.0f} % over the bare env)"])
        else:
            rows.append([name, f"{1e6 * v / n:.1f}", "-" if name.startswith("owned") else f"{100 * (v / base - 1):+.1f} %",
                         f"{1e3 * whole[name]:.0f} ms"])
    overhead = best["env, do-nothing agent"] / base - 1

    # The same episode on 32x24 frames isolates the environment's own per-step cost
    # (copies become negligible): env minus owned, in microseconds per step.
    small = _small_copy(seq)
    small_env = VioEnv(small, init_timeout=math.inf)
    b_small, _ = _best({
        "owned": lambda: iterate_owned(small),
        "env, do-nothing": lambda: env_episode(small_env, nothing),
        "env, constant pose": lambda: env_episode(small_env, pose),
    }, args.repeat)
    per_step = {k: 1e6 * (v - b_small["owned"]) / n for k, v in b_small.items() if k != "owned"}
    seq.close()
    body = f"""## Environment (`bench/bench_env.py`)

A full episode of `VioEnv` on `synthetic/tunnel` ({args.duration:g} s, {n} frames, {w}x{h}
stereo, 200 Hz IMU, all frames already in the frame cache) against iterating the same
cached frames directly, in the same process (wall clock, load average {load0:.1f} at the
start). `views` = `seq.images(i)` + `seq.imu_between` (read-only cache views);
`owned` = the same plus a copy of both images into arrays the consumer owns, the least
work that hands an agent its frame (the environment never returns a buffer it keeps):
**the baseline**; `env, do-nothing` = `reset` + every `step` with an agent answering
NOT_INITIALIZED (`init_timeout=inf`); `env, constant OK pose` adds action parsing,
per-step scoring and the failure rule; `run_episode` is the do-nothing agent through the
episode runner. Each frame is timed on its own and the best time of each frame over
{args.repeat} interleaved runs is summed; "whole run" is the best whole-episode time.

{table(["variant", "us / frame", "vs owned", "best whole run"], rows)}

Target "a full episode with a do-nothing agent costs <= 5 % more than iterating the same
cached frames": **{"met" if overhead <= 0.05 else "not met"}** ({100 * overhead:+.1f} %).
The same episode on 32x24 frames isolates the environment's own cost per step:
{per_step["env, do-nothing"]:+.1f} us with the do-nothing agent and
{per_step["env, constant pose"]:+.1f} us with an OK pose.
"""
    publish("env", body, args, script=__file__)
    return 0


if __name__ == "__main__":
    sys.exit(main())
