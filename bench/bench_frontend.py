"""The shared stereo front end on the synthetic tunnel: cost, and its errors against the truth.

On ``--frames`` frames of ``synthetic/tunnel`` (seed 0, frames from the cache):

1. cost per frame of ``StereoTracker.track`` (process CPU time, OpenCV on one thread)
   with the stereo match through the derotated view of cam1 (the default: any rotation
   between the cameras) against matching the raw pair (``stereo_derotate_deg`` infinite,
   the baseline, same frames, interleaved), and on the same rig with cam1's image turned
   180 deg (a rolled camera, calibration transformed to match);
2. temporal KLT tracking error by track age: a feature's 3-D point is placed from the
   ray-cast depth where it was first detected; at later frames its tracked position is
   compared with the true projection of that point. The error grows along a track
   (drift): it is correlated from frame to frame, which a white pixel-noise model cannot
   carry;
3. stereo matching error: each right match against the true projection of the left
   feature's ray-cast point (features on depth edges left out).

Usage: ``.venv/bin/python bench/bench_frontend.py [--frames 300] [--dry-run]``; writes the
``frontend`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from vio_gym_adapters.frontend import StereoTracker, TrackerConfig

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))
from rolled_rig import rolled_calibration, turn_image  # noqa: E402
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.data import open_sequence  # noqa: E402
from vio_gym.geometry import inv_T  # noqa: E402

AGES = (2, 5, 10, 20, 40)


def tracking_cost(seq, frames: int, rounds: int = 3) -> dict[str, float]:
    """Best-of-rounds mean CPU ms per ``track`` call, per variant (interleaved rounds)."""
    cal = seq.calibration
    variants = {
        "derotated view (default)": (cal, TrackerConfig(), False),
        "raw pair (baseline)": (cal, TrackerConfig(stereo_derotate_deg=math.inf), False),
        "cam1 turned 180 deg": (rolled_calibration(cal), TrackerConfig(), True),
    }
    best = dict.fromkeys(variants, math.inf)
    for _ in range(rounds):
        for name, (c, cfg, turned) in variants.items():
            tracker = StereoTracker(c, cfg)
            total = 0.0
            for i in range(frames):
                a, b = seq.images(i)
                b = turn_image(b) if turned else b
                t0 = time.process_time()
                tracker.track(seq.frame_times[i], a, b)
                total += time.process_time() - t0
            best[name] = min(best[name], 1e3 * total / frames)
    return best


def tracking_errors(seq, frames: int):
    """Temporal error by age and stereo error of the default tracker against the truth."""
    cal = seq.calibration
    c0, c1 = cal.cameras[:2]
    T_C1_C0 = inv_T(cal.T_C0_C1)
    tracker = StereoTracker(cal)
    birth: dict[int, np.ndarray] = {}
    by_age: dict[int, list[float]] = {a: [] for a in AGES}
    stereo_u, stereo_v, disparity = [], [], []
    for i in range(frames):
        a, b = seq.images(i)
        t = seq.frame_times[i]
        f = tracker.track(t, a, b)
        T_W_C0 = seq.pose(t) @ c0.T_B_C
        depth = seq.depth(i, 0)
        uv = np.rint(f.uv0).astype(int)
        d = depth[uv[:, 1], uv[:, 0]]
        P0 = np.column_stack([f.xy0 * d[:, None], d])  # ray-cast point in cam0
        new = f.age == 1
        for fid, pw in zip(f.ids[new].tolist(), P0[new] @ T_W_C0[:3, :3].T + T_W_C0[:3, 3]):
            birth[fid] = pw
        T_C0_W = inv_T(T_W_C0)
        for j, fid in enumerate(f.ids.tolist()):
            age = int(f.age[j])
            if age in by_age and fid in birth:
                uv_true, ok = c0.project((T_C0_W[:3, :3] @ birth[fid] + T_C0_W[:3, 3])[None])
                if ok[0]:
                    by_age[age].append(float(np.linalg.norm(f.uv0[j] - uv_true[0])))
        if i % 5 == 0 and f.stereo.any():
            s = f.stereo
            # leave out depth edges: the rounded pixel's depth must match its neighbours'
            win = np.stack([depth[np.clip(uv[s, 1] + dv, 0, depth.shape[0] - 1),
                                  np.clip(uv[s, 0] + du, 0, depth.shape[1] - 1)]
                            for du in (-2, 0, 2) for dv in (-2, 0, 2)])
            smooth = (win.max(axis=0) - win.min(axis=0)) < 0.02 * win.mean(axis=0)
            uv1_true, ok = c1.project(P0[s] @ T_C1_C0[:3, :3].T + T_C1_C0[:3, 3])
            m = smooth & ok
            err = f.uv1[s][m] - uv1_true[m]
            stereo_u.append(err[:, 0])
            stereo_v.append(err[:, 1])
            disparity.append(f.uv0[s][m, 0] - uv1_true[m, 0])
    return by_age, np.concatenate(stereo_u), np.concatenate(stereo_v), np.concatenate(disparity)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    bench_arguments(ap)
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    load0 = os.getloadavg()[0]
    seq = open_sequence("synthetic/tunnel", seed=0, duration=args.frames / 20.0)
    for i in range(len(seq)):
        seq.images(i)
    frames = min(args.frames, len(seq))
    cost = tracking_cost(seq, frames)
    base = cost["raw pair (baseline)"]
    cost_rows = [[name, f"{ms:.2f} ms", f"{ms / base:.2f}x"] for name, ms in cost.items()]
    by_age, su, sv, disp = tracking_errors(seq, frames)
    age_rows = [[age, len(v), f"{np.median(v):.2f} px", f"{np.percentile(v, 90):.2f} px"]
                for age, v in by_age.items() if v]
    seq.close()
    body = f"""## Stereo front end (`bench/bench_frontend.py`)

{frames} frames of `synthetic/tunnel` (seed 0) from the frame cache, OpenCV on one
thread, process CPU time; load average {load0:.1f} at the start.

Cost per frame of `StereoTracker.track` (temporal KLT, RANSAC, detection, stereo KLT),
best of 3 interleaved rounds; the baseline matches the raw pair, the default matches
through cam1's view derotated into cam0's orientation (one `cv2.remap` per frame), which
is what makes a rolled or turned camera match at all:

{table(["stereo match", "per frame", "vs raw pair"], cost_rows)}

Temporal tracking error against the truth by track age (the feature's point placed from
the ray-cast depth at its first frame; the age-1 placement itself is within half a
pixel):

{table(["track age (frames)", "observations", "median error", "90th percentile"], age_rows)}

The error grows with the age of a track: KLT's frame-to-frame drift is correlated along
the track, which is what a white pixel-noise model (the MSCKF's believed noise, the
optimiser's reprojection sigma) cannot represent; a filter that trusts a long track's
end points becomes overconfident. Stereo matches ({len(su):,} off depth edges): error
along the epipolar direction median {np.median(su):+.3f} px (mean {np.mean(su):+.3f}),
across it median {np.median(sv):+.3f} px, at a median disparity of {np.median(disp):.1f} px
(relative disparity bias {np.median(-su / disp) * 100:+.2f} %).
"""
    publish("frontend", body, args, script=__file__)
    return 0


if __name__ == "__main__":
    sys.exit(main())
