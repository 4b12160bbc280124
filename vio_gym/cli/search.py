"""``vio-gym search threshold|failure|worst``: hunt failure thresholds, write runs to a store.

    vio-gym search threshold --estimator msckf --axis FocalLengthError.scale --limit 1.2 --tol 0.005
    vio-gym search failure --dim R_IC=ExtrinsicRotationError.angle:-2:2:0.01 \\
        --dim b_a=ImuBias.magnitude:0:0.5:0.001,sensor=accel
    vio-gym search worst --dim ... --budget 40

Every run goes to the results folder (``--out``, default ``results/search``) in the
sweep store's format, so ``vio-gym report`` shows them.
"""

from __future__ import annotations

import argparse
from typing import Any

COMMAND = "search"
HELP = "find a failure threshold (bisection), a failure (hypothesis) or a worst case (optimiser)"


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--estimator", default="gt_replay", help="registered name or module:Class")
    p.add_argument("--config", default="{}", help="estimator config, JSON")
    p.add_argument("--sequence", default="synthetic/tunnel", help="sequence id or gymnasium id")
    p.add_argument("--option", "-o", action="append", default=[], metavar="KEY=VALUE",
                   help="sequence option (repeatable), e.g. -o duration=10 -o imu_noise=false")
    p.add_argument("--max-rmse", type=float, default=None, help="ATE bound of a tracking run (m)")
    p.add_argument("--min-coverage", type=float, default=1.0, help="coverage bound of a tracking run")
    p.add_argument("--metric", default="ate_rmse", help="metric bounded by --max-rmse")
    p.add_argument("--allow-failure", action="store_true", help="a failed run may still track by its numbers")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--out", default=None, help="results folder (default results/search)")
    p.add_argument("--json", default=None, help="also write the result as JSON to this file")
    from vio_gym.cli.run import add_gt_arguments

    add_gt_arguments(p)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    th = sub.add_parser("threshold", help="bracket then bisect one axis")
    _common(th)
    th.add_argument("--axis", required=True, help="Name.argument, e.g. ExtrinsicRotationError.angle")
    th.add_argument("--fixed", action="append", default=[], metavar="KEY=VALUE",
                    help="another argument of the perturbation (repeatable), e.g. --fixed sensor=accel")
    th.add_argument("--limit", type=float, required=True, help="farthest level to try (sign = direction)")
    th.add_argument("--tol", type=float, default=None, help="bracket width to stop at")
    th.add_argument("--start", type=float, default=None, help="first step from the identity")
    th.add_argument("--seeds", type=int, default=1, help="runs per level (seeds 0..n-1)")
    fa = sub.add_parser("failure", help="hypothesis search of a box, then thresholds")
    _common(fa)
    fa.add_argument("--dim", action="append", required=True, metavar="SPEC",
                    help="[label=]Name.argument:low:high[:resolution][,key=value...] (repeatable)")
    fa.add_argument("--max-examples", type=int, default=100, help="hypothesis examples per cause")
    wo = sub.add_parser("worst", help="maximise the drift-penalised RMSE in a box")
    _common(wo)
    wo.add_argument("--dim", action="append", required=True, metavar="SPEC",
                    help="[label=]Name.argument:low:high[:resolution][,key=value...] (repeatable)")
    wo.add_argument("--budget", type=int, default=40, help="runs at most")
    wo.add_argument("--objective", default="penalised_rmse", help="metric to maximise")


def _pairs(items: list[str], field: str) -> dict[str, Any]:
    import yaml

    from vio_gym.errors import VioGymError

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise VioGymError(f"expected KEY=VALUE, got {item!r}", field=field)
        out[key.strip()] = yaml.safe_load(value)
    return out


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from vio_gym.atomic import atomic_write
    from vio_gym.errors import VioGymError
    from vio_gym.search import (
        Axis,
        Criterion,
        Evaluator,
        find_failure,
        find_threshold,
        parse_dimension,
        worst_case,
    )

    try:
        config = json.loads(args.config)
    except ValueError as exc:
        raise VioGymError(f"not JSON ({exc})", field="--config") from None
    if not isinstance(config, dict):
        raise VioGymError("must be a JSON object", field="--config")
    from vio_gym.cli.run import gt_association_of

    assoc = gt_association_of(args)
    given = args.gt_association != "auto" or args.gt_max_gap is not None or args.gt_max_diff is not None
    out = Path(args.out) if args.out else Path("results") / "search"
    if args.verb == "threshold":
        ax = Axis.parse(args.axis)
        ax = Axis(ax.name, ax.argument, _pairs(args.fixed, "--fixed"), ax.label)
        if args.seeds < 1:
            raise VioGymError(f"must be >= 1, got {args.seeds}", field="--seeds")
    else:
        dims = [parse_dimension(d) for d in args.dim]
    if getattr(args, "budget", 1) < 1:
        raise VioGymError(f"must be >= 1, got {args.budget}", field="--budget")
    evaluate = Evaluator(
        args.estimator, args.sequence, estimator_config=config, sequence_options=_pairs(args.option, "--option"),
        criterion=Criterion(max_rmse=args.max_rmse, min_coverage=args.min_coverage, metric=args.metric,
                            allow_failure=args.allow_failure),
        store=out, tags={"protocol": f"search-{args.verb}"}, ground_truth=assoc if given else None,
    )
    try:
        if args.verb == "threshold":
            result = find_threshold(evaluate, ax, args.limit, tol=args.tol, start=args.start,
                                    seeds=range(args.seeds))
            for level, failed in result.levels:
                print(f"  {ax.label} = {level:.6g}: {'fails' if failed else 'tracks'}")
            print(result)
        elif args.verb == "failure":
            result = find_failure(evaluate, dims, seed=args.seed, max_examples=args.max_examples)
            if not result.found:
                print(f"no failure found in the box ({len(result.runs)} trials)")
            for e in result.examples:
                print(f"  fails with {e.levels}: {'; '.join(e.trial.violations)}")
            for t in result.thresholds.values():
                print(f"  {t}")
            print(f"axes that matter: {', '.join(result.axes) or 'none'} ({result.executed} runs)")
        else:
            result = worst_case(evaluate, dims, budget=args.budget, objective=args.objective, seed=args.seed)
            print(result)
    finally:
        evaluate.save_plan("search", metric="penalised_rmse")
    if args.json:
        atomic_write(args.json, json.dumps(result.to_dict(), indent=1, default=str))
    print(f"{evaluate.executed} runs -> {out}")
    return 0
