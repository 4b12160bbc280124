"""Benchmark of the sliding-window optimiser on the synthetic tunnel: accuracy and time per frame.

Per seed, episodes through ``VioEnv`` + ``run_episode`` of

- ``sliding_window`` with its defaults (the window solve spread over frames: 2 LM
  iterations on the keyframe's frame, 2 on each following frame, the marginalisation on
  the next frame);
- the same estimator solving each keyframe's window in full on the keyframe's own frame
  (``keyframe_iterations`` = the whole budget, every IMU re-integration at once): the
  baseline of the real-time change, measured in the same run;
- the settings of the estimator's version 3 (every frame matched into cam1, not only
  the keyframes): the baseline of version 4's speed-up, measured in the same run (both on
  the current code, so the preintegration and solver speed-ups of version 4 are in both);
- ``dead_reckoning`` (IMU only, from the true state: what the camera adds);
- with ``--perturbed``, belief errors focal x 1.05 and R_IC 2 deg.

Reported: online ATE RMSE (SE(3)-aligned, m and % of the ground-truth path), final
(keyframe) trajectory ATE, coverage, and the time of every ``estimator.step`` in process
CPU time (``time.process_time``: one core, BLAS runs one thread inside the estimator):
mean frames per second, 99th percentile and maximum frame time, share of frames above
50 ms (a 20 Hz camera's budget). The estimator is deterministic, so each episode is
played ``--repeat`` times (the estimates checked identical, bit for bit) and each frame's
time is its least over the repeats: on a machine shared with other jobs that is the least
disturbed measure of the frame's own work (as ``bench_env.py`` does). The plays of the
configurations are interleaved (A B C A B C ...), so a slow spell of the machine, which on
this host lasts minutes, falls on all of them; a fixed reference workload timed before each
round shows how much the machine's speed moved. Frames are rendered into the cache before
timing.

Usage: ``.venv/bin/python bench/bench_sliding_window.py --duration 60 --seeds 0 1 2 [--workers 3] [--dry-run]``;
writes the ``sliding_window`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from vio_gym_adapters.baselines import DeadReckoning
from vio_gym_adapters.sliding_window import SlidingWindow, SlidingWindowConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.env import VioEnv  # noqa: E402
from vio_gym.run.episode import run_episode  # noqa: E402
from vio_gym.wrappers import ExtrinsicRotationError, FocalLengthError  # noqa: E402

#: frames at the start excluded from the frame-time statistics: the initialiser's window
#: (its one moving alignment) and the bootstrap, a one-off start-up cost
WARMUP_FRAMES = 30

#: the defaults of sliding_window version 3 that version 4 changed (the speed-up's baseline)
VERSION_3 = {"stereo_on_keyframes": False}


class Timed:
    """Wraps an estimator: process CPU and wall time of every step (and CPU of its front-end)."""

    def __init__(self, inner):
        self.inner = inner
        self.step_cpu: list[float] = []
        self.wall = 0.0
        self.frontend_cpu = 0.0

    @property
    def cpu(self) -> float:
        """Process CPU time of all steps so far (s)."""
        return float(sum(self.step_cpu))

    @property
    def steps(self) -> int:
        return len(self.step_cpu)

    def reset(self, calibration, seed=None):
        self.inner.reset(calibration, seed)
        tracker = getattr(self.inner, "_tracker", None)
        if tracker is not None:
            track = tracker.track

            def timed_track(*a, **k):
                c = time.process_time()
                out = track(*a, **k)
                self.frontend_cpu += time.process_time() - c
                return out

            tracker.track = timed_track

    def bind_ground_truth(self, *a, **k):
        fn = getattr(self.inner, "bind_ground_truth", None)
        if fn is not None:
            fn(*a, **k)

    def step(self, obs):
        c, w = time.process_time(), time.perf_counter()
        e = self.inner.step(obs)
        self.step_cpu.append(time.process_time() - c)
        self.wall += time.perf_counter() - w
        return e

    def close(self):
        self.inner.close()

    def diagnostics(self):
        fn = getattr(self.inner, "diagnostics", None)
        return None if fn is None else fn()

    def final_trajectory(self):
        fn = getattr(self.inner, "final_trajectory", None)
        return None if fn is None else fn()


def play(env, make, seed: int):
    """One play of the episode: its result, the CPU time of every step and of the front end."""
    timed = Timed(make())
    res = run_episode(env, timed, seed=seed)
    return res, np.array(timed.step_cpu), timed.frontend_cpu


def summarize(plays: list, path: float) -> dict:
    """Accuracy of the first play, frame times the least of each frame over the plays (the
    plays must agree bit for bit)."""
    res, times, frontend = plays[0]
    for other, step, _ in plays[1:]:
        assert np.array_equal(other.record.pose, res.record.pose, equal_nan=True), "not deterministic"
        times = np.minimum(times, step)
    m = res.metrics
    ms = 1e3 * times
    steady = ms[WARMUP_FRAMES:] if len(ms) > WARMUP_FRAMES else ms
    return {
        "ate_rmse_m": m["ate_rmse"],
        "ate_percent_path": 100.0 * m["ate_rmse"] / path,
        "final_ate_rmse_m": m["final_ate_rmse"],
        "coverage": m["coverage"],
        "failed": bool(m["failed"]),
        "failure_reason": m.get("failure_reason"),
        "fps_cpu": len(ms) / max(ms.sum() / 1e3, 1e-9),
        "p99_ms": float(np.percentile(steady, 99)),
        "max_ms": float(steady.max()),
        "over_50ms": float(np.mean(steady > 50.0)),
        "frontend_ms": 1e3 * frontend / max(len(ms), 1),
        "exception": res.exception,
    }


def reference_ms(seq) -> float:
    """CPU time of a fixed piece of work (KLT of 150 corners between two frames of the
    sequence, a 150 x 150 solve), least of 5: how fast the shared machine is right now."""
    import cv2

    k = min(100, len(seq) - 2)
    a, b = seq.images(k)[0], seq.images(k + 1)[0]
    pts = cv2.goodFeaturesToTrack(a, 150, 0.01, 15).astype(np.float32)
    M = np.random.default_rng(0).normal(size=(150, 150)) + 150 * np.eye(150)
    best = np.inf
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        for _ in range(5):
            c = time.process_time()
            cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(15, 15), maxLevel=3)
            np.linalg.solve(M, np.ones(150))
            best = min(best, time.process_time() - c)
    finally:
        cv2.setNumThreads(threads)
    return 1e3 * best


def run(duration: float, seed: int, perturbed: bool, repeat: int = 3) -> dict:
    options = {"seed": seed, "duration": duration}
    env = VioEnv("synthetic/tunnel", sequence_options=options)
    seq = env.unwrapped.sequence
    for i in range(len(seq)):  # render into the frame cache first: not part of the timing
        seq.images(i)
    path = seq.ground_truth.path_length()
    whole = SlidingWindowConfig().window_solver.max_iterations
    out = {"seed": seed, "duration": duration, "path_m": path, "reference_ms": []}
    makers = {
        "sliding_window": SlidingWindow,
        "whole_solve": lambda: SlidingWindow(keyframe_iterations=whole, repropagations_per_frame=10**6),
        "version_3": lambda: SlidingWindow(**VERSION_3),
    }
    plays: dict[str, list] = {k: [] for k in makers}
    # the plays of the configurations interleaved (A B C A B C ...), so a slow spell of
    # the shared machine falls on all of them and each frame's least time is taken over
    # plays minutes apart
    for _ in range(repeat):
        out["reference_ms"].append(reference_ms(seq))
        for key, make in makers.items():
            plays[key].append(play(env, make, seed))
    out["reference_ms"].append(reference_ms(seq))
    for key in makers:
        out[key] = summarize(plays[key], path)
    out["dead_reckoning"] = summarize([play(env, lambda: DeadReckoning(init="truth"), seed)], path)
    if perturbed:
        focal = FocalLengthError(VioEnv("synthetic/tunnel", sequence_options=options), scale=1.05)
        out["focal_1.05"] = summarize([play(focal, SlidingWindow, seed)], path)
        rot = ExtrinsicRotationError(VioEnv("synthetic/tunnel", sequence_options=options), angle=2.0, axis="seed")
        out["R_IC_2deg"] = summarize([play(rot, SlidingWindow, seed)], path)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--perturbed", action="store_true", help="also the focal / R_IC belief errors")
    ap.add_argument("--repeat", type=int, default=3, help="plays per episode (each frame's least time)")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    ap.add_argument("--workers", type=int, default=1,
                    help="seeds played in this many processes at once (each times its own process CPU)")
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    jobs = [(args.duration, seed, args.perturbed, args.repeat) for seed in args.seeds]
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as ex:
            results = list(ex.map(run, *zip(*jobs)))
    else:
        results = (run(*job) for job in jobs)
    rows = []
    for seed, r in zip(args.seeds, results):
        rows.append(r)
        s, w = r["sliding_window"], r["whole_solve"]
        print(f"seed {seed}: ATE {s['ate_rmse_m']:.4f} m ({s['ate_percent_path']:.3f} %), {s['fps_cpu']:.1f} fps, "
              f"p99 {s['p99_ms']:.1f} ms | whole solve: ATE {w['ate_rmse_m']:.4f} m, {w['fps_cpu']:.1f} fps, "
              f"p99 {w['p99_ms']:.1f} ms", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    labels = {"sliding_window": "sliding_window (defaults)", "whole_solve": "whole solve on the keyframe (baseline)",
              "version_3": "version 3 settings (baseline)",
              "dead_reckoning": "dead_reckoning", "focal_1.05": "focal x 1.05 (belief)", "R_IC_2deg": "R_IC 2 deg (belief)"}
    table_rows = []
    for r in rows:
        for key, label in labels.items():
            if key not in r:
                continue
            q = r[key]
            timing = ["-"] * 4 if key == "dead_reckoning" else [
                f"{q['fps_cpu']:.1f}", f"{q['p99_ms']:.1f} ms", f"{q['max_ms']:.0f} ms", f"{100 * q['over_50ms']:.1f} %"]
            table_rows.append([r["seed"], label, f"{q['ate_rmse_m']:.4f} m", f"{q['ate_percent_path']:.3f} %",
                               f"{q['final_ate_rmse_m']:.4f} m", f"{q['coverage']:.2f}"] + timing
                              + [("failed: " + str(q["failure_reason"])) if q["failed"] else "ok"])
    sw = [r["sliding_window"] for r in rows]
    base = [r["whole_solve"] for r in rows]
    fps_min = min(q["fps_cpu"] for q in sw)
    p99_max = max(q["p99_ms"] for q in sw)
    ate_now = np.mean([q["ate_percent_path"] for q in sw])
    ate_base = np.mean([q["ate_percent_path"] for q in base])
    v3 = [r["version_3"] for r in rows]
    ate_v3 = np.mean([q["ate_percent_path"] for q in v3])
    speed = np.mean([q["fps_cpu"] for q in sw]) / np.mean([q["fps_cpu"] for q in v3])
    c = SlidingWindowConfig()
    refs = [x for r in rows for x in r["reference_ms"]]
    ref_lo, ref_hi = min(refs), max(refs)
    body = f"""## Sliding-window optimiser (`bench/bench_sliding_window.py`)

