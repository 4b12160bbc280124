"""What initialisation costs when it fails, and whether an occluder from frame 0 stops it.

For ``msckf`` and ``sliding_window`` on the default synthetic tunnel (seed 0,
``--duration`` s, frames rendered into the cache before timing), through ``VioEnv`` +
``run_episode``:

- nominal: the baseline of the cost comparison, measured in the same run;
- accelerometer bias 10 m/s^2 (``ImuBias``, ``init_timeout`` infinite so the run lasts
  the whole sequence): no window gives gravity, the estimator never initialises; the
  shared initialiser backs off exponentially between moving alignments. Reported: CPU
  time of all ``estimator.step`` calls against the nominal run, alignment attempts and
  frames per attempt;
- a 30 % textured occluder at d = 5 present from frame 0 (``Occlusion``): when the
  estimator initialises, its ATE, coverage and outcome against the nominal run.

Usage: ``.venv/bin/python bench/bench_initialization.py [--duration 20] [--dry-run]``; writes the
``initialization`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.env import VioEnv  # noqa: E402
from vio_gym.estimators import make_estimator  # noqa: E402
from vio_gym.run.episode import run_episode  # noqa: E402
from vio_gym.wrappers import perturb  # noqa: E402

ESTIMATORS = ("msckf", "sliding_window")
BIAS = [{"name": "ImuBias", "sensor": "accel", "magnitude": 10.0}]
OCCLUDER = [{"name": "Occlusion", "rate": 0.3, "dynamics": 5.0}]


class CpuTimed:
    """Process CPU time of every ``step`` of the wrapped estimator."""

    def __init__(self, inner):
        self.inner, self.cpu, self.steps = inner, 0.0, 0

    def reset(self, calibration, seed=None):
        self.inner.reset(calibration, seed)

    def step(self, obs):
        c = time.process_time()
        out = self.inner.step(obs)
        self.cpu += time.process_time() - c
        self.steps += 1
        return out

    def close(self):
        self.inner.close()

    def diagnostics(self):
        return self.inner.diagnostics()

    def final_trajectory(self):
        fn = getattr(self.inner, "final_trajectory", None)
        return None if fn is None else fn()


def episode(name: str, duration: float, perturbations: list, init_timeout: float = 10.0) -> dict:
    env = VioEnv("synthetic/tunnel", sequence_options={"seed": 0, "duration": duration}, init_timeout=init_timeout)
    seq = env.unwrapped.sequence
    for i in range(len(seq)):
        seq.images(i)
    path = seq.ground_truth.path_length()
    if perturbations:
        env = perturb(env, perturbations)
    est = make_estimator(name)
    timed = CpuTimed(est)
    res = run_episode(env, timed, seed=0)
    init = est.initializer
    m = res.metrics
    t0 = res.record.t[0] if len(res.record.t) else 0.0
    return {
        "cpu_s": timed.cpu, "frames": timed.steps, "attempts": init.attempts, "init_frames": init.frames,
        "init_time": None if res.record.init_time is None else res.record.init_time - t0,
        "ate_m": m["ate_rmse"], "ate_pct": 100.0 * m["ate_rmse"] / path, "coverage": m["coverage"],
        "failed": res.failed, "reason": m.get("failure_reason"),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    bench_arguments(ap)
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    cost_rows, occ_rows, ratios, inits = [], [], {}, {}
    for name in ESTIMATORS:
        nominal = episode(name, args.duration, [], init_timeout=math.inf)
        biased = episode(name, args.duration, BIAS, init_timeout=math.inf)
        occluded = episode(name, args.duration, OCCLUDER)
        ratios[name] = biased["cpu_s"] / nominal["cpu_s"]
        inits[name] = occluded["init_time"]
        print(name, nominal, biased, occluded, flush=True)
        for label, r in (("nominal (baseline)", nominal), ("accel bias 10 m/s^2", biased)):
            cost_rows.append([name, label, f"{r['cpu_s']:.1f} s", f"{r['cpu_s'] / nominal['cpu_s']:.2f}x",
                              f"{r['frames'] / max(r['cpu_s'], 1e-9):.0f}", r["attempts"],
                              f"{r['init_frames'] / max(r['attempts'], 1):.0f}",
                              "-" if r["init_time"] is None else f"{r['init_time']:.2f} s"])
        for label, r in (("nominal", nominal), ("30 % occluder, d = 5, from frame 0", occluded)):
            occ_rows.append([name, label, "never" if r["init_time"] is None else f"{r['init_time']:.2f} s",
                             f"{r['ate_m']:.4f} m", f"{r['ate_pct']:.3f} %", f"{r['coverage']:.2f}",
                             f"failed: {r['reason']}" if r["failed"] else "ok"])
    worst_ratio = max(ratios.values())
    late = [n for n, t in inits.items() if t is None or t >= 10.0]
    body = f"""## Initialisation: the cost of failing, an occluder from frame 0 (`bench/bench_initialization.py`)

Default synthetic tunnel, seed 0, {args.duration:g} s, frames rendered into the cache
before timing; CPU time is process CPU time of all `estimator.step` calls (one core);
load average {load0:.1f} at the start. With an accelerometer bias of 10 m/s^2 no
window gives gravity and the estimators never initialise (`init_timeout` infinite, so
the run lasts the whole sequence); the shared initialiser's moving alignment backs off
exponentially in data time, up to once per second. "Frames per attempt" counts every
frame the initialiser saw per moving alignment it ran.

{table(["estimator", "run", "CPU", "vs nominal", "fps (CPU)", "alignment attempts", "frames per attempt", "initialised at"], cost_rows, "llrrrrrr")}

Target: a never-initialising run costs no more than 1.5x the CPU time of the nominal run,
for both estimators: **{"met" if worst_ratio <= 1.5 else "not met"}** (highest {worst_ratio:.2f}x).

A 30 % textured occluder at d = 5 present from the first frame (its features outnumber
the scene's and scroll 20 px a frame): the robust alignment keeps the static scene's
tracks; the default `init_timeout` of 10 s applies.

{table(["estimator", "run", "initialised at", "online ATE", "% of path", "coverage", "outcome"], occ_rows, "llrrrrl")}

Target: both initialise within the init timeout: **{"met" if not late else "not met (" + ", ".join(late) + ")"}**.
"""
    publish("initialization", body, args, script=__file__, estimators=list(ESTIMATORS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
