"""Faults in time: msckf, sliding_window, OpenVINS and ORB-SLAM3 on 30 s of the synthetic
tunnel under three scheduled events at 10 s, scored per event (:mod:`vio_gym.metrics.events`).

Events (each alone, in its own run):

- ``bump``: a 1 deg extrinsic rotation error appearing at 10 s (``ExtrinsicRotationError``
  scheduled ``at: 10 s``: the camera turned on its mount under the fixed calibration);
- ``burst``: a 60 % occluder (``Occlusion`` dynamics 5) from 10 s for 3 s;
- ``bias``: an accelerometer bias stepping to 0.3 m/s^2 at 10 s (``ImuBias``).

Baseline, measured in the same run: every estimator unperturbed on the same sequence and
seed, scored for a virtual event at 10 s with the same metrics, so its growth, error rate
and "recovery" are what the estimator shows with no fault at all.

Run: ``nice python bench/bench_events.py [--seeds 0,1,2] [--workers 2] [--dry-run]``
(an estimator that is not built or cannot start is skipped with its reason).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402

ESTIMATORS = ("msckf", "sliding_window", "openvins", "orbslam3")
ONSET = 10.0
CASES = {
    "baseline": [],
    "bump": [{"name": "ExtrinsicRotationError", "angle": 1.0, "at": f"{ONSET:g} s"}],
    "burst": [{"name": "Occlusion", "rate": 0.6, "dynamics": 5.0, "at": f"{ONSET:g} s", "for": "3 s"}],
    "bias": [{"name": "ImuBias", "sensor": "accel", "magnitude": 0.3, "at": f"{ONSET:g} s"}],
}
TITLES = {"baseline": "none (virtual event at 10 s)", "bump": "1 deg extrinsic bump at 10 s",
          "burst": "60 % occluder, 10-13 s", "bias": "accel bias step 0.3 m/s^2 at 10 s"}


def available(name: str) -> str | None:
    """Why ``name`` cannot run here (None if it can)."""
    from vio_gym.estimators import make_estimator

    try:
        est = make_estimator(name)
    except Exception as exc:  # noqa: BLE001 - any reason to skip is reported
        return f"{type(exc).__name__}: {exc}"
    check = getattr(type(est), "available", None)
    if callable(check):
        try:
            ok, why = check()
        except Exception as exc:  # noqa: BLE001
            return f"{type(exc).__name__}: {exc}"
        if not ok:
            return why
    try:
        est.close()
    except Exception:  # noqa: BLE001, S110
        pass
    return None


def episode(job: dict) -> dict:
    """One run, scored per event (the baseline for a virtual event at the onset)."""
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.metrics.events import body_truth_of, score_events
    from vio_gym.run.episode import run_episode
    from vio_gym.wrappers import perturb

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": job["duration"]})
    if job["perturbations"]:
        env = perturb(env, job["perturbations"])
    est = make_estimator(job["estimator"])
    c0 = time.process_time()
    t0 = time.perf_counter()
    try:
        res = run_episode(env, est, seed=job["seed"])
    except Exception as exc:  # noqa: BLE001 - recorded, the bench goes on
        return {**job, "error": f"{type(exc).__name__}: {exc}"}
    finally:
        env.close()
    wall = time.perf_counter() - t0
    events = res.events
    virtual = {"wrapper": "none", "position": 0, "argument": "", "level": 0.0, "kind": "step",
               "start": job["onset"], "end": None, "models": "measurement"}
    if not job["perturbations"]:
        base = env.unwrapped
        events = score_events(res.record, body_truth_of(base.sequence), [virtual], float(base.frame_times[0]))
    m = res.metrics
    from vio_gym.wrappers.schedule import events_of

    base = env.unwrapped
    paired = {"record": res.record, "truth": body_truth_of(base.sequence), "origin": float(base.frame_times[0]),
              "scheduled": [e.to_dict() for e in events_of(env)] or [virtual]}
    return {**job, "events": events, "_paired": paired, "failed": res.failed,
            "failure": None if res.failure is None else f"{res.failure.reason} at {res.failure.time:.2f} s",
            "ate_pct_path": m.get("ate_pct_path"), "coverage": m.get("coverage"), "frames": m.get("frames"),
            "agent_time_total": m.get("agent_time_total"), "wall_s": wall, "cpu_s_main": time.process_time() - c0}


def pair_with_baselines(runs: dict[str, dict]) -> None:
    """Score every perturbed run's events again against its estimator's unperturbed run of
    the same seed (``score_events(reference=)``: the error rate charged to the event is the
    excess over the baseline's at the same frame) into ``events_paired``; drops the records."""
    from vio_gym.metrics.events import score_events

    for r in runs.values():
        p = r.get("_paired")
        base = runs.get(f"{r['estimator']}/baseline/{r['seed']}", {}).get("_paired")
        if p is not None and base is not None and r.get("case") != "baseline":
            r["events_paired"] = score_events(p["record"], p["truth"], p["scheduled"], p["origin"],
                                              reference=base["record"])
    for r in runs.values():
        r.pop("_paired", None)


def _f(v, fmt: str = ".3f") -> str:
    if v is None:
        return "–"
    return format(float(v), fmt)


def _outcome(e: dict) -> str:
    out = e.get("outcome") or "?"
    if out == "failed":
        return f"failed +{_f(e.get('failure_after'), '.2f')} s ({e.get('failure_reason')})"
    return out


def markdown(record: dict) -> str:
    runs = record["runs"]
    lines = ["## Faults in time: event metrics (`bench/bench_events.py`)", "",
             f"{record['duration_s']:g} s of `synthetic/tunnel`, seeds {', '.join(map(str, record['seeds']))}; "
             f"one scheduled event per run at {ONSET:g} s. Per event (docs/events.md, \"Event metrics\"): "
             "`growth 2 s` / `5 s` is the online position error 2 / 5 s after the onset with the estimate aligned "
             "on its last OK pose before the onset; `peak rate` the worst error rate (error of "
             "the motion over the next 1 s, m/s) from the onset on, `bound` the recovery bound (3x the median "
             "pre-onset rate, at least 0.01 m/s); `recovery` the time from the onset until the rate stays under "
             "the bound for 1 s (0 when it never left it), `re-inits` the re-initialisations after the onset, "
             "`offset` the position / heading error that stays after recovery. Baseline (same run, same seeds): "
             "each estimator unperturbed, scored for a virtual event at 10 s. `paired outcome` / `paired recovery`: "
             "the same event judged on the error rate in excess of the baseline run's at the same frame "
             "(`score_events(reference=)`, bound 0.01 m/s), so the estimator's own noise and the sequence's hard "
             "stretches, which the baseline shows too, are not charged to the event.", ""]
    if record.get("missing"):
        lines += [f"Not measured (the bench was stopped before they finished): "
                  f"{', '.join(f'`{k}`' for k in record['missing'])}.", ""]
    if record["skipped"]:
        lines += [f"- `{k}` skipped: {v}" for k, v in record["skipped"].items()] + [""]
    head = ["estimator", "event", "seed", "outcome", "paired outcome", "paired recovery [s]", "growth 2 s [m]", "growth 5 s [m]", "peak rate [m/s]",
            "bound [m/s]", "recovery [s]", "re-inits", "offset [m]", "heading offset [deg]", "ATE [% path]",
            "coverage"]
    rows = []
    for name in record["estimators"]:
        for case in CASES:
            for seed in record["seeds"]:
                r = runs.get(f"{name}/{case}/{seed}")
                if r is None:
                    continue
                if "error" in r:
                    rows.append([f"`{name}`", TITLES[case], seed, f"error: {r['error'][:80]}"] + ["–"] * 12)
                    continue
                paired = r.get("events_paired") or []
                for i, e in enumerate(r["events"] or [{}]):
                    q = paired[i] if i < len(paired) else {}
                    rows.append([f"`{name}`", TITLES[case], seed, _outcome(e), _outcome(q) if q else "–",
                                 _f(q.get("recovery_time"), ".2f"), _f(e.get("growth_2s")),
                                 _f(e.get("growth_5s")), _f(e.get("peak_rate"), ".3g"), _f(e.get("rate_bound"), ".3g"),
                                 _f(e.get("recovery_time"), ".2f"), e.get("reinitialisations", "–"),
                                 _f(e.get("offset_position")), _f(e.get("offset_heading"), ".2f"),
                                 _f(r.get("ate_pct_path"), ".3f"), _f(r.get("coverage"), ".2f")])
    lines.append(table(head, rows, "llr" + "lll" + "r" * 10))
    # side by side: per estimator and event, over seeds
    lines += ["", "Side by side (over seeds: recovered / unaffected / did not recover / failed, the slowest "
              "recovery, the largest 2 s growth; baseline the same numbers without a fault):", ""]
    side = []
    for name in record["estimators"]:
        row = [f"`{name}`"]
        for case in CASES:
            es = [e for s in record["seeds"] for e in (runs.get(f"{name}/{case}/{s}") or {}).get("events", [])]
            if not es:
                row.append("–")
                continue
            n = {k: sum(e.get("outcome") == k for e in es) for k in ("recovered", "unaffected", "does not recover",
                                                                     "failed")}
            rec = [e["recovery_time"] for e in es if e.get("recovery_time") is not None]
            g = [e["growth_2s"] for e in es if e.get("growth_2s") is not None]
            row.append(f"{n['recovered']}/{n['unaffected']}/{n['does not recover']}/{n['failed']}; "
                       f"≤{_f(max(rec) if rec else None, '.2f')} s; {_f(max(g) if g else None)} m")
        side.append(row)
    lines.append(table(["estimator"] + [TITLES[c] for c in CASES], side, "l" * (len(CASES) + 1)))
    noisy = []
    for name in record["estimators"]:
        for s in record["seeds"]:
            (b, *_) = (runs.get(f"{name}/baseline/{s}") or {}).get("events") or [{}]
            if b.get("outcome") not in (None, "unaffected"):
                noisy.append(f"`{name}` (seed {s}: peak rate {_f(b.get('peak_rate'), '.3g')} m/s against its bound "
                             f"{_f(b.get('rate_bound'), '.3g')}, 'recovered' {_f(b.get('recovery_time'), '.2f')} s after "
                             "the virtual event)")
    if noisy:
        lines += ["", "Read with the baseline: unperturbed, " + "; ".join(noisy) + " already leaves the bound "
                  "(3x its median pre-onset rate) on its own noise, so a recovery time of that estimator no longer "
                  "than its baseline's says nothing about the fault; its error growth and ATE beside the baseline's do."]
    walls = [r["wall_s"] for r in runs.values() if r.get("wall_s")]
    lines += ["", f"{len(walls)} runs, {sum(walls) / 60:.0f} min of episode wall time summed over them "
              f"({record['workers']} in parallel, niced, on a machine shared with other work: load average "
              f"{record['load_end']} at the end), so no speed is read from this section."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--estimators", default=",".join(ESTIMATORS))
    ap.add_argument("--json", default=None, help="also write the raw record here")
    ap.add_argument("--partial", default=None, metavar="JSONL",
                    help="append each finished run here, and take the runs already in it")
    ap.add_argument("--publish-partial", action="store_true",
                    help="run nothing: publish the runs of --partial (the missing ones named)")
    ap.add_argument("--merge", default=None, metavar="JSON",
                    help="a raw record of an earlier run of this bench: its runs of estimators not run now join "
                         "the section (e.g. one estimator measured later, when its build finished)")
    bench_arguments(ap)
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    names = [n for n in args.estimators.split(",") if n]
    skipped = {n: why for n in names if (why := available(n)) is not None}
    run_names = [n for n in names if n not in skipped]
    jobs = [{"key": f"{n}/{case}/{seed}", "estimator": n, "case": case, "seed": seed, "duration": args.duration,
             "perturbations": CASES[case], "onset": ONSET}
            for seed in seeds for case in CASES for n in run_names]  # all estimators' baselines first
    t0 = time.perf_counter()
    runs: dict[str, dict] = {}
    if args.partial and Path(args.partial).is_file():  # runs an interrupted bench finished
        for line in Path(args.partial).read_text().splitlines():
            r = json.loads(line)
            if r["key"] in {j["key"] for j in jobs}:
                runs[r["key"]] = r
    todo = [j for j in jobs if j["key"] not in runs]
    if todo and not args.publish_partial:
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=get_context("spawn")) as ex:
            for fut in as_completed([ex.submit(episode, j) for j in todo]):
                r = fut.result()
                runs[r["key"]] = r
                if args.partial:
                    with open(args.partial, "a") as fh:
                        fh.write(json.dumps({k: v for k, v in r.items() if k != "_paired"}, default=str) + "\n")
    pair_with_baselines(runs)
    missing = [j["key"] for j in jobs if j["key"] not in runs]
    wall = time.perf_counter() - t0
    if args.merge:
        old = json.loads(Path(args.merge).read_text())
        if old["duration_s"] != args.duration or old["seeds"] != seeds:
            raise SystemExit(f"{args.merge}: measured with other durations or seeds")
        for name in old["estimators"]:
            if name not in run_names:
                run_names.append(name)
                skipped.pop(name, None)
                runs.update({k: v for k, v in old["runs"].items() if v["estimator"] == name})
        wall += old["wall_s"]
        run_names.sort(key=lambda n: names.index(n) if n in names else len(names))
    record = {"duration_s": args.duration, "seeds": seeds, "estimators": run_names, "skipped": skipped,
              "runs": runs, "missing": missing, "workers": args.workers, "wall_s": wall,
              "load_end": "/".join(f"{x:.1f}" for x in os.getloadavg())}
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1, default=str))
    publish("events", markdown(record), args, script=__file__, estimators=run_names)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