Defaults of `SlidingWindowConfig` (front end {c.tracker.max_features} features, {c.tracker.klt_window} px KLT window; window {c.window_size} keyframes, a keyframe every
{c.keyframe_min_interval:g}-{c.keyframe_max_interval:g} s by parallax {c.keyframe_parallax:g} px / tracked
landmarks < {c.keyframe_min_tracked}, Huber {c.huber:g} sigma at {c.pixel_sigma:g} px,
{c.window_solver.max_iterations} LM iterations per window solve ({c.keyframe_iterations} on the keyframe's
frame, {c.followup_iterations} on each following one), {c.tracking_iterations} per motion-only frame
solve, IMU-prediction gate {c.prediction_gate:g} sigma), nominal calibration, default synthetic tunnel ({args.duration:g} s), one episode
per seed through `VioEnv` + `run_episode`; frames rendered into the cache before timing.
Baselines in the same run: the same estimator solving each keyframe's window in full on
the keyframe's own frame (the scheduling before the real-time change), the settings of
version 3 (every frame matched into cam1: the baseline of version 4's speed-up, which
matches only keyframes) and `dead_reckoning` from the true state. ATE: online trajectory, SE(3)-aligned; "final" is
the keyframe trajectory from `final_trajectory()`. Frame times are process CPU time of
`estimator.step` (one core), each frame's least over {args.repeat} identical plays of
the episode (the estimates agree bit for bit), p99 / max / share over 50 ms without the
first {WARMUP_FRAMES} frames (the initialiser's window and bootstrap); the plays of the
three configurations interleaved, so a slow spell of the shared machine falls on all of
them. Load average {load0:.1f} at the start{f'; the seeds played in {args.workers} processes at once' if args.workers > 1 else ''}.
A fixed reference workload (KLT of 150 corners between two frames and a 150 x 150 solve,
CPU time, least of 5) measured before each round of plays took {ref_lo:.2f}-{ref_hi:.2f} ms
over the run: how much the machine's speed moved while it ran.

{table(["seed", "run", "online ATE", "% of path", "final ATE", "coverage", "fps (CPU, mean)", "p99 frame", "max frame", "frames > 50 ms", "outcome"], table_rows, "llrrrrrrrrl")}

- Mean >= 40 frames/s CPU on every seed: **{"met" if fps_min >= 40 else "not met"}** (lowest {fps_min:.1f}).
- p99 frame time <= 50 ms on every seed: **{"met" if p99_max <= 50 else "not met"}** (highest {p99_max:.1f} ms).
- ATE not worse than the whole-solve scheduling: mean {ate_now:.3f} % of path against
  {ate_base:.3f} % (**{"met" if ate_now <= ate_base * 1.05 else "not met"}**, 5 % allowance for the
  estimator's run-to-run spread).
- Against the version 3 settings in the same run: mean fps x {speed:.2f}, mean ATE
  {ate_now:.3f} % of path against {ate_v3:.3f} % (**{"not worse" if ate_now <= ate_v3 * 1.05 else "worse"}**).
"""
    publish("sliding_window", body, args, script=__file__, estimators=["sliding_window", "dead_reckoning"])


if __name__ == "__main__":
    main()
