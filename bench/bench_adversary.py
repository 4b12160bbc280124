"""The attacker as agent on msckf: random, greedy and cross-entropy attacks beside the
static worst case of the same budget (``vio_gym/Adversary-v0``).

``msckf`` on ``--duration`` s (8) of ``synthetic/tunnel`` (episode seed 0); the attacker
drives the default axes (an accelerometer bias of up to 0.5 m/s^2 along the seed axis
and a black occluder of up to 60 % of the image), each action held for ``--hold``
frames (10), with a budget of ``--budget`` full-level frames (40: e.g. the full occluder
for 2 s). Every policy is scored by the episode's return, the error growth (m) the
environment's reward sums: the alignment-free step error of each frame, the drift
0.025 m/s while not tracking, and after a failure the drift for the rest of the mission.
The baseline, measured in the same run: the static worst case (the same budget spread
evenly over the run as a constant perturbation: on the bias alone, the occluder alone,
or shared) and the unattacked episode (action 0). CPU time by ``time.process_time``.

Usage: ``.venv/bin/python bench/bench_adversary.py [--duration 8] [--budget 40] [--dry-run]``;
writes the ``adversary`` section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from sections import bench_arguments, publish, table  # noqa: E402


def describe(schedule: list[dict], labels: list[str], levels: list[float]) -> str:
    """The attack as windows of each axis: ``occlusion 0.6 at 0.55-2.55 s``."""
    parts = []
    for entry, label, full in zip(schedule, labels, levels):
        knots = entry.get("steps", [])
        spans, start, value = [], None, 0.0
        for t, f in knots:
            f = round(f, 6)
            if f > 0 and start is None:
                start, value = t, f
            elif start is not None and f != value:
                spans.append(f"{value * full:.3g} at {start:.2f}-{t:.2f} s")
                start, value = (t, f) if f > 0 else (None, 0.0)
        if start is not None:
            spans.append(f"{value * full:.3g} from {start:.2f} s")
        if spans:
            parts.append(f"{label} " + ", ".join(spans[:3]) + (f" (+{len(spans) - 3})" if len(spans) > 3 else ""))
    return "; ".join(parts) or "none"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default="msckf")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--hold", type=int, default=10)
    ap.add_argument("--budget", type=float, default=40.0)
    ap.add_argument("--random", type=int, default=3, help="random episodes")
    ap.add_argument("--iterations", type=int, default=3, help="cross-entropy iterations")
    ap.add_argument("--population", type=int, default=6, help="cross-entropy population")
    bench_arguments(ap)
    args = ap.parse_args()

    import gymnasium

    import vio_gym  # noqa: F401
    from vio_gym.adversary.policies import (
        cross_entropy,
        greedy_policy,
        play,
        random_policy,
        static_worst,
    )

    env = gymnasium.make("vio_gym/Adversary-v0", estimator=args.estimator,
                         sequence_options={"duration": args.duration}, hold=args.hold, budget=args.budget).unwrapped
    labels = [d.label for d in env.dimensions]
    full = env.full_levels()
    rows = []
    results = {}

    def record(name: str, attacks: list, cpu: float) -> None:
        best = max(attacks, key=lambda a: a.total_reward)
        results[name] = best
        mean = float(np.mean([a.total_reward for a in attacks]))
        failed = sum(a.failed for a in attacks)
        when = "-" if best.failure_time is None else f"{best.failure_time:.2f}"
        rows.append([name, len(attacks) if name != "cross-entropy" else best.episodes, f"{best.total_reward:.4f}",
                     f"{mean:.4f}", f"{failed}/{len(attacks)}", when, f"{best.spent:.1f}",
                     describe(best.schedule, labels, full), f"{cpu:.0f}"])

    t0 = time.process_time()
    none = play(env, lambda obs, state: np.zeros(len(labels)), seed=0, name="none")
    record("unattacked", [none], time.process_time() - t0)
    t0 = time.process_time()
    static, tried = static_worst(env, seed=0)
    record("static worst", tried, time.process_time() - t0)
    t0 = time.process_time()
    record("random", [play(env, random_policy(env, rng=k), seed=0, name="random") for k in range(args.random)],
           time.process_time() - t0)
    t0 = time.process_time()
    record("greedy", [play(env, greedy_policy(env), seed=0, name="greedy")], time.process_time() - t0)
    t0 = time.process_time()
    cem = cross_entropy(env, iterations=args.iterations, population=args.population, elite=2, seed=0)
    record("cross-entropy", [cem], time.process_time() - t0)
    env.close()

    ranked = sorted(("random", "greedy", "cross-entropy", "static worst"), key=lambda k: -results[k].total_reward)
    winner = ranked[0]
    ratio = results[winner].total_reward / max(results["static worst"].total_reward, 1e-12)
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    body = "\n".join([
        "## Adversary (`bench/bench_adversary.py`)",
        "",
        f"`vio_gym/Adversary-v0` on `{args.estimator}`, {args.duration:g} s of `synthetic/tunnel` (seed 0); axes: "
        f"{', '.join(f'{lab} up to {lv:g}' for lab, lv in zip(labels, full))} (accelerometer bias m/s^2, black "
        f"occluder share of the image); actions held {args.hold} frames; budget {args.budget:g} full-level frames "
        "for every policy. Return: the error growth the reward sums (m): the alignment-free step error, 0.025 m/s "
        "while not tracking, and after a failure 0.025 m/s for the rest of the mission. The static worst case is "
        "the budget spread evenly over the run as a constant perturbation (bias alone, occluder alone, shared: "
        "the worst of the three). Cross-entropy: "
        f"{args.iterations} iterations x {args.population} open-loop schedules. CPU s by `time.process_time` "
        f"(load {load}).",
        "",
        table(["policy", "episodes", "best return (m)", "mean return (m)", "failed", "failure at (s)", "spent",
               "best attack", "CPU s"], rows),
        "",
        (f"Winner at the same budget: **{winner}** (return {results[winner].total_reward:.4f} m, "
         f"{ratio:.1f}x the static worst case's {results['static worst'].total_reward:.4f} m); order: "
         f"{' > '.join(ranked)}." if results[ranked[0]].total_reward > results[ranked[1]].total_reward + 1e-12
         else f"No winner at the same budget: {ranked[0]} and {ranked[1]} tie at "
              f"{results[ranked[0]].total_reward:.4f} m."),
        "",
    ])
    publish("adversary", body, args, script=__file__, estimators=[args.estimator])


if __name__ == "__main__":
    main()
