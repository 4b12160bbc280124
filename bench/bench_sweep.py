"""Sweep throughput: runs per hour with 1 and 2 workers, and what the executors cost.

Measured in one process, against a baseline from the same run:

- baseline: the runs executed one after another in this process (``execute_run``, no
  isolation, no store);
- the local pool (each run forked from a preloaded server) with 1 and 2 workers:
  runs/hour and scaling efficiency ``rate(2) / (2 rate(1))``;
- a Dask ``LocalCluster`` (2 single-threaded workers on loopback) on the same runs:
  overhead ``wall(dask) / wall(process) - 1`` (its runs start a fresh interpreter, as
  Dask workers may not fork children of their own);
- the fixed cost per run of isolation: fork from the server vs a fresh interpreter,
  on a run that does almost nothing.

Usage: ``.venv/bin/python bench/bench_sweep.py [--runs N] [--duration S] [--estimator E] [--dry-run]``;
writes the ``sweep`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402


def bench_scenario(n: int, duration: float, estimator: str):
    """``n`` runs of ``estimator``: focal-length beliefs 1 +- 1 %, 2 %, ... (one seed)."""
    from vio_gym.sweep import parse_scenario

    levels = [round(1.0 + 0.01 * (i - n // 2), 4) for i in range(n)]
    return parse_scenario(
        {
            "name": "bench",
            "sequences": [{"id": "synthetic/tunnel", "options": {"duration": duration}}],
            "estimators": [estimator],
            "baseline": False,
            "timeout": 3600,
            "protocols": {"oat": {"kind": "oat", "parameters": {"f": {
                "perturbation": {"name": "FocalLengthError", "scale": "$level"}, "levels": levels}}}},
        }
    )


def warm(duration: float) -> None:
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()


def timed_sweep(scenario, executor: str, workers: int) -> tuple[float, int]:
    from vio_gym.sweep import run_sweep

    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        t0 = time.perf_counter()
        summary = run_sweep(scenario, Path(tmp) / "out", executor=executor, workers=workers, progress=False)
        wall = time.perf_counter() - t0
    assert summary.errors == 0, "bench runs errored"
    return wall, summary.executed


def steady_state(runs: list, executor: str, workers: int) -> tuple[float, float]:
    """(startup s, wall s of the runs) on an open executor whose workers have each done
    one tiny run already (cluster up, fork servers preloaded): the per-run cost of the
    executor itself, apart from its one-time start."""
    from concurrent.futures import wait

    from vio_gym.sweep import RunSpec, run_isolated
    from vio_gym.sweep.executors import open_executor

    tiny = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 0.5}, estimator="gt_replay")
    t0 = time.perf_counter()
    with open_executor(executor, workers=workers) as ex:
        wait([ex.submit(run_isolated, {**tiny.to_dict(), "seed": i}, 600) for i in range(2 * workers)])
        startup = time.perf_counter() - t0
        t1 = time.perf_counter()
        futs = [ex.submit(run_isolated, r.to_dict(), 3600) for r in runs]
        wait(futs)
        wall = time.perf_counter() - t1
    assert all(f.result().status != "error" for f in futs)
    return startup, wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--estimator", default="msckf")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved repetitions (best is kept)")
    bench_arguments(ap)
    args = ap.parse_args()

    from vio_gym.sweep import RunSpec, execute_run, run_isolated

    load0 = os.getloadavg()
    warm(args.duration)
    warm(0.5)
    scenario = bench_scenario(args.runs, args.duration, args.estimator)
    runs = scenario.expand()
    n = len(runs)
    print(f"{n} runs of {args.estimator} on a {args.duration:g} s synthetic tunnel; "
          f"{os.cpu_count()} cores, load {load0[0]:.1f}", flush=True)

    # Configurations interleaved over rounds, best of the rounds: other jobs on a shared
    # machine slow some rounds down, the minimum is the least disturbed measurement.
    results: dict[str, tuple[float, int]] = {}
    steady: dict[str, tuple[float, float]] = {}

    def keep(key: str, wall: float, workers: int) -> None:
        if key not in results or wall < results[key][0]:
            results[key] = (wall, workers)

    for rnd in range(args.rounds):
        t0 = time.perf_counter()
        for spec in runs:
            rec = execute_run(spec)
            assert rec.status != "error", rec.reason
        keep("baseline (in-process loop)", time.perf_counter() - t0, 1)
        for executor, workers in (("process", 1), ("process", 2), ("dask", 2)):
            wall, done = timed_sweep(scenario, executor, workers)
            assert done == n
            keep(f"{executor} x{workers}", wall, workers)
        for executor in ("process", "dask"):
            st = steady_state(runs, executor, 2)
            if executor not in steady or st[1] < steady[executor][1]:
                steady[executor] = st
        print(f"round {rnd + 1}: " + ", ".join(f"{k} {w:.1f} s" for k, (w, _) in results.items())
              + ", " + ", ".join(f"steady {k} {v[1]:.1f} s" for k, v in steady.items())
              + f" (load {os.getloadavg()[0]:.1f})", flush=True)

    tiny = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 0.5}, estimator="gt_replay")
    cost = {}
    for label, fresh in (("forked from preloaded server", False), ("fresh interpreter", True)):
        run_isolated(tiny, 120, fresh=fresh)  # the server starts on first use
        samples = []
        for _ in range(5):
            t = time.perf_counter()
            run_isolated(tiny, 120, fresh=fresh)
            samples.append(time.perf_counter() - t)
        cost[label] = statistics.median(samples)
    t = time.perf_counter()
    for _ in range(5):
        execute_run(tiny)
    cost["in-process (no isolation)"] = (time.perf_counter() - t) / 5
    load1 = os.getloadavg()

    rate = {k: n / w * 3600 for k, (w, _) in results.items()}
    eff = rate["process x2"] / (2 * rate["process x1"])
    dask_over = results["dask x2"][0] / results["process x2"][0] - 1
    iso_over = results["process x1"][0] / results["baseline (in-process loop)"][0] - 1
    (sp, wp), (sd, wd) = steady["process"], steady["dask"]
    rows = [[k, f"{w:.1f}", f"{rate[k]:,.0f}"] for k, (w, _) in results.items()]
    cost_rows = [[k, f"{v:.2f} s"] for k, v in cost.items()]
    body = f"""## Sweeps (`bench/bench_sweep.py`)

