"""ORB-SLAM3 (stereo-inertial, vio_gym's own vocabulary) on the default synthetic tunnel.

Runs through VioEnv + run_episode, as a sweep would: nominal calibration, then the
believed focal length x 1.05 (FocalLengthError). Baselines measured in the same run:
IMU dead reckoning from the true initial state (accuracy floor of "no vision") and the
nominal ORB-SLAM3 run itself (the error ratio of the focal-length run).

    .venv/bin/python bench/bench_orbslam3.py [--duration 60] [--vocabulary PATH] [--dry-run]

Writes the ``orbslam3`` section of ``bench/RESULTS.md`` (and prints a JSON record).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402


def episode(estimator_name: str, duration: float, perturbations: list, **config):
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode
    from vio_gym.wrappers import perturb

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": duration})
    if perturbations:
        env = perturb(env, perturbations)
    est = make_estimator(estimator_name, **config)
    t0 = time.perf_counter()
    res = run_episode(env, est, seed=0)
    wall = time.perf_counter() - t0
    m = res.metrics
    path = env.unwrapped.sequence.ground_truth.path_length()
    out = {
        "estimator": estimator_name, "perturbations": perturbations, "failed": res.failed,
        "failure": None if res.failure is None else f"{res.failure.reason}: {res.failure.detail}",
        "path_length_m": path, "final_ate_m": m["final_ate_rmse"], "online_ate_m": m["ate_rmse"],
        "final_ate_pct_of_path": 100.0 * m["final_ate_rmse"] / path, "coverage": m["coverage"],
        "frames": m["frames"], "frames_ok": m["frames_ok"],
        "agent_fps": m["frames"] / m["agent_time_total"] if m["agent_time_total"] else None,
        "episode_fps": m["frames"] / wall, "wall_s": wall,
    }
    if hasattr(est, "segments"):
        out["segments"] = est.segments
        out["map_events"] = est.map_events  # loop closures / merges ORB-SLAM3 reported
        out["final_poses"] = 0 if res.final is None else len(res.final)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--vocabulary", default=None)
    ap.add_argument("--out", default=None, help="write the JSON record here")
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    from vio_gym.vocabulary import resolve_vocabulary

    t0 = time.perf_counter()
    voc = resolve_vocabulary(args.vocabulary)
    voc_s = time.perf_counter() - t0
    cfg = {"vocabulary": str(voc)}
    runs = {
        "dead_reckoning": episode("dead_reckoning", args.duration, []),
        "orbslam3_nominal": episode("orbslam3", args.duration, [], **cfg),
        "orbslam3_focal_1.05": episode("orbslam3", args.duration,
                                       [{"name": "FocalLengthError", "scale": 1.05}], **cfg),
    }
    nominal = runs["orbslam3_nominal"]["final_ate_m"]
    record = {
        "machine": {"cpus": os.cpu_count(), "load_avg_1min_end": os.getloadavg()[0],
                    "python": platform.python_version()},
        "vocabulary": str(voc), "vocabulary_resolve_s": voc_s, "duration_s": args.duration,
        "runs": runs, "focal_error_ratio": runs["orbslam3_focal_1.05"]["final_ate_m"] / nominal,
    }
    text = json.dumps(record, indent=1, default=str)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    labels = {"dead_reckoning": "dead reckoning (baseline)", "orbslam3_nominal": "ORB-SLAM3 nominal",
              "orbslam3_focal_1.05": "ORB-SLAM3, focal x 1.05"}
    rows = []
    for key, r in runs.items():
        events = "-" if "map_events" not in r else (", ".join(f"{t:.2f} s" for t in r["map_events"]) or "none")
        rows.append([labels[key], f"{1e3 * r['final_ate_m']:.1f} mm", f"{r['final_ate_pct_of_path']:.3f} %",
                     f"{1e3 * r['online_ate_m']:.1f} mm", f"{r['coverage']:.3f}",
                     f"{r['agent_fps'] or float('nan'):.1f}", events,
                     f"failed: {r['failure']}" if r["failed"] else "ok"])
    nominal_pct = runs["orbslam3_nominal"]["final_ate_pct_of_path"]
    ratio = record["focal_error_ratio"]
    path = runs["orbslam3_nominal"]["path_length_m"]
    body = f"""## ORB-SLAM3 (`bench/bench_orbslam3.py`)

ORB-SLAM3 stereo-inertial (pyorbslam3) through `VioEnv` + `run_episode`, as a sweep runs
it: its worker process, settings from the believed calibration, vio_gym's own vocabulary
(`{Path(str(voc)).name}`, resolved in {voc_s:.1f} s). Tunnel preset, seed 0, 720x540 at
20 Hz, {args.duration:g} s ({path:.2f} m). Baselines in the same run: IMU dead
reckoning from the true initial state and the nominal ORB-SLAM3 run (the reference of the
focal-length ratio). Final ATE = SE(3)-aligned RMSE of the trajectory ORB-SLAM3 saves
after shutdown; online ATE = the live poses after world-jump segmentation; agent fps =
frames / time in `estimator.step` (worker round trip included, wall clock; load average
{load0:.1f} at the start). ORB-SLAM3 is not deterministic (its threads race), so
repeated runs differ.

{table(["run", "final ATE", "% of path", "online ATE", "coverage", "agent fps", "map changes", "outcome"], rows)}

Focal x 1.05 / nominal final ATE = **{ratio:.1f}x** (target > 5x: **{"met" if ratio > 5 else "not met"}**);
nominal <= 0.1 % of the path: **{"met" if nominal_pct <= 0.1 else "not met"}** ({nominal_pct:.3f} %).
"""
    publish("orbslam3", body, args, script=__file__, estimators=["orbslam3", "dead_reckoning"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
