"""Adapter overhead of each real system: what vio_gym adds around the system's own step.

Issue 30 asks that each real system's adapter overhead (IPC, copies, settings) be at most
10 % of the system's own step time. Per system (OpenVINS, SchurVINS, ORB-SLAM3, those
built here), one episode of the synthetic tunnel (``--duration`` s, 20, with a 2 s
standstill start: SchurVINS initialises at rest) through ``VioEnv`` + ``run_episode``, as
a sweep runs it, measuring in the same run:

- the system's own time: the kit header's clock around the system's ``feed_imu`` and
  ``feed_stereo`` calls (``system_cpu_seconds``: process CPU; ``system_wall_seconds``:
  steady clock; reported with the state), for ORB-SLAM3 the worker's clock around
  ``track_stereo`` (``("timing",)`` request);
- the Python side's step: wall time and this thread's CPU time of ``estimator.step``
  (conversions, pickling, the socket, the state's conversion to an Estimate), and the
  worker process's CPU over the steps (reported with every reply);
- the adapter's share: wall, step wall minus the system's wall; CPU, parent CPU plus the
  worker's CPU minus the system's CPU; split into the parent side, the worker's request
  loop (unpickling, pickling), the bridge's copies and conversions and its ``state()``.
  ORB-SLAM3's local mapping runs in threads of its own, also between frames: its CPU is
  the worker's process CPU over the steps minus the request loop's thread CPU between two
  ``track`` requests (clocked by its worker);
- the settings: ``reset`` (settings files, worker start, bridge load and construction),
  once per episode, given per episode and amortised per frame.

    .venv/bin/python bench/bench_adapter_overhead.py [--duration 20] [--systems openvins schurvins orbslam3] [--dry-run]

Writes the ``adapter-overhead`` section of bench/RESULTS.md (``--dry-run``: prints it) and
prints the JSON record.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import numpy as np
from sections import bench_arguments, publish

SYSTEMS = ("openvins", "schurvins", "orbslam3")
#: the bound issue 30 sets: adapter overhead / the system's own step time
LIMIT = 0.10
#: the overhead before the kit's packed protocol (commit 7b6bc68), measured by this bench: its
#: section as written at commit 312b238f77, and the code of commit 1c73cbd with its bridges
#: rerun (``--dry-run``) just before this section's run, 20 s, seed 0 (ms and % of the system's CPU)
BEFORE = ("the code of commit 1c73cbd with its bridges, rerun just before this run (2026-12-25 05:31 UTC, "
          "load 4.6-5.1): OpenVINS 1.54 ms = 12.8 % (parent step 0.73, worker loop 0.45, bridge copies 0.30, "
          "state() 0.07), SchurVINS 1.18 ms = 15.7 % (0.57, 0.36, 0.22, 0.03); this section as written at "
          "commit 312b238f77 (03:16 UTC, load 4-19): OpenVINS 1.45 ms = 11.3 %, SchurVINS 0.92 ms = 10.9 %")


class Measured:
    """Wraps a native estimator: times ``reset`` and every ``step``, reads the system's clocks at ``close``."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.step_cpu: list[float] = []
        self.step_wall: list[float] = []
        self.reset_cpu = self.reset_wall = 0.0
        self.worker_cpu0 = self.worker_cpu1 = 0.0
        self.system: dict[str, float] = {}

    def reset(self, calibration, seed=None) -> None:
        c, w = time.process_time(), time.perf_counter()
        self.inner.reset(calibration, seed)
        self.reset_wall, self.reset_cpu = time.perf_counter() - w, time.process_time() - c
        self.worker_cpu0 = self.worker_cpu1 = float(self.inner._proc.cpu_seconds)

    def step(self, observation):
        # this thread's CPU: the environment may render the next frames in threads of its own
        c, w = time.thread_time(), time.perf_counter()
        out = self.inner.step(observation)
        self.step_wall.append(time.perf_counter() - w)
        self.step_cpu.append(time.thread_time() - c)
        self.worker_cpu1 = float(self.inner._proc.cpu_seconds)
        return out

    def close(self) -> None:
        state = dict(getattr(self.inner, "_state", None) or {})
        if "system_cpu_seconds" in state:  # a kit bridge
            self.system = {k: float(state[k]) for k in ("system_cpu_seconds", "system_wall_seconds",
                                                        "state_cpu_seconds", "cpu_seconds")}
        elif self.inner._proc is not None:  # ORB-SLAM3's worker
            self.system = {k: float(v) for k, v in self.inner._proc.request("timing").items()}
        self.inner.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def episode(system: str, duration: float, seed: int) -> dict:
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.run.episode import run_episode

    env = VioEnv("synthetic/tunnel", sequence_options={"duration": duration, "standstill": 2.0})
    est = Measured(make_estimator(system))
    res = run_episode(env, est, seed=seed)
    env.close()
    n = len(est.step_wall)
    s = est.system
    out: dict[str, Any] = {"system": system, "frames": n, "failed": bool(res.failed),
                           "failure": None if res.failure is None else f"{res.failure.reason}: {res.failure.detail}",
                           "coverage": res.metrics.get("coverage"), "reset_wall_s": est.reset_wall,
                           "reset_cpu_s": est.reset_cpu, "load_1min": os.getloadavg()[0]}
    if not s or n == 0:
        out["error"] = "no system clock read (the episode ended before a step, or the worker died)"
        return out
    step_wall, parent_cpu = float(np.sum(est.step_wall)), float(np.sum(est.step_cpu))
    worker_cpu = est.worker_cpu1 - est.worker_cpu0
    sys_cpu, sys_wall = s["system_cpu_seconds"], s["system_wall_seconds"]
    if "loop_cpu_seconds" in s:  # ORB-SLAM3: its mapping threads run between frames too
        out["system_cpu_in_call_s"] = sys_cpu
        out["loop_cpu_s"] = s["loop_cpu_seconds"]
        sys_cpu = worker_cpu - s["loop_cpu_seconds"]
    out.update({
        "step_wall_s": step_wall, "parent_cpu_s": parent_cpu, "worker_cpu_s": worker_cpu,
        "system_cpu_s": sys_cpu, "system_wall_s": sys_wall,
        "overhead_wall_s": step_wall - sys_wall, "overhead_cpu_s": parent_cpu + worker_cpu - sys_cpu,
    })
    out["overhead_wall_ratio"] = out["overhead_wall_s"] / sys_wall
    out["overhead_cpu_ratio"] = out["overhead_cpu_s"] / sys_cpu
    if "cpu_seconds" in s:  # the kit's worker handler: its step CPU, the bridge's state() CPU
        out["handler_cpu_s"] = s["cpu_seconds"]
        out["state_cpu_s"] = s["state_cpu_seconds"]
        out["loop_cpu_s"] = worker_cpu - s["cpu_seconds"]  # unpickle the request, pickle the reply
        out["bridge_cpu_s"] = s["cpu_seconds"] - sys_cpu - s["state_cpu_seconds"]  # copies, conversions, dict()
    return out