{n} `{args.estimator}` runs (focal-length beliefs around 1) on a {args.duration:g} s
synthetic tunnel, frames cached. Baseline: the same runs executed one after another in
the bench process (`execute_run`: no isolation, no store). Every configuration runs the
real path: scenario -> runs in child processes (forked from a preloaded server) ->
atomic records + SQLite index. The configurations are interleaved over {args.rounds}
rounds and the best wall time of each is kept; load average {load0[0]:.1f} at the start,
{load1[0]:.1f} at the end.

{table(["configuration", "wall (s)", "runs/hour"], rows)}

- Scaling 1 -> 2 workers: {eff:.0%} efficiency (target >= 80 %: **{"met" if eff >= 0.8 else "not met"}**).
- Isolation (process pool with 1 worker vs the in-process loop): {iso_over:+.0%}.
- Dask vs process pool, 2 workers, whole sweep including the cluster start:
  {dask_over:+.0%} (target <= 10 %: **{"met" if dask_over <= 0.10 else "not met"}**). With
  both executors up and warm the runs took {wp:.1f} s (pool) vs {wd:.1f} s (Dask),
  {wd / wp - 1:+.0%}; one-time start {sp:.1f} s (pool) vs {sd:.1f} s (Dask).
- Fixed cost per run, median of 5 on a 0.5 s ground-truth-replay run:

{table(["isolation", "per run"], cost_rows)}
"""
    publish("sweep", body, args, script=__file__, estimators=[args.estimator, "gt_replay"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
