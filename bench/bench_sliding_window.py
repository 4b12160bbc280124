"""Benchmark of the sliding-window optimiser on the synthetic tunnel: accuracy and speed.

Per seed, episodes through ``VioEnv`` + ``run_episode`` of

- ``sliding_window`` at nominal calibration, and with belief errors focal x 1.05 and
  R_IC 2 deg (``FocalLengthError``, ``ExtrinsicRotationError`` wrappers);
- with ``--occlusion``, a 30 % textured occlusion at d = 5 for ``sliding_window`` and
  ``msckf`` (the paper's comparison of the two paradigms);
- in the same run, the baseline ``dead_reckoning`` (IMU only, started from the true
  state: what the camera adds).

Reported: online ATE RMSE (SE(3)-aligned, m and % of the ground-truth path), final
(keyframe) trajectory ATE, coverage, and frames per second of ``estimator.step`` in
process CPU time (``time.process_time``: one core, BLAS runs one thread inside the
estimator) and in wall time, split into front-end (tracker) and back-end time.
Frames are rendered into the cache before timing.

Usage: ``.venv/bin/python bench/bench_sliding_window.py --duration 60 --seeds 0 1 2``
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from vio_gym_adapters.baselines import DeadReckoning
from vio_gym_adapters.sliding_window import SlidingWindow

from vio_gym.env import VioEnv
from vio_gym.run.episode import run_episode
from vio_gym.wrappers import ExtrinsicRotationError, FocalLengthError, Occlusion


class Timed:
    """Wraps an estimator: CPU and wall time of each step (and of its front-end)."""

    def __init__(self, inner):
        self.inner = inner
        self.cpu = self.wall = self.frontend_cpu = 0.0
        self.steps = 0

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
        self.cpu += time.process_time() - c
        self.wall += time.perf_counter() - w
        self.steps += 1
        return e

    def close(self):
        self.inner.close()

    def diagnostics(self):
        fn = getattr(self.inner, "diagnostics", None)
        return None if fn is None else fn()

    def final_trajectory(self):
        fn = getattr(self.inner, "final_trajectory", None)
        return None if fn is None else fn()


def episode(env, estimator, seed: int, path: float) -> dict:
    timed = Timed(estimator)
    res = run_episode(env, timed, seed=seed)
    m = res.metrics
    n = max(timed.steps, 1)
    return {
        "ate_rmse_m": m["ate_rmse"],
        "ate_percent_path": 100.0 * m["ate_rmse"] / path,
        "final_ate_rmse_m": m["final_ate_rmse"],
        "coverage": m["coverage"],
        "penalised_rmse_m": m["penalised_rmse"],
        "failed": bool(m["failed"]),
        "failure_reason": m.get("failure_reason"),
        "fps_cpu": timed.steps / max(timed.cpu, 1e-9),
        "fps_wall": timed.steps / max(timed.wall, 1e-9),
        "frontend_ms_cpu": 1e3 * timed.frontend_cpu / n,
        "backend_ms_cpu": 1e3 * (timed.cpu - timed.frontend_cpu) / n,
        "exception": res.exception,
    }


def run(duration: float, seed: int, perturbed: bool, occlusion: bool = False) -> dict:
    options = {"seed": seed, "duration": duration}
    env = VioEnv("synthetic/tunnel", sequence_options=options)
    seq = env.unwrapped.sequence
    for i in range(len(seq)):  # render into the frame cache first: not part of the timing
        seq.images(i)
    path = seq.ground_truth.path_length()
    out = {"seed": seed, "duration": duration, "path_m": path}
    out["sliding_window"] = episode(env, SlidingWindow(), seed, path)
    out["dead_reckoning"] = episode(env, DeadReckoning(init="truth"), seed, path)
    if perturbed:
        focal = FocalLengthError(VioEnv("synthetic/tunnel", sequence_options=options), scale=1.05)
        out["focal_1.05"] = episode(focal, SlidingWindow(), seed, path)
        rot = ExtrinsicRotationError(VioEnv("synthetic/tunnel", sequence_options=options), angle=2.0, axis="seed")
        out["R_IC_2deg"] = episode(rot, SlidingWindow(), seed, path)
    if occlusion:
        from vio_gym_adapters.msckf import Msckf

        def occluded():
            return Occlusion(VioEnv("synthetic/tunnel", sequence_options=options), rate=0.3, dynamics=5.0)

        out["occlusion_30_d5"] = episode(occluded(), SlidingWindow(), seed, path)
        out["msckf"] = episode(env, Msckf(), seed, path)
        out["msckf_occlusion_30_d5"] = episode(occluded(), Msckf(), seed, path)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--no-perturbed", action="store_true", help="skip the focal / R_IC runs")
    ap.add_argument("--occlusion", action="store_true",
                    help="also 30 %% textured occlusion at d = 5, for sliding_window and msckf")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    args = ap.parse_args()
    rows = []
    for seed in args.seeds:
        r = run(args.duration, seed, not args.no_perturbed, args.occlusion)
        rows.append(r)
        s, d = r["sliding_window"], r["dead_reckoning"]
        line = (
            f"seed {seed}: path {r['path_m']:.1f} m | sliding_window ATE {s['ate_rmse_m']:.4f} m "
            f"({s['ate_percent_path']:.3f} %), final {s['final_ate_rmse_m']:.4f} m, coverage "
            f"{s['coverage']:.3f}, {s['fps_cpu']:.1f} fps CPU (front-end {s['frontend_ms_cpu']:.1f} ms + "
            f"back-end {s['backend_ms_cpu']:.1f} ms) / {s['fps_wall']:.1f} fps wall"
            f" | dead reckoning ATE {d['ate_rmse_m']:.3f} m"
        )
        for key in ("focal_1.05", "R_IC_2deg", "occlusion_30_d5", "msckf", "msckf_occlusion_30_d5"):
            if key in r:
                q = r[key]
                line += (f" | {key} ATE {q['ate_rmse_m']:.4f} m ({q['ate_percent_path']:.3f} %), coverage "
                         f"{q['coverage']:.2f}, penalised {q['penalised_rmse_m']:.3f} m"
                         + (f", failed ({q['failure_reason']})" if q["failed"] else ""))
        print(line, flush=True)
    ates = np.array([r["sliding_window"]["ate_percent_path"] for r in rows])
    print(f"mean ATE {ates.mean():.3f} % of path, max {ates.max():.3f} %")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