def ms(x: float | None, n: int) -> str:
    return "–" if x is None or n == 0 else f"{1e3 * x / n:.2f}"


def markdown(record: dict) -> str:
    d = record["duration_s"]
    lines = ["## Adapter overhead of the real systems (`bench/bench_adapter_overhead.py`)", "",
             f"One episode per system, synthetic tunnel {d:g} s with a 2 s standstill start, nominal, seed "
             f"{record['seed']}, through `VioEnv` + `run_episode` (the worker process of each system, as a sweep "
             "runs it). The system's own time is clocked inside its worker around the system's calls "
             "(the kit header, `vio_gym_native.hpp`: `feed_imu` + `feed_stereo`; ORB-SLAM3: `track_stereo`, "
             "its binding's image conversion included); the step is `estimator.step` as the episode runner "
             "calls it. Overhead (wall) = step wall - system wall; overhead (CPU) = the calling thread's CPU in "
             "`step` + the worker's CPU over the steps - the system's CPU (ORB-SLAM3, whose mapping threads also run "
             "between frames: the system's CPU is the worker's minus its request loop's thread CPU). "
             "On a shared machine the wall times carry the waits for a core; the CPU columns do not. "
             "Per frame, ms; the bound is "
             f"{100 * LIMIT:.0f} % of the system's own time.", "",
             "| system | frames | coverage | system wall | step wall | overhead wall | % | system CPU | overhead CPU | % | CPU within 10 % |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in record["runs"]:
        n = x["frames"]
        if "error" in x:
            lines.append(f"| {x['system']} | {n} | – | – | – | – | – | – | – | – | {x['error']} |")
            continue
        ok = x["overhead_cpu_ratio"] <= LIMIT
        lines.append(
            f"| {x['system']} | {n} | {x['coverage']:.3f} | {ms(x['system_wall_s'], n)} | {ms(x['step_wall_s'], n)} | "
            f"{ms(x['overhead_wall_s'], n)} | {100 * x['overhead_wall_ratio']:.1f} | {ms(x['system_cpu_s'], n)} | "
            f"{ms(x['overhead_cpu_s'], n)} | {100 * x['overhead_cpu_ratio']:.1f} | {'yes' if ok else 'NO'} |")
    lines += ["", "Where the overhead goes, ms per frame (CPU): the parent's `step` (observation arrays, the "
              "pair's copy into shared memory, the packed request, the socket, unpickling the reply, the state "
              "to an Estimate; ORB-SLAM3: a pickled request with the images), the worker's request loop (reading "
              "the request, pickling the state), the bridge's copies and conversions (two image copies, the IMU "
              "rows, the GIL) and its `state()`; and the settings, once per episode (`reset`: settings files, "
              "worker start, bridge load, the system's construction), wall.", "",
              "| system | parent step | worker loop | bridge copies | bridge state() | reset (s) | reset per frame |",
              "|---|---|---|---|---|---|---|"]
    for x in record["runs"]:
        n = x["frames"]
        if "error" in x:
            continue
        lines.append(f"| {x['system']} | {ms(x['parent_cpu_s'], n)} | {ms(x.get('loop_cpu_s'), n)} | "
                     f"{ms(x.get('bridge_cpu_s'), n)} | {ms(x.get('state_cpu_s'), n)} | {x['reset_wall_s']:.2f} | "
                     f"{ms(x['reset_wall_s'], n)} |")
    lines += ["", "The kit's per-frame protocol since issue 30's adapter-overhead work: the IMU rows and the pair's "
              "shapes go in a packed request (a fixed binary layout, not a pickle), the pair through `/dev/shm`, "
              "the bridge's `step` does a frame in one call into C++ and its state is plain lists (not arrays); "
              f"before it: {BEFORE}."]
    if record["skipped"]:
        lines += ["", f"Not built here, not measured: {', '.join(record['skipped'])}."]
    lines += ["", f"Load average at the end: {record['load_end']}."]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=SYSTEMS)
    bench_arguments(ap)
    args = ap.parse_args()

    from vio_gym.estimators import estimator_status

    status = estimator_status()
    names = [e for e in args.systems if status.get(e, (False, ""))[0]]
    runs = [episode(e, args.duration, args.seed) for e in names]
    record = {"duration_s": args.duration, "seed": args.seed, "runs": runs,
              "skipped": sorted(set(args.systems) - set(names)),
              "load_end": [round(x, 2) for x in os.getloadavg()]}
    print(json.dumps(record, indent=1, default=str))
    publish("adapter-overhead", markdown(record), args, script=__file__, estimators=names)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
