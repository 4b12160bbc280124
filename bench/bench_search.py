"""Search results on the MSCKF: the worst combination of small errors, and one cliff.

Not a timed benchmark: the numbers are what the searches of ``examples/worst_case.py``
and ``examples/find_cliff.py`` find for ``msckf`` on 10 s of ``synthetic/tunnel``
(episode seed 0, so every ``axis``/``direction: seed`` is the x axis / +u):

- box A, the example's own box: R_IC +-1 deg, focal 0.97-1.03, c_p +-10 px, b_a <= 0.2 m/s^2;
- box B: R_IC +-1.5 deg, t_IC +-3 cm, c_p +-15 px, b_a <= 0.25 m/s^2;

each with a budget of ``--budget`` runs (the one-at-a-time runs at each bound included),
and the focal-length cliff (a run tracks while it does not fail and its ATE <= 0.3 m,
bracket width 0.005).

Usage: ``.venv/bin/python bench/bench_search.py [--budget 40] [--dry-run]``; writes the ``search``
section of ``bench/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "examples"))
from sections import bench_arguments, publish, table  # noqa: E402

from vio_gym.search import Criterion, Evaluator, dimension, find_threshold, worst_case  # noqa: E402

BOX_B = [
    dimension("ExtrinsicRotationError.angle", -1.5, 1.5, 0.01, label="R_IC", axis="seed"),
    dimension("ExtrinsicTranslationError.offset", -3.0, 3.0, 0.01, label="t_IC", axis="seed"),
    dimension("PrincipalPointError.offset", -15.0, 15.0, 0.1, label="c_p", direction="seed"),
    dimension("ImuBias.magnitude", 0.0, 0.25, 0.001, label="b_a", sensor="accel", axis="seed"),
]


def _level(trial) -> str:
    (entry,) = trial.perturbations
    level = next(v for k, v in entry.items() if k in ("angle", "scale", "offset", "magnitude", "x"))
    return f"{level:+g}"


def search_box(name: str, box, estimator: str, duration: float, budget: int) -> list[str]:
    evaluate = Evaluator(estimator, "synthetic/tunnel", sequence_options={"duration": duration},
                         tags={"protocol": "worst_case"})
    t0 = time.perf_counter()
    result = worst_case(evaluate, box, budget=budget, seed=0)
    seconds = time.perf_counter() - t0
    singles = "; ".join(
        f"{label} " + " / ".join(f"{_level(t)}: {1e3 * t.penalised_rmse:.1f} mm" for t in trials)
        for label, trials in result.single_axis.items())
    worst = ", ".join(f"{k} {v:+g}" for k, v in result.levels.items() if v != 0 and k != "f" or k == "f" and v != 1)
    failed = sum(1 for t in result.runs if t.status == "failed")
    verdict = ("**found**: above every single-axis run" if result.exceeds_single_axis
               else "**none found**: no combination beat the best single-axis run")
    return [name, singles, f"{1e3 * result.single_axis_best:.1f} mm", worst or "(the identity)",
            f"{1e3 * result.value:.1f} mm", verdict,
            f"{result.executed} runs, {failed} failed, {seconds:.0f} s wall"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--estimator", default="msckf")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--budget", type=int, default=40)
    bench_arguments(ap)
    args = ap.parse_args()
    from worst_case import BOX  # the example's box

    load0 = os.getloadavg()[0]
    rows = [search_box("A (the example's box)", BOX, args.estimator, args.duration, args.budget),
            search_box("B", BOX_B, args.estimator, args.duration, args.budget)]
    evaluate = Evaluator(args.estimator, "synthetic/tunnel", sequence_options={"duration": args.duration},
                         criterion=Criterion(max_rmse=0.3), tags={"protocol": "cliff"})
    t0 = time.perf_counter()
    cliff = find_threshold(evaluate, "FocalLengthError.scale", 1.2, tol=0.005)
    cliff_s = time.perf_counter() - t0
    lo, hi = cliff.bracket
    cliff_text = (f"threshold **f x {cliff.threshold:.4g}**, bracket [{lo:.5g} tracks, {hi:.5g} fails]"
                  if cliff.found and lo is not None else str(cliff))
    body = f"""## Search: worst case of small errors on the MSCKF (`bench/bench_search.py`)

A result, not a timed test: the searches of `examples/worst_case.py` (scipy differential
evolution, seeded with the corner of each axis's worse bound, points snapped to each
axis's grid) maximise the drift-penalised RMSE of `{args.estimator}` (defaults) on
`synthetic/tunnel`, {args.duration:g} s, episode seed 0 (every `axis`/`direction: seed` is
the x axis / +u), within {args.budget} runs each, the one-at-a-time runs at the bounds
included; load average {load0:.1f} at the start.

{table(["box", "single-axis runs (penalised RMSE)", "best single axis", "worst combination found", "its RMSE", "verdict", "budget"], rows, "llrlrll")}

Box B: R_IC +-1.5 deg, t_IC +-3 cm, c_p +-15 px, b_a <= 0.25 m/s^2.

The cliff of one parameter (`examples/find_cliff.py` defaults: focal-length scale from 1
toward 1.2; a run tracks while it does not fail and its ATE <= 0.3 m; bracket width
0.005; one seed): {cliff_text}, {len(cliff.runs)} runs in {cliff_s:.0f} s.
"""
    publish("search", body, args, script=__file__, estimators=[args.estimator])
    return 0


if __name__ == "__main__":
    sys.exit(main())
