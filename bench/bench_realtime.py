"""Real-time playback: every estimator at cpu_scale 1, 2, 4, 8 on the 60 s tunnel.

Each run goes through ``run_episode(..., realtime=RealTime(cpu_scale, policy))``
(:mod:`vio_gym.run.realtime`): frames arrive at the sensor clock (20 Hz) and a step keeps
the estimator busy for its measured CPU time (this process's, plus the native worker's
for OpenVINS, SchurVINS and ORB-SLAM3) times ``cpu_scale``; frames arriving meanwhile are
missed (policy ``drop``; ``latest`` for the estimators in ``--latest``). Baseline in the
same run: cpu_scale 0 (every frame played, the costs recorded). Reported per run: frames
answered and missed, coverage, online ATE (SE(3)-aligned), outcome, the mean CPU cost of
a step and the mean latency, and per estimator the slowest CPU on which it still tracks
(the largest scale up to which every run is ok with coverage >= 0.99). A replay of one
run's recorded costs (``RealTime.replay``) is checked bit for bit.

All runs use the tunnel with a 2 s standstill start (``standstill: 2``), which SchurVINS
needs (docs/real_systems.md), for every estimator alike.

    .venv/bin/python bench/bench_realtime.py [--duration 60] [--scales 1 2 4 8] [--workers 2]
        [--estimators ...] [--save-json FILE] [--from-json FILE] [--dry-run]

``--save-json`` appends each finished run to FILE as it ends (one JSON per line) and,
when FILE already holds runs, runs only the missing ones (a grid measured in parts, e.g.
the native systems once their build is done); ``--from-json`` writes the section from such a file without running anything (what
finished, labelled as such, when the whole grid did not fit).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context

from sections import bench_arguments, publish, table

ESTIMATORS = ["msckf", "sliding_window", "orbslam3", "openvins", "schurvins"]
STANDSTILL = 2.0
#: a run "tracks" when it is ok by the failure rule and covers this share of the path
TRACK_COVERAGE = 0.99


def episode(job: dict) -> dict:
    """One run; ``job``: estimator, cpu_scale, policy, duration, seed (and ``costs`` to replay)."""
    import numpy as np

    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run import run_episode
    from vio_gym.run.realtime import RealTime

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": job["duration"], "standstill": STANDSTILL})
    est = make_estimator(job["estimator"])
    if job.get("replay") is not None:
        rt = RealTime.replay(job["replay"])
    else:
        rt = RealTime(cpu_scale=job["cpu_scale"], policy=job["policy"])
    c, w = time.process_time(), time.perf_counter()
    try:
        res = run_episode(env, est, seed=job["seed"], realtime=rt)
    finally:
        est.close()
        env.close()
    m = res.metrics
    out = {k: job[k] for k in ("estimator", "cpu_scale", "policy", "duration", "seed")}
    out.update({
        "frames": m["frames"], "frames_missed": m["frames_missed"], "missed_fraction": m["missed_fraction"],
        "coverage": m["coverage"], "ate_rmse": m["ate_rmse"], "ate_pct_path": m["ate_pct_path"],
        "failed": bool(res.failed), "failure": None if res.failure is None else res.failure.reason,
        "failure_time": None if res.failure is None else res.failure.time,
        "cost_mean_ms": 1e3 * m["cost_mean"], "latency_mean_ms": 1e3 * m["latency_mean"],
        "latency_max_ms": 1e3 * m["latency_max"],
        "episode_cpu_s": time.process_time() - c, "episode_wall_s": time.perf_counter() - w,
        "load_1min": os.getloadavg()[0], "replayed": job.get("replay") is not None,
    })
    if job.get("keep"):
        out["record"] = {"realtime": res.record.realtime, "cost": res.record.cost.tolist()}
        out["pose"] = np.nan_to_num(res.record.pose, nan=1e300).tolist()
        out["missed"] = res.record.missed.tolist()
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def tracks(run: dict) -> bool:
    return not run["failed"] and run["coverage"] is not None and run["coverage"] >= TRACK_COVERAGE


def slowest(runs: list[dict], scales: list[float]) -> str:
    """The largest scale up to which every measured run tracks ("< 1x" if none)."""
    by = {r["cpu_scale"]: r for r in runs}
    best = None
    for s in sorted(scales):
        if s not in by:
            return f">= {best:g}x (larger not measured)" if best is not None else "not measured"
        if not tracks(by[s]):
            break
        best = s
    if best is None:
        return f"< {min(scales):g}x"
    return f">= {best:g}x" if best == max(scales) else f"{best:g}x (fails at {sorted(scales)[sorted(scales).index(best) + 1]:g}x)"


def fmt(v, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def markdown(record: dict) -> str:
    runs = [r for r in record["runs"] if not r.get("replayed")]
    scales = record["scales"]
    n = record["duration"]
    lines = ["## Real-time playback: estimators on slower CPUs (`bench/bench_realtime.py`)", "",
             f"Synthetic tunnel, {n:g} s with a {STANDSTILL:g} s standstill start (for every estimator: "
             "SchurVINS needs it), 20 Hz camera, seed 0. Frames arrive at the sensor clock; a step keeps "
             "the estimator busy for its measured CPU time (this process plus the native worker's) times "
             "`cpu_scale`; frames arriving meanwhile are missed (`drop` unless said). Baseline in the same "
             "run: `cpu_scale` 0 (every frame, no real-time constraint). Online ATE: SE(3)-aligned over the "
             "answered frames; coverage up to the failure. A run tracks when it is ok by the failure rule "
             f"with coverage >= {TRACK_COVERAGE:g}. The model is one core: a system's threads are charged "
             "their summed CPU time (ORB-SLAM3's local mapping and loop closing with its tracking), as on a "
             "single-core board; `cpu_scale` 1 is this machine at that pace.", ""]
    missing = record.get("not_measured") or []
    if missing:
        lines += ["**Not measured** (did not fit before the deadline, or not built): "
                  + ", ".join(missing) + ".", ""]
    for name, why in sorted(record.get("skipped", {}).items()):
        lines += [f"- `{name}` skipped: {why}"]
    if record.get("skipped"):
        lines.append("")
    rows = []
    order = {e: i for i, e in enumerate(ESTIMATORS)}
    for r in sorted(runs, key=lambda r: (order.get(r["estimator"], 99), r["policy"], r["cpu_scale"])):
        base = next((b for b in runs if b["estimator"] == r["estimator"] and b["cpu_scale"] == 0), None)
        rel = (f"{r['ate_rmse'] / base['ate_rmse']:.2f}" if base and r["ate_rmse"] is not None
               and base["ate_rmse"] else "n/a")
        arrived = r["frames"] + r["frames_missed"]
        outcome = "ok" if not r["failed"] else f"failed: {r['failure']} at {r['failure_time']:.1f} s"
        rows.append([f"`{r['estimator']}`", f"{r['cpu_scale']:g}" + ("" if r["policy"] == "drop" else " latest"),
                     f"{r['frames']}/{arrived}", f"{100 * r['missed_fraction']:.1f} %", fmt(r["coverage"]),
                     fmt(r["ate_rmse"], 4), fmt(r["ate_pct_path"], 3), rel, fmt(r["cost_mean_ms"], 1),
                     fmt(r["latency_mean_ms"], 0), outcome])
    lines.append(table(["estimator", "cpu_scale", "answered", "missed", "coverage", "online ATE (m)", "% of path",
                        "ATE / baseline", "CPU ms/step", "latency ms", "outcome"], rows,
                       align="lrrrrrrrrrl"))
    lines += ["", "The slowest CPU on which each still tracks (`drop`; times slower than this machine):", ""]
    srows = []
    for e in ESTIMATORS:
        mine = [r for r in runs if r["estimator"] == e and r["policy"] == "drop" and r["cpu_scale"] > 0]
        if mine:
            srows.append([f"`{e}`", slowest(mine, scales)])
    lines.append(table(["estimator", "slowest CPU still tracking"], srows, align="ll"))
    rep = record.get("replay")
    if rep:
        lines += ["", f"Replay: `{rep['estimator']}` at cpu_scale {rep['cpu_scale']:g} replayed from its recorded "
                  f"costs (`RealTime.replay`): {rep['frames']} answered frames, {rep['missed']} missed, "
                  + ("the same missed frames and every pose bit for bit." if rep["identical"] else
                     f"NOT identical ({rep['detail']}).")]
    lines += ["", f"CPU costs are measured on a shared 2-core machine (load average {record['load_end']} at the "
              f"end); the whole grid took about {record['wall_s'] / 60:.0f} min wall with {record['workers']} worker(s)."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 2.0, 4.0, 8.0])
    ap.add_argument("--estimators", nargs="+", default=ESTIMATORS)
    ap.add_argument("--latest", nargs="*", default=["msckf"], help="estimators also run with policy latest")
    ap.add_argument("--replay", default="msckf", help="estimator whose cpu_scale 4 run is replayed ('' none)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--save-json", default=None, metavar="FILE")
    ap.add_argument("--from-json", default=None, metavar="FILE")
    bench_arguments(ap)
    args = ap.parse_args()

    from vio_gym.estimators import estimator_status

    status = estimator_status()
    names = [e for e in args.estimators if status.get(e, (False, ""))[0]]
    skipped = {e: status.get(e, (False, "not registered"))[1] for e in args.estimators if e not in names}
    scales = sorted(args.scales)
    jobs = [{"estimator": e, "cpu_scale": s, "policy": "drop", "duration": args.duration, "seed": 0,
             "keep": e == args.replay and s == 4.0} for e in names for s in [0.0] + scales]
    jobs += [{"estimator": e, "cpu_scale": s, "policy": "latest", "duration": args.duration, "seed": 0}
             for e in args.latest if e in names for s in scales if s >= 2]
    # one estimator's whole row before the next (a grid cut short still answers for some),
    # in the order given; within it the longest runs first
    jobs.sort(key=lambda j: (names.index(j["estimator"]), j["policy"] != "drop", j["cpu_scale"]))
    t0 = time.perf_counter()
    runs: list[dict] = []
    earlier = args.from_json or args.save_json
    if earlier and os.path.exists(earlier):
        with open(earlier) as f:
            runs = [json.loads(line) for line in f if line.strip()]
    if not args.from_json:
        done = {(r["estimator"], r["cpu_scale"], r["policy"]) for r in runs if not r.get("replayed")}
        todo = [j for j in jobs if (j["estimator"], j["cpu_scale"], j["policy"]) not in done]
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as ex:
            futures = [ex.submit(episode, j) for j in todo]
            for fut in as_completed(futures):
                r = fut.result()
                runs.append(r)
                print(json.dumps({k: v for k, v in r.items() if k not in ("pose", "record", "missed")}), flush=True)
                if args.save_json:
                    with open(args.save_json, "a") as f:
                        f.write(json.dumps(r) + "\n")
    replay = None
    kept = next((r for r in runs if r.get("record") and not r.get("replayed")), None)
    if kept is not None:
        again = next((r for r in runs if r.get("replayed")), None)
        if again is None and not args.from_json:
            again = episode({**{k: kept[k] for k in ("estimator", "cpu_scale", "policy", "duration", "seed")},
                             "replay": kept["record"], "keep": True})
            if args.save_json:
                with open(args.save_json, "a") as f:
                    f.write(json.dumps(again) + "\n")
        if again is not None:
            same = again["missed"] == kept["missed"] and again["pose"] == kept["pose"]
            replay = {"estimator": kept["estimator"], "cpu_scale": kept["cpu_scale"], "frames": kept["frames"],
                      "missed": kept["frames_missed"], "identical": same,
                      "detail": "" if same else f"missed {len(again['missed'])} vs {len(kept['missed'])}"}
    done = {(r["estimator"], r["cpu_scale"], r["policy"]) for r in runs}
    not_measured = [f"{j['estimator']} at {j['cpu_scale']:g}" + (" latest" if j["policy"] == "latest" else "")
                    for j in jobs if (j["estimator"], j["cpu_scale"], j["policy"]) not in done]
    wall = time.perf_counter() - t0
    if earlier:  # measured in parts: the runs' own wall time, shared by the workers
        wall = sum(r["episode_wall_s"] for r in runs) / max(args.workers, 1)
    record = {"duration": args.duration, "scales": scales, "runs": runs, "replay": replay, "skipped": skipped,
              "not_measured": not_measured, "wall_s": wall, "workers": args.workers,
              "load_end": "/".join(f"{x:.1f}" for x in os.getloadavg())}
    publish("realtime", markdown(record), args, script=__file__, estimators=sorted({r["estimator"] for r in runs}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
