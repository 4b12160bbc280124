"""SchurVINS (built from source, stepped live through VioEnv) on the synthetic tunnel.

Everything through ``VioEnv`` + ``run_episode``, as a sweep runs it:

1. the build as recorded in the current manifest (``vio-gym build schurvins``: the library's
   compile, wall and CPU time of the compiler processes, and the load it ran under);
2. nominal, default tunnel (``--duration``, 60 s) for ``--seeds`` (0 1 2): ``schurvins``
   beside ``msckf`` and ``openvins`` (when built) in the same run -- coverage, online ATE
   (SE(3)-aligned, m and % of the path), the tilt error, frames per second of CPU
   (``time.process_time`` of ``estimator.step`` plus the worker process's CPU in its steps
   for the native systems), and when SchurVINS first tracked;
3. belief error: focal length x 1.05 (``FocalLengthError``) on the standstill tunnel of 2.
   (``--duration`` s, the same seeds), its error against the nominal runs of 2.;
4. occlusion: the cells (30 %, d = 5), (60 %, d = 5), (90 %, d = 20) of the occlusion grid
   (``Occlusion``, the grid's rendered occluder, ``--occlusion-styles``) on 20 s of tunnel with
   the standstill start, seed 0, beside the unoccluded run;
5. repeatability: the same ``--repeat-duration`` s of tunnel twice through ``schurvins``,
   the largest difference between the two pose sequences.

    .venv/bin/python bench/bench_schurvins.py [--duration 60] [--seeds 0 1 2] [--workers 2] [--dry-run]

Writes the ``schurvins`` section of bench/RESULTS.md (``--dry-run``: prints it) and prints
the JSON record.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
from bench_openvins import fmt, tilt_error_deg
from bench_sliding_window import Timed  # CPU and wall time of estimator.step
from sections import bench_arguments, publish

#: seconds of standstill at the start of the second tunnel variant: SchurVINS initialises
#: its filter at rest (zero velocity with a 0.03 m/s standard deviation and the attitude
#: from one accelerometer sample, fixed in svo/src/schur_vins.cpp), the default tunnel
#: moves from its first frame
STANDSTILL = 2.0
#: the occlusion grid's cells measured with SchurVINS: (rate, dynamics d)
OCCLUSION_CELLS = ((0.3, 5.0), (0.6, 5.0), (0.9, 20.0))
OCCLUSION_DURATION = 20.0


def episode(job: dict) -> dict:
    """One episode; ``job``: key, estimator, duration, seed, config, perturbations."""
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode
    from vio_gym.sweep.execute import body_truth
    from vio_gym.wrappers import perturb

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": job["duration"], **job.get("sequence", {})})
    if job.get("perturbations"):
        env = perturb(env, job["perturbations"])
    seq = env.unwrapped.sequence
    est = make_estimator(job["estimator"], **job.get("config", {}))
    timed = Timed(est)
    c, w = time.process_time(), time.perf_counter()
    res = run_episode(env, timed, seed=job["seed"])
    m = res.metrics
    path = seq.ground_truth.path_length()
    cpu = timed.cpu + float(getattr(est, "worker_cpu_seconds", 0.0))
    ate = m["ate_rmse"]
    out = {
        "key": job["key"], "estimator": job["estimator"], "seed": job["seed"], "duration_s": job["duration"],
        "sequence": job.get("sequence", {}),
        "path_m": path, "failed": bool(res.failed),
        "failure": None if res.failure is None else f"{res.failure.reason}: {res.failure.detail}",
        "online_ate_m": ate, "online_ate_pct": 100.0 * ate / path if np.isfinite(ate) else float("nan"),
        "tilt_deg": tilt_error_deg(res.online, body_truth(seq)),
        "coverage": m["coverage"], "frames": m["frames"], "frames_ok": m["frames_ok"],
        "fps_cpu": timed.steps / cpu if cpu > 0 else float("nan"),
        "episode_wall_s": time.perf_counter() - w, "episode_cpu_s": time.process_time() - c,
        "load_1min": os.getloadavg()[0],
        "initialized_at_s": getattr(est, "initialized_at", None),
        "penalised_rmse": m.get("penalised_rmse"), "cell": job.get("cell"),
    }
    if job["estimator"] == "schurvins":
        out["diagnostics"] = est.diagnostics()
        out["tracking"] = est.tracking
    if job.get("keep_poses") and res.online is not None:
        out["poses"] = np.asarray(res.online.T).tolist()
    close = getattr(est, "close", None)
    if close is not None:
        close()
    env.close()
    return out


def build_record() -> dict:
    from vio_gym_adapters.schurvins.build import current_build

    built, why = current_build()
    if built is None:
        return {"error": why}
    return {"library_wall_s": built.library_seconds, "library_cpu_s": built.library_cpu_seconds,
            "library_mb": os.path.getsize(built.library) / 1e6, "compiler": built.compiler}


def repeatability(duration: float) -> dict:
    jobs = [{"key": f"repeat_{i}", "estimator": "schurvins", "duration": duration, "seed": 0,
             "sequence": {"standstill": STANDSTILL}, "keep_poses": True} for i in range(2)]
    a, b = (episode(j) for j in jobs)
    pa, pb = np.asarray(a.pop("poses", [])), np.asarray(b.pop("poses", []))
    same_shape = pa.shape == pb.shape
    return {"duration_s": duration, "frames": [len(pa), len(pb)],
            "max_abs_diff": float(np.abs(pa - pb).max()) if same_shape and pa.size else float("nan"),
            "bit_identical": bool(same_shape and np.array_equal(pa, pb)), "runs": [a, b]}


def markdown(record: dict) -> str:
    lines = ["## SchurVINS, built from source, live through VioEnv (`bench/bench_schurvins.py`)", ""]
    b = record["build"]
    if "error" in b:
        lines += [f"No build: {b['error']}.", ""]
    else:
        lines += ["`vio-gym build schurvins --source ../shared/third_party/schurvins-d8ab6df.tar.gz -j2` "
                  f"(vio_gym's CMake over the unmodified tree, 51 core translation units): library compile "
                  f"{b['library_wall_s'] / 60:.1f} min wall, {b['library_cpu_s'] / 60:.1f} CPU-min of the "
                  f"compiler processes on a shared 2-core machine; library {b['library_mb']:.1f} MB "
                  f"({b['compiler']}).", ""]
    n = record["duration_s"]
    starts = {bool(x["sequence"]) for x in record["runs"]}
    which = ("the default tunnel (moving from its first frame) and the same with a "
             f"{STANDSTILL:g} s standstill start" if starts == {True, False} else
             f"the tunnel with a {STANDSTILL:g} s standstill start" if starts == {True} else
             "the default tunnel (moving from its first frame)")
    lines += [f"Synthetic tunnel, {n:g} s, nominal, seeds {record['seeds']}: {which} "
              "(`standstill` option). Online ATE: SE(3)-aligned online estimate; coverage: share of "
              "frames with status OK; CPU fps: process CPU of `estimator.step` plus the worker "
              "process's CPU in its steps (native systems).", "",
              "| start | estimator | seed | path (m) | coverage | online ATE (m) | % of path | tilt (deg) | fps (CPU) | first OK (s) | status |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in record["runs"]:
        status = "failed: " + (x["failure"] or "")[:90] if x["failed"] else "ok"
        start = f"standstill {x['sequence']['standstill']:g} s" if x["sequence"] else "moving"
        lines.append(f"| {start} | `{x['estimator']}` | {x['seed']} | {x['path_m']:.1f} | {fmt(x['coverage'], 3)} | "
                     f"{fmt(x['online_ate_m'], 4)} | {fmt(x['online_ate_pct'], 3)} | {fmt(x['tilt_deg'], 2)} | "
                     f"{fmt(x['fps_cpu'], 1)} | {fmt(x['initialized_at_s'], 2)} | {status} |")
    lines += focal_lines(record) + occlusion_lines(record)
    r = record.get("repeat")
    if r:
        lines += ["", f"Repeatability: the same {r['duration_s']:g} s through `schurvins` twice: "
                  f"{r['frames'][0]} and {r['frames'][1]} poses, "
                  + ("bit-identical." if r["bit_identical"] else
                     f"largest pose difference {r['max_abs_diff']:.3g} (not bit-identical).")]
    lines += ["", f"Load average at the end: {record['load_end']}."]
    return "\n".join(lines) + "\n"


def focal_lines(record: dict) -> list[str]:
    focal = [x for x in record.get("extra", []) if x["key"].startswith("schurvins_focal")]
    if not focal:
        return []
    nominal = {x["seed"]: x for x in record["runs"]
               if x["estimator"] == "schurvins" and x["sequence"] and x["key"].endswith("standstill")}
    lines = ["", f"Belief error: focal length × 1.05 (`FocalLengthError`, scale 1.05: the estimator believes "
             f"fx, fy 5 % larger than the images were rendered with), the same {record['duration_s']:g} s "
             f"tunnel with the {STANDSTILL:g} s standstill start, beside the nominal runs above:", "",
             "| seed | coverage | online ATE (m) | % of path | nominal ATE (m) | ratio | status |",
             "|---|---|---|---|---|---|---|"]
    for x in focal:
        n = nominal.get(x["seed"])
        base = n["online_ate_m"] if n else float("nan")
        status = "failed: " + (x["failure"] or "")[:90] if x["failed"] else "ok"
        lines.append(f"| {x['seed']} | {fmt(x['coverage'], 3)} | {fmt(x['online_ate_m'], 4)} | "
                     f"{fmt(x['online_ate_pct'], 3)} | {fmt(base, 4)} | {fmt(x['online_ate_m'] / base, 2)} | {status} |")
    return lines


def occlusion_lines(record: dict) -> list[str]:
    occ = [x for x in record.get("extra", []) if x["key"].startswith("schurvins_occ")]
    if not occ:
        return []
    lines = ["", f"Occlusion grid cells with SchurVINS (`Occlusion`, {OCCLUSION_DURATION:g} s of tunnel with the "
             f"{STANDSTILL:g} s standstill start, seed 0; SchurVINS initialises at rest, so the grid's moving "
             "20 s tunnel would fail it before any occluder does). Penalised RMSE: the grid's score (online ATE "
             "with lost frames charged).", "",
             "| style | p | d | coverage | online ATE (m) | penalised RMSE (m) | fps (CPU) | status |",
             "|---|---|---|---|---|---|---|---|"]
    for x in occ:
        status = "failed: " + (x["failure"] or "")[:90] if x["failed"] else "ok"
        cell = x.get("cell") or {}
        lines.append(f"| {cell.get('style', 'none')} | {100 * cell.get('rate', 0.0):g} % | {cell.get('dynamics', '–')} | "
                     f"{fmt(x['coverage'], 3)} | {fmt(x['online_ate_m'], 4)} | {fmt(x.get('penalised_rmse'), 4)} | "
                     f"{fmt(x['fps_cpu'], 1)} | {status} |")
    return lines


def extra_jobs(args) -> list[dict]:
    """The focal-length and occlusion episodes (SchurVINS only)."""
    still = {"standstill": STANDSTILL}
    jobs = [{"key": f"schurvins_focal_{s}", "estimator": "schurvins", "duration": args.duration, "seed": s,
             "sequence": still, "perturbations": [{"name": "FocalLengthError", "scale": 1.05}]}
            for s in args.seeds] if args.focal else []
    if args.occlusion_styles:
        jobs.append({"key": "schurvins_occ_none", "estimator": "schurvins", "duration": OCCLUSION_DURATION,
                     "seed": 0, "sequence": still, "cell": {}})
    for style in args.occlusion_styles:
        for rate, dyn in OCCLUSION_CELLS:
            cell = {"rate": rate, "dynamics": dyn, "style": style}
            jobs.append({"key": f"schurvins_occ_{style}_{rate:g}_{dyn:g}", "estimator": "schurvins",
                         "duration": OCCLUSION_DURATION, "seed": 0, "sequence": still, "cell": cell,
                         "perturbations": [{"name": "Occlusion", **cell}]})
    return jobs


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--estimators", nargs="+", default=["schurvins", "msckf", "openvins"])
    ap.add_argument("--starts", nargs="+", choices=["moving", "standstill"], default=["moving", "standstill"])
    ap.add_argument("--repeat-duration", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-focal", dest="focal", action="store_false", help="skip the focal x 1.05 runs")
    ap.add_argument("--occlusion-styles", nargs="*", default=["rendered"],
                    help="occluder styles of the occlusion cells (none: skip them)")
    bench_arguments(ap)
    args = ap.parse_args()

    from vio_gym.estimators import estimator_status

    status = estimator_status()
    names = [e for e in args.estimators if status.get(e, (False, ""))[0]]
    jobs = [{"key": f"{e}_{s}_{start}", "estimator": e, "duration": args.duration, "seed": s,
             "sequence": {} if start == "moving" else {"standstill": STANDSTILL}}
            for start in args.starts for s in args.seeds for e in names]
    t0 = time.perf_counter()
    extra = extra_jobs(args) if "schurvins" in names else []
    with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as ex:
        done = list(ex.map(episode, jobs + extra))
    runs, extra_runs = done[:len(jobs)], done[len(jobs):]
    repeat = repeatability(args.repeat_duration) if "schurvins" in names and args.repeat_duration > 0 else None
    record = {"duration_s": args.duration, "seeds": args.seeds, "build": build_record(), "runs": runs,
              "extra": extra_runs,
              "repeat": repeat, "skipped": sorted(set(args.estimators) - set(names)),
              "wall_s": time.perf_counter() - t0, "load_end": [round(x, 2) for x in os.getloadavg()]}
    print(json.dumps(record, indent=1, default=str))
    publish("schurvins", markdown(record), args, script=__file__, estimators=names)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
