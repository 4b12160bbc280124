"""Adversarial search: the worst combination of small errors for an estimator.

Each perturbation is kept inside a box of "small" values (below the paper's failure
thresholds); differential evolution looks for the combination with the largest
drift-penalised RMSE within a run budget, and compares it with every single-axis run at
the box's bounds. Every run is written to a results folder that ``vio-gym report`` reads.

    python examples/worst_case.py                          # msckf, 10 s tunnel, 40 runs
    python examples/worst_case.py --estimator gt_replay --duration 2 --budget 8
    python examples/worst_case.py --dim R_IC=ExtrinsicRotationError.angle:-1.5:1.5:0.01 \
        --dim t_IC=ExtrinsicTranslationError.offset:-3:3:0.01      # another box
"""

from __future__ import annotations

import argparse
import json
import time

from vio_gym.search import Evaluator, dimension, parse_dimension, worst_case

#: The box: each error alone is a mild one.
BOX = [
    dimension("ExtrinsicRotationError.angle", -1.0, 1.0, 0.01, label="R_IC", axis="seed"),
    dimension("FocalLengthError.scale", 0.97, 1.03, 0.001, label="f"),
    dimension("PrincipalPointError.offset", -10.0, 10.0, 0.1, label="c_p", direction="seed"),
    dimension("ImuBias.magnitude", 0.0, 0.2, 0.001, label="b_a", sensor="accel", axis="seed"),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--estimator", default="msckf")
    parser.add_argument("--sequence", default="synthetic/tunnel")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of the sequence")
    parser.add_argument("--budget", type=int, default=40, help="runs at most")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--out", default=None, help="results folder (default: none)")
    parser.add_argument("--json", default=None, help="write the result as JSON here")
    parser.add_argument("--dim", action="append", default=None, metavar="SPEC",
                        help="replace the box: [label=]Name.argument:low:high[:resolution][,key=value...]")
    args = parser.parse_args(argv)

    evaluate = Evaluator(args.estimator, args.sequence, sequence_options={"duration": args.duration},
                         store=args.out, tags={"protocol": "worst_case"})
    t0 = time.perf_counter()
    box = BOX if args.dim is None else [parse_dimension(d) for d in args.dim]
    result = worst_case(evaluate, box, budget=args.budget, seed=args.seed)
    seconds = time.perf_counter() - t0
    evaluate.save_plan("worst_case")
    print(f"{args.estimator} on {args.sequence} ({args.duration:g} s), {result.executed} runs in {seconds:.0f} s")
    for label, trials in result.single_axis.items():
        for t in trials:
            (entry,) = t.perturbations
            level = next(v for k, v in entry.items() if k in ("angle", "scale", "offset", "magnitude", "x"))
            print(f"  single axis {label} = {level:+g}: penalised RMSE {t.penalised_rmse:.4f} m ({t.status})")
    print(f"  worst combination {result.levels}: penalised RMSE {result.value:.4f} m")
    print("  beats every single-axis run" if result.exceeds_single_axis
          else "  no combination beat the best single-axis run")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({**result.to_dict(), "seconds": seconds, "estimator": args.estimator,
                       "duration": args.duration, "trials": [t.to_dict() for t in result.runs]}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
