"""Benchmark of the synthetic tunnel: rendering speed and frame-cache reads.

Run: ``.venv/bin/python bench/bench_synthetic.py [--frames 40] [--wall] [--dry-run]``; writes the
``synthetic`` section of ``bench/RESULTS.md``.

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
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402


def _timer(wall: bool):
    return time.perf_counter if wall else time.process_time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--preset", default="tunnel")
    ap.add_argument("--wall", action="store_true", help="time wall clock instead of CPU time")
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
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
        fracs = [r.last_exact_fraction for r in renderers]
    clock_name = "wall clock" if args.wall else "process CPU time"
    rows = [[f"{args.preset}, {clock_name}", f"{fast / n * 1e3:.1f} ms/pair = **{n / fast:.1f} pairs/s**",
             f"{exact / n * 1e3:.1f} ms ({n / exact:.1f}/s)", f"{read / n * 1e3:.3f} ms/pair",
             f"**{fast / read:.0f}x**"]]
    body = f"""## Synthetic tunnel (`bench/bench_synthetic.py`)

{n} stereo pairs 720x540 of `synthetic/{args.preset}` (seed 0) spread over the 60 s
sequence, on one core (`cv2.setNumThreads(1)`), sensor noise on; {clock_name}, load
average {load0:.1f} at the start. Baselines in the same run: (a) the reference renderer
that computes every pixel from its own ray (`Renderer.render(..., exact=True)`), (b)
rendering vs reading the same frames back from the frame cache through a fresh sequence
object (which builds no renderer), copying each pair.

{table(["preset, clock", "render (production)", "render exact (baseline)", "cache read", "read vs render"], rows)}

Targets: >= 10 stereo pairs/s on one core (aim 20): **{"met" if n / fast >= 10 else "not met"}**;
cache read >= 10x faster than rendering: **{"met" if fast / read >= 10 else "not met"}**. The
production path recomputed {np.mean(fracs) * 100:.1f} % of the pixels of the last frame
exactly (edges, joints, duct silhouette, occlusions, image border). One-time cost per
process: camera ray grids and the rock atlas, {setup:.1f} s here.
"""
    publish("synthetic", body, args, script=__file__)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
