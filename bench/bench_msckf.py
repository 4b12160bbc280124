"""Benchmark of the stereo MSCKF on the synthetic tunnel: accuracy, consistency, speed.

Per seed, one episode through ``VioEnv`` + ``run_episode`` of

- ``msckf`` (nominal calibration), and, in the same run,
- the baseline ``dead_reckoning`` (IMU only, started from the true state: what the
  camera adds), and the bare environment stepping (what the harness costs).

Reported: online ATE RMSE (SE(3)-aligned, m and % of the path), coverage, frames per
second of ``estimator.step`` in process CPU time (``time.process_time``; BLAS and OpenCV
run one thread inside the estimator, so this is one core) and in wall time, and the pose
NEES (6 dof: attitude + position of the IMU, error expressed in the estimator's world
after aligning position and yaw at the initialisation frame) against its two-sided 95 %
chi-square bounds. With ``--compare-fej`` (default) the same episodes run once more
without first-estimate Jacobians, for the consistency comparison.

Usage: ``.venv/bin/python bench/bench_msckf.py --duration 60 --seeds 0 1 2 [--dry-run]``; writes the
``msckf`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import chi2
from vio_gym_adapters.baselines import DeadReckoning
from vio_gym_adapters.msckf import Msckf, MsckfConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.env import VioEnv
from vio_gym.geometry import inv_T, make_T, so3_exp, so3_log
from vio_gym.run.episode import run_episode


class Timed:
    """Wraps an estimator: CPU and wall time of each step, and the MSCKF's pose + covariance."""

    def __init__(self, inner):
        self.inner = inner
        self.cpu = 0.0
        self.wall = 0.0
        self.steps = 0
        self.poses: list[tuple[float, np.ndarray, np.ndarray]] = []

    def reset(self, calibration, seed=None):
        self.inner.reset(calibration, seed)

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
        s = getattr(self.inner, "state", None)
        if s is not None and e.status == 0:
            self.poses.append((float(np.asarray(obs["t"])), make_T(s.R, s.p), s.pose_covariance().copy()))
        return e

    def close(self):
        self.inner.close()

    def diagnostics(self):
        fn = getattr(self.inner, "diagnostics", None)
        return None if fn is None else fn()


def pose_nees(poses, gt, T_B_G) -> np.ndarray:
    """NEES of [dtheta, dp] per OK frame, truth moved into the estimator's world frame by
    the position + yaw offset at the first OK frame."""
    t = np.array([p[0] for p in poses])
    T_est = np.array([p[1] for p in poses])
    T_true = gt.interpolate(t).T @ inv_T(T_B_G)  # body poses
    d = T_est[0] @ inv_T(T_true[0])
    yaw = np.arctan2(d[1, 0], d[0, 0])
    A = make_T(so3_exp([0.0, 0.0, yaw]), np.zeros(3))
    A[:3, 3] = T_est[0][:3, 3] - A[:3, :3] @ T_true[0][:3, 3]
    out = []
    for (_, T, P), Tt in zip(poses, T_true):
        Ta = A @ Tt
        e = np.concatenate([so3_log(T[:3, :3].T @ Ta[:3, :3]), Ta[:3, 3] - T[:3, 3]])
        out.append(float(e @ np.linalg.solve(P, e)))
    return np.array(out)


