"""The cliff of one parameter: how much focal-length error before an estimator collapses.

Bracket, then bisect, the boundary between runs that track and runs that do not (lost,
or an ATE above the bound), with a few seeds per level. Every run goes to a results
folder that ``vio-gym report`` reads.

    python examples/find_cliff.py                               # msckf, focal length, 10 s tunnel
    python examples/find_cliff.py --estimator vio_gym.testing.scripted:ScriptedReplay \\
        --config '{"max_rotation_deg": 0.7}' --axis ExtrinsicRotationError.angle --limit 2 \\
        --duration 2 --tol 0.01
"""

from __future__ import annotations

import argparse
import json

from vio_gym.search import Criterion, Evaluator, find_threshold


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--estimator", default="msckf")
    parser.add_argument("--config", default="{}", help="estimator config (JSON)")
    parser.add_argument("--sequence", default="synthetic/tunnel")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of the sequence")
    parser.add_argument("--axis", default="FocalLengthError.scale", help="Name.argument")
    parser.add_argument("--limit", type=float, default=1.2, help="farthest level to try")
    parser.add_argument("--tol", type=float, default=0.005, help="bracket width to stop at")
    parser.add_argument("--max-rmse", type=float, default=0.3, help="ATE bound of a tracking run (m)")
    parser.add_argument("--seeds", type=int, default=1, help="runs per level (seeds 0..n-1)")
    parser.add_argument("--out", default=None, help="results folder (default: none)")
    args = parser.parse_args(argv)

    evaluate = Evaluator(
        args.estimator, args.sequence, estimator_config=json.loads(args.config),
        sequence_options={"duration": args.duration}, criterion=Criterion(max_rmse=args.max_rmse),
        store=args.out, tags={"protocol": "cliff"},
    )
    cliff = find_threshold(evaluate, args.axis, args.limit, tol=args.tol, repeats=args.seeds)
    evaluate.save_plan("find_cliff")
    for level, failed in cliff.levels:
        print(f"  {args.axis} = {level:.6g}: {'fails' if failed else 'tracks'}")
    print(cliff)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
