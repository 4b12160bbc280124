"""OpenVINS (built from source, stepped live through VioEnv) on the synthetic tunnel.

Everything through ``VioEnv`` + ``run_episode``, as a sweep runs it, seed 0:

1. nominal, default tunnel (``--duration``, 60 s): ``openvins`` beside the built-in
   ``msckf`` in the same run -- online ATE (SE(3)-aligned, m and % of the path), the
   tilt error (angle between estimated and true gravity directions in the body frame, no
   alignment: roll and pitch are observable, so this is free of the alignment's freedom),
   and frames per second of CPU (``time.process_time`` of ``estimator.step``; for
   ``openvins`` plus the worker process's own CPU time in its steps);
   plus OpenVINS with ``init_dyn_inflation_ba: 1`` (its EuRoC config inflates the
   accelerometer-bias covariance 100x after the dynamic initialiser), the measurement
   that explains its error on this sequence;
2. belief error: focal length x 1.05 with online calibration off (vio_gym's default) and
   on (``online_calibration: true``), and OpenVINS's final estimate of fx;
3. the paper's occlusion cells, p in {10, 30, 60} %, d in {1, 5} (textured occluder),
   ``--occlusion-duration`` s, for ``openvins``, ``msckf`` and ``orbslam3`` (final
   trajectory ATE for ORB-SLAM3, which re-optimises);
4. ``vio-gym search threshold --estimator openvins`` on the focal length, 10 s of tunnel,
   beside ``msckf`` with the same bound.

    .venv/bin/python bench/bench_openvins.py [--duration 60] [--occlusion-duration 30] [--workers 2]
        [--cold-build TARBALL] [--dry-run]

Writes the ``openvins`` section of bench/RESULTS.md (``--dry-run``: prints it) and prints
the JSON record. The build is timed only with ``--cold-build`` (a cold build is ~10 CPU-min).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from bench_sliding_window import Timed  # CPU and wall time of estimator.step
from sections import bench_arguments, publish

OCCLUSION_RATES = (10, 30, 60)
OCCLUSION_DYNAMICS = (1, 5)


def tilt_error_deg(online, truth) -> float:
    """Mean angle (deg) between estimated and true gravity directions in the body frame."""
    if online is None or len(online) == 0:
        return float("nan")
    inside = (online.t >= truth.t[0]) & (online.t <= truth.t[-1])
    R_est = online.T[inside, :3, :3]
    R_true = truth.interpolate(online.t[inside]).T[:, :3, :3]
    z = np.array([0.0, 0.0, 1.0])
    ge, gt = np.einsum("nji,j->ni", R_est, z), np.einsum("nji,j->ni", R_true, z)
    return float(np.degrees(np.arccos(np.clip((ge * gt).sum(1), -1.0, 1.0))).mean())


def episode(job: dict) -> dict:
    """One episode; ``job``: estimator, duration, perturbations, config."""
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode
    from vio_gym.sweep.execute import body_truth
    from vio_gym.wrappers import perturb

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": job["duration"]})
    if job["perturbations"]:
        env = perturb(env, job["perturbations"])
    seq = env.unwrapped.sequence
    est = make_estimator(job["estimator"], **job["config"])
    timed = Timed(est)
    res = run_episode(env, timed, seed=0)
    m = res.metrics
    path = seq.ground_truth.path_length()
    cpu = timed.cpu + float(getattr(est, "worker_cpu_seconds", 0.0))
    ate = m["final_ate_rmse"]
    out = {
        "key": job["key"], "estimator": job["estimator"], "config": job["config"],
        "perturbations": job["perturbations"], "duration_s": job["duration"], "path_m": path,
        "failed": bool(res.failed),
        "failure": None if res.failure is None else f"{res.failure.reason}: {res.failure.detail}",
        "ate_m": ate, "ate_pct": 100.0 * ate / path if np.isfinite(ate) else float("nan"),
        "online_ate_m": m["ate_rmse"], "rot_rmse_deg": m["ate_rot_rmse"],
        "tilt_deg": tilt_error_deg(res.online, body_truth(seq)),
        "coverage": m["coverage"], "penalised_rmse_m": m["penalised_rmse"],
        "frames": m["frames"], "frames_ok": m["frames_ok"],
        "fps_cpu": timed.steps / cpu if cpu > 0 else float("nan"),
        "load_1min": os.getloadavg()[0],
    }
    if job["estimator"] == "openvins" and est.camera_intrinsics:
        out["fx_final"] = float(est.camera_intrinsics[0][0])
        out["fx_true"] = float(seq.calibration.cameras[0].intrinsics[0])
        out["initialized_at_s"] = est.initialized_at
    env.close()
    return out


def search(estimator: str, duration: float, max_rmse: float, folder: Path) -> dict:
    """``vio-gym search threshold`` on FocalLengthError.scale (the CLI a user runs)."""
    out = folder / f"search_{estimator}.json"
    cmd = [str(Path(sys.executable).with_name("vio-gym")), "search", "threshold", "--estimator", estimator,
           "--sequence", "synthetic/tunnel", "-o", f"duration={duration:g}",
           "--axis", "FocalLengthError.scale", "--limit", "1.12", "--max-rmse", f"{max_rmse:g}",
           "--out", str(folder / f"runs_{estimator}"), "--json", str(out)]
    c = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - c
    if proc.returncode != 0:
        return {"error": proc.stderr.strip()[-400:], "cmd": " ".join(cmd[1:])}
    data = json.loads(out.read_text())
    data["wall_s"] = wall
    data["cmd"] = "vio-gym " + " ".join(cmd[1:-4])
    data["stdout"] = proc.stdout.strip().splitlines()[-1:]
    return data


def cold_build(tarball: str) -> dict:
    """``vio-gym build openvins`` into an empty cache, then again: wall and CPU time of both."""
    exe = str(Path(sys.executable).with_name("vio-gym"))
    out = {"source": Path(tarball).name}
    with tempfile.TemporaryDirectory(prefix="bench_openvins_cache_") as cache:
        env = dict(os.environ, VIO_GYM_CACHE=cache)
        for label in ("cold", "cached"):
            before = os.times()
            c = time.perf_counter()
            proc = subprocess.run([exe, "build", "openvins", "--source", tarball], env=env,
                                  capture_output=True, text=True)
            after = os.times()
            out[label] = {"wall_s": time.perf_counter() - c, "ok": proc.returncode == 0,
                          "cpu_s": (after.children_user + after.children_system)
                          - (before.children_user + before.children_system),
                          "load_1min": os.getloadavg()[0]}
        lib = next(Path(cache).glob("openvins/lib-*/build/libov_msckf_lib.so"), None)
        out["library_mb"] = None if lib is None else lib.stat().st_size / 1e6
    return out


def fmt(x, digits=3) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def markdown(record: dict) -> str:
    r = record["runs"]
    lines = ["## OpenVINS, built from source, live through VioEnv (`bench/bench_openvins.py`)", ""]
    n = record["duration_s"]
    lines += [f"Default synthetic tunnel, {n:g} s, nominal, seed 0 "
              f"(path {r['openvins_nominal']['path_m']:.1f} m). CPU fps: process CPU time of "
              "`estimator.step` (for `openvins` plus its worker process's CPU in the steps).", "",
              "| run | ATE (m) | % of path | tilt error (deg) | rot. RMSE after alignment (deg) | coverage | fps (CPU) |",
              "|---|---|---|---|---|---|---|"]
    for key, label in (("openvins_nominal", "`openvins` (EuRoC config + vio_gym defaults)"),
                       ("openvins_ba_inflation_1", "`openvins`, `init_dyn_inflation_ba: 1`"),
                       ("msckf_nominal", "`msckf`")):
        x = r[key]
        lines.append(f"| {label} | {fmt(x['ate_m'], 4)} | {fmt(x['ate_pct'], 3)} | {fmt(x['tilt_deg'], 2)} | "
                     f"{fmt(x['rot_rmse_deg'], 2)} | {fmt(x['coverage'], 3)} | {fmt(x['fps_cpu'], 1)} |")
    nom = r["openvins_nominal"]
    lines += ["", f"OpenVINS initialised at {fmt(nom.get('initialized_at_s'), 2)} s (dynamic initialiser). "
              f"CPU speed ratio openvins / msckf: {nom['fps_cpu'] / r['msckf_nominal']['fps_cpu']:.2f}.", "",
              "### Belief error: focal length × 1.05", "",
              "| run | ATE (m) | × nominal | fx believed → OpenVINS's final fx (true) | coverage |", "|---|---|---|---|---|"]
    for key, label in (("openvins_focal_1.05", "online calibration off (default)"),
                       ("openvins_focal_1.05_online", "online calibration on")):
        x = r[key]
        fx = f"{1.05 * x['fx_true']:.1f} → {x['fx_final']:.1f} ({x['fx_true']:.1f})" if "fx_final" in x else "–"
        lines.append(f"| {label} | {fmt(x['ate_m'], 4)} | {x['ate_m'] / nom['ate_m']:.1f} | {fx} | {fmt(x['coverage'], 3)} |")
    d = record["occlusion_duration_s"]
    lines += ["", f"### Occlusion (paper Sec. IV-B cells), textured moving occluder, {d:g} s", "",
              "ATE of the online estimate (`openvins`, `msckf`) or of the final trajectory (`orbslam3`); "
              "coverage C; status (`failed` by the failure rule: lost > 1 s, divergence...).", "",
              "| p | d | openvins ATE (m) / C | msckf ATE (m) / C | orbslam3 ATE (m) / C |", "|---|---|---|---|---|"]
    for p in OCCLUSION_RATES:
        for dyn in OCCLUSION_DYNAMICS:
            cells = []
            for name in ("openvins", "msckf", "orbslam3"):
                x = r.get(f"{name}_occ_{p}_{dyn}")
                if x is None:
                    cells.append("–")
                    continue
                tag = " failed" if x["failed"] else ""
                cells.append(f"{fmt(x['ate_m'], 3)} / {fmt(x['coverage'], 2)}{tag}")
            lines.append(f"| {p} % | {dyn} | " + " | ".join(cells) + " |")
    lines += ["", "### Focal-length cliff (`vio-gym search threshold`)", ""]
    for name, s in record["search"].items():
        if "error" in s:
            lines.append(f"- `{name}`: search failed: {s['error']}")
            continue
        tried = ", ".join(f"{lv:g} {'fails' if bad else 'tracks'}" for lv, bad in s.get("levels", []))
        lines.append(f"- `{name}`: `{s['cmd']}` → threshold {s['threshold']}, bracket {s['bracket']}, "
                     f"{s['runs']} runs ({tried}); {s['wall_s']:.0f} s wall")
    b = record.get("cold_build")
    if b:
        lines += ["", "### Build (`vio-gym build openvins --source ...` into an empty cache)", "",
                  f"{b['source']}: library + bridge {b['cold']['wall_s'] / 60:.1f} min wall, "
                  f"{b['cold']['cpu_s'] / 60:.1f} CPU-min (load {b['cold']['load_1min']:.1f} at the end), "
                  f"library {fmt(b['library_mb'], 1)} MB; the second call {b['cached']['wall_s']:.1f} s wall."]
    else:
        lines += ["", "The build was not timed in this run (`--cold-build TARBALL` times one into an empty cache)."]
    lines += ["", f"Load average at the end: {record['load_end']}."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--occlusion-duration", type=float, default=30.0)
    ap.add_argument("--search-duration", type=float, default=10.0)
    ap.add_argument("--search-max-rmse", type=float, default=0.1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cold-build", default=None, metavar="TARBALL",
                    help="also time `vio-gym build openvins` from this source into an empty cache")
    bench_arguments(ap)
    args = ap.parse_args()

    n, d = args.duration, args.occlusion_duration
    focal = [{"name": "FocalLengthError", "scale": 1.05}]
    jobs = [
        {"key": "openvins_nominal", "estimator": "openvins", "duration": n, "perturbations": [], "config": {}},
        {"key": "msckf_nominal", "estimator": "msckf", "duration": n, "perturbations": [], "config": {}},
        {"key": "openvins_ba_inflation_1", "estimator": "openvins", "duration": n, "perturbations": [],
         "config": {"options": {"init_dyn_inflation_ba": 1}}},
        {"key": "openvins_focal_1.05", "estimator": "openvins", "duration": n, "perturbations": focal, "config": {}},
        {"key": "openvins_focal_1.05_online", "estimator": "openvins", "duration": n, "perturbations": focal,
         "config": {"online_calibration": True}},
    ]
    for p in OCCLUSION_RATES:
        for dyn in OCCLUSION_DYNAMICS:
            occ = [{"name": "Occlusion", "rate": p / 100.0, "dynamics": float(dyn), "style": "textured"}]
            for name in ("openvins", "msckf", "orbslam3"):
                jobs.append({"key": f"{name}_occ_{p}_{dyn}", "estimator": name, "duration": d,
                             "perturbations": occ, "config": {}})
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as ex:
        runs = {r["key"]: r for r in ex.map(episode, jobs)}
    with tempfile.TemporaryDirectory(prefix="bench_openvins_") as tmp:
        found = {name: search(name, args.search_duration, args.search_max_rmse, Path(tmp))
                 for name in ("openvins", "msckf")}
    build = cold_build(args.cold_build) if args.cold_build else None
    record = {"duration_s": n, "occlusion_duration_s": d, "runs": runs, "search": found, "cold_build": build,
              "wall_s": time.perf_counter() - t0, "load_end": [round(x, 2) for x in os.getloadavg()]}
    print(json.dumps(record, indent=1, default=str))
    publish("openvins", markdown(record), args, script=__file__, estimators=["openvins", "msckf", "orbslam3"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