def run(duration: float, seed: int, config: dict | None = None, baseline: bool = True) -> dict:
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": seed, "duration": duration})
    seq = env.unwrapped.sequence
    for i in range(len(seq)):  # render into the frame cache first: not part of the timing
        seq.images(i)
    path = seq.ground_truth.path_length()
    out = {"seed": seed, "duration": duration, "path_m": path}

    t0 = time.perf_counter()
    bare = VioEnv("synthetic/tunnel", sequence_options={"seed": seed, "duration": duration})
    obs, info = bare.reset(seed=seed)
    n = 0
    done = False
    while not done:
        obs, _, term, trunc, _ = bare.step({"pose": np.array([0, 0, 0, 0, 0, 0, 1.0]), "status": 1})
        done = term or trunc
        n += 1
    out["env_step_ms"] = 1e3 * (time.perf_counter() - t0) / max(n, 1)

    estimators = [("msckf", Msckf(**(config or {})))]
    if baseline:
        estimators.append(("dead_reckoning", DeadReckoning(init="truth")))
    for name, est in estimators:
        timed = Timed(est)
        res = run_episode(env, timed, seed=seed)
        m = res.metrics
        row = {
            "ate_rmse_m": m["ate_rmse"],
            "ate_percent_path": 100.0 * m["ate_rmse"] / path,
            "coverage": m["coverage"],
            "failed": bool(res.failed),
            "fps_cpu": timed.steps / max(timed.cpu, 1e-9),
            "fps_wall": timed.steps / max(timed.wall, 1e-9),
        }
        if name == "msckf" and timed.poses:
            nees = pose_nees(timed.poses, seq.ground_truth, seq.calibration.T_B_G)
            lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
            row.update(nees_mean=float(nees.mean()), nees_inside_95=float(np.mean((nees >= lo) & (nees <= hi))),
                       nees_below_upper=float(np.mean(nees <= hi)))
        out[name] = row
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--config", default="{}", help="MsckfConfig overrides as JSON")
    ap.add_argument("--no-compare-fej", dest="compare_fej", action="store_false",
                    help="skip the runs without first-estimate Jacobians")
    ap.add_argument("--json", default=None, help="also write the rows to this file")
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    config = json.loads(args.config)
    rows, plain = [], {}
    for seed in args.seeds:
        r = run(args.duration, seed, config)
        rows.append(r)
        m, d = r["msckf"], r["dead_reckoning"]
        print(f"seed {seed}: path {r['path_m']:.1f} m | msckf ATE {m['ate_rmse_m']:.4f} m "
              f"({m['ate_percent_path']:.3f} %), coverage {m['coverage']:.3f}, "
              f"{m['fps_cpu']:.1f} fps CPU, NEES mean {m.get('nees_mean', float('nan')):.2f}, "
              f"inside 95 % {m.get('nees_inside_95', float('nan')):.0%} | dead reckoning ATE "
              f"{d['ate_rmse_m']:.3f} m", flush=True)
        if args.compare_fej:
            plain[seed] = run(args.duration, seed, {**config, "fej": False}, baseline=False)["msckf"]
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"fej": rows, "no_fej": plain}, fh, indent=1)
    lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
    table_rows = []
    for r in rows:
        m, d = r["msckf"], r["dead_reckoning"]
        table_rows.append([r["seed"], f"{r['path_m']:.1f} m", f"{m['ate_rmse_m']:.4f} m", f"{m['ate_percent_path']:.3f} %",
                           f"{m['coverage']:.2f}", f"{m['fps_cpu']:.1f}", f"{m['fps_wall']:.1f}",
                           f"{m.get('nees_mean', float('nan')):.1f}", f"{m.get('nees_inside_95', float('nan')):.0%}",
                           f"{d['ate_rmse_m']:.2f} m"])
    worst = max(r["msckf"]["ate_percent_path"] for r in rows)
    nees_min = min(r["msckf"].get("nees_inside_95", 0.0) for r in rows)
    fps_min = min(r["msckf"]["fps_cpu"] for r in rows)
    fej_text = ""
    if plain:
        fej_rows = [[seed, f"{rows[i]['msckf']['ate_percent_path']:.3f} %", f"{plain[seed]['ate_percent_path']:.3f} %",
                     f"{rows[i]['msckf'].get('nees_mean', float('nan')):.1f} / {plain[seed].get('nees_mean', float('nan')):.1f}",
                     f"{rows[i]['msckf'].get('nees_inside_95', float('nan')):.0%} / {plain[seed].get('nees_inside_95', float('nan')):.0%}"]
                    for i, seed in enumerate(args.seeds)]
        fej_text = f"""
First-estimate Jacobians against the plain EKF linearisation (`fej: false`), same
episodes:

{table(["seed", "ATE, FEJ", "ATE, no FEJ", "NEES mean FEJ / no FEJ", "inside 95 % FEJ / no FEJ"], fej_rows)}
"""
    c = MsckfConfig.from_kwargs(**config)
    body = f"""## MSCKF (`bench/bench_msckf.py`)

`MsckfConfig` with {json.dumps(config) if config else "no overrides"} ({c.max_clones} clones,
{c.max_features} features, {c.pixel_noise:g} px believed pixel noise, first-estimate Jacobians
{"on" if c.fej else "off"}), nominal calibration,
default synthetic tunnel ({args.duration:g} s, 720x540 stereo at 20 Hz, 200 Hz IMU),
frames rendered into the cache before timing. One episode per seed through `VioEnv` +
`run_episode`; the baseline in the same run is `dead_reckoning` (IMU only, started from
the true state; the tunnel starts moving, so there is no standstill to calibrate on).
Speed is `estimator.step` in process CPU time (BLAS and OpenCV run one thread inside the
estimator: one core); wall-clock fps shown for honesty (load average {load0:.1f} at the
start). NEES: pose (attitude + position, 6 dof) per OK frame against the two-sided 95 %
chi2(6) interval [{lo:.2f}, {hi:.2f}], the truth moved into the filter's world by the
position and yaw at initialisation.

{table(["seed", "path", "ATE (SE(3))", "% of path", "coverage", "fps (CPU)", "fps (wall)", "NEES mean", "NEES inside 95 %", "dead reckoning ATE"], table_rows)}

- Accuracy target <= 0.10 % of path on every seed: **{"met" if worst <= 0.10 else "not met"}** (worst {worst:.3f} %).
- Consistency target, NEES inside the 95 % bounds on >= 80 % of frames: **{"met" if nees_min >= 0.8 else "not met"}**
  (lowest {nees_min:.0%}).
- Speed target >= 40 frames/s on one core: **{"met" if fps_min >= 40 else "not met"}** (lowest {fps_min:.1f}).
{fej_text}"""
    publish("msckf", body, args, script=__file__, estimators=["msckf", "dead_reckoning"])


if __name__ == "__main__":
    main()
