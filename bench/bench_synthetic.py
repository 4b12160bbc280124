"""Benchmark of the synthetic tunnel: rendering speed and frame-cache reads.

Run: ``.venv/bin/python bench/bench_synthetic.py [--frames 40] [--wall]``

Measured on one core (OpenCV limited to one thread), as process CPU time by default
(``--wall`` for wall clock), on 720x540 stereo pairs of ``synthetic/tunnel`` (seed 0):

1. rendering: the production path (attributes on a half-resolution ray grid, exact at
   edges) against the baseline of computing every pixel from its own ray, same frames;
2. cache reads: the same frames read back from the on-disk frame cache by a fresh
   sequence object (a copy of each pair, as a consumer that keeps frames would make),
   against rendering them.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import cv2
import numpy as np


def _timer(wall: bool):
    return time.perf_counter if wall else time.process_time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--preset", default="tunnel")
    ap.add_argument("--wall", action="store_true", help="time wall clock instead of CPU time")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    clock = _timer(args.wall)
    with tempfile.TemporaryDirectory() as cache_dir:
        os.environ["VIO_GYM_CACHE"] = cache_dir
        from vio_gym.data import open_sequence

        seq = open_sequence(f"synthetic/{args.preset}", seed=0, duration=60.0, cache=False)
        idx = np.linspace(0, len(seq) - 1, args.frames).astype(int)
        t0 = clock()
        renderers = seq._get_renderers()
        setup = clock() - t0
        poses = [seq.pose(seq.frame_times[i]) for i in idx]

        def render_all(exact: bool) -> float:
            t = clock()
            for i, T in zip(idx, poses):
                for c, r in enumerate(renderers):
                    r.render(T, np.random.default_rng([0, 4, int(i), c]), exact=exact)
            return clock() - t

        render_all(False)  # warm-up
        fast = min(render_all(False) for _ in range(2))
        exact = render_all(True)
        # fill the cache, then read back through a fresh sequence (no renderer built)
        cached = open_sequence(f"synthetic/{args.preset}", seed=0, duration=60.0)
        for i in idx:
            cached.images(int(i))
        reader = open_sequence(f"synthetic/{args.preset}", seed=0, duration=60.0)
        t = clock()
        for i in idx:
            a, b = reader.images(int(i))
            np.array(a), np.array(b)
        read = clock() - t
        assert reader._renderers is None
        n = len(idx)
        print(f"preset {args.preset}, {n} stereo pairs 720x540, clock "
              f"{'wall' if args.wall else 'process CPU'}, load {os.getloadavg()[0]:.1f}")
        print(f"renderer setup (rays, atlas): {setup * 1e3:.0f} ms")
        print(f"render fast : {fast / n * 1e3:7.1f} ms/pair  {n / fast:7.1f} pairs/s")
        print(f"render exact: {exact / n * 1e3:7.1f} ms/pair  {n / exact:7.1f} pairs/s  "
              f"(fast is {exact / fast:.1f}x)")
        print(f"cache read  : {read / n * 1e3:7.3f} ms/pair  {n / read:7.0f} pairs/s  "
              f"({fast / read:.0f}x faster than rendering)")
        fracs = [r.last_exact_fraction for r in renderers]
        print(f"pixels recomputed exactly at edges (last frame): {np.mean(fracs) * 100:.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
