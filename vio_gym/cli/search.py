"""``vio-gym search threshold|failure|worst``: hunt failure thresholds, write runs to a store.

    vio-gym search threshold --estimator msckf --axis FocalLengthError.scale --limit 1.2 --tol 0.005
    vio-gym search failure --dim R_IC=ExtrinsicRotationError.angle:-2:2:0.01 \\
        --dim b_a=ImuBias.magnitude:0:0.5:0.001,sensor=accel
    vio-gym search worst --dim ... --budget 40
    vio-gym search schedule --dim b_a=ImuBias.magnitude:0:0.5:0.05,sensor=accel -o duration=4 \
        --onset-step 0.5 --max-events 2

Every run goes to the results folder (``--out``, default ``results/search``) in the
sweep store's format, so ``vio-gym report`` shows them.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from typing import Any

COMMAND = "search"
#: The most runs ``--budget`` and ``--max-examples`` may ask for.
MAX_TRIALS = 100_000
HELP = ("find a failure threshold (bisection), a failure (hypothesis), a worst case (optimiser) or a minimal "
        "failing schedule of events (hypothesis state machine)")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--estimator", default="gt_replay",
                   help="registered name (or module:Class with --allow-import)")
    p.add_argument("--allow-import", action="store_true",
                   help="allow an estimator named module:Class, a config value that names code (fail_if, a build "
                        "or spec that is not vio-gym's own) or a file outside the current folder")
    p.add_argument("--config", default="{}", help="estimator config, JSON")
    p.add_argument("--sequence", default="synthetic/tunnel", help="sequence id or gymnasium id")
    p.add_argument("--option", "-o", action="append", default=[], metavar="KEY=VALUE",
                   help="sequence option (repeatable), e.g. -o duration=10 -o imu_noise=false")
    p.add_argument("--max-rmse", type=float, default=None, help="ATE bound of a tracking run (m)")
    p.add_argument("--min-coverage", type=float, default=1.0, help="coverage bound of a tracking run")
    p.add_argument("--metric", default="ate_rmse",
                   help="metric bounded by --max-rmse: ate_rmse, final_ate_rmse or penalised_rmse")
    p.add_argument("--allow-failure", action="store_true", help="a failed run may still track by its numbers")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--out", default=None, help="results folder (default results/search)")
    p.add_argument("--json", default=None, help="also write the result as JSON to this file")
    p.add_argument("--overwrite", action="store_true",
                   help="let --json replace a file vio-gym cannot prove it wrote")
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
    wo.add_argument("--objective", default="penalised_rmse",
                    help="metric to maximise (penalised_rmse, ate_rmse, final_ate_rmse, ate_rot_rmse, ...)")
    sc = sub.add_parser("schedule", help="hypothesis state machine over sequences of events; shrinks a failing "
                                         "schedule to a minimal one")
    _common(sc)
    sc.add_argument("--dim", action="append", default=[], metavar="SPEC",
                    help="a perturbation an event may take, its level grid: "
                         "[label=]Name.argument:low:high[:resolution][,key=value...] (repeatable)")
    sc.add_argument("--space", default=None, metavar="FILE",
                    help="YAML file of dimensions, horizon, onset_step, duration_step and budget "
                         "(flags given as well win; --dim adds dimensions)")
    sc.add_argument("--horizon", type=float, default=None,
                    help="mission length (s) onsets lie within (default: the sequence option duration)")
    sc.add_argument("--onset-step", type=float, default=None, help="onset grid (s; default 0.5)")
    sc.add_argument("--duration-step", type=float, default=None, help="duration grid (s; default --onset-step)")
    sc.add_argument("--max-events", type=int, default=None, help="budget: events in a schedule at most (3)")
    sc.add_argument("--max-strength", type=float, default=None,
                    help="budget: largest level as a fraction of the way to the bound (1)")
    sc.add_argument("--max-duration", type=float, default=None, help="budget: seconds of events in all")
    sc.add_argument("--max-energy", type=float, default=None,
                    help="budget: sum over events of strength (fraction) x seconds")
    sc.add_argument("--max-examples", type=int, default=100, help="hypothesis examples (schedules) to try")


@contextlib.contextmanager
def _flag(flag: str) -> Iterator[None]:
    """Errors inside name ``flag`` first (``--dim: dimension X resolution: ...``)."""
    from vio_gym.errors import VioGymError

    try:
        yield
    except VioGymError as exc:
        if exc.field is not None and exc.field.startswith(flag):
            raise
        where = flag if exc.field is None else f"{flag} {exc.field}"
        raise type(exc)(exc.message, file=exc.file, field=where, line=exc.line) from None


def _validate(args: argparse.Namespace, out: Any) -> tuple[Any, Any, Any, dict, dict]:
    """Check every argument and build, without running, what the search will run (its
    estimator, environment and the stacks at the bounds): (axis or dims, criterion,
    config, sequence options, fixed). Raises VioGymError naming the flag; writes nothing."""
    import json
    import math

    from vio_gym.errors import VioGymError, check_number
    from vio_gym.search import Axis, Criterion, Evaluator, parse_dimension
    from vio_gym.search.space import stack_of
    from vio_gym.search.trials import check_metric
    from vio_gym.sweep.scenario import INT_MAX, MAX_SEED_COUNT, find_big_int
    from vio_gym.sweep.store import ResultStore
    from vio_gym.sweep.validation import validate_runs
    from vio_gym.trust import check_trusted
    from vio_gym.yaml_input import parse_key_values

    try:
        config = json.loads(args.config, parse_constant=lambda c: math.nan)
    except ValueError as exc:
        raise VioGymError(f"not JSON ({exc})", field="--config") from None
    if not isinstance(config, dict):
        raise VioGymError("must be a JSON object", field="--config")
    from vio_gym.errors import find_non_finite

    bad = find_non_finite(config)
    if bad is not None:
        raise VioGymError(f"{bad[0]} must be finite", field="--config")
    options = parse_key_values(args.option, field="--option")
    # integers are SQLite integers in the results folder: 64 bits
    for flag, value in (("--config", config), ("--option", options)):
        big = find_big_int(value)
        if big is not None:
            raise VioGymError(f"{big[0]}: an integer must fit in 64 bits, got {str(big[1])[:30]}...", field=flag)
        bad = find_non_finite(value)
        if bad is not None:
            raise VioGymError(f"{bad[0]} must be finite", field=flag)
    check_trusted(args.estimator, config, allow_import=args.allow_import, field="--estimator")
    if not 0 <= args.seed <= INT_MAX:
        raise VioGymError(f"must be an integer in [0, 2**63 - 1], got {args.seed}", field="--seed")
    check_number(args.max_rmse, "--max-rmse", low=0.0, optional=True)
    try:
        criterion = Criterion(max_rmse=args.max_rmse, min_coverage=args.min_coverage, metric=args.metric,
                              allow_failure=args.allow_failure)
    except VioGymError as exc:
        raise VioGymError(exc.message, field={"metric": "--metric", "max_rmse": "--max-rmse",
                                              "min_coverage": "--min-coverage"}.get(exc.field, exc.field)) from None
    fixed: dict = {}
    if args.verb == "threshold":
        with _flag("--axis"):
            ax = Axis.parse(args.axis)
        fixed = parse_key_values(args.fixed, field="--fixed")
        ax = Axis(ax.name, ax.argument, fixed, ax.label)
        limit = check_number(args.limit, "--limit")
        if limit == ax.identity:
            raise VioGymError(f"equals the identity of {ax.label} ({limit:g}): nothing to search", field="--limit")
        check_number(args.tol, "--tol", low=0.0, low_open=True, optional=True)
        if args.start is not None:
            check_number(args.start, "--start", low=0.0, low_open=True, high=abs(limit - ax.identity))
        if not 1 <= args.seeds <= MAX_SEED_COUNT:
            raise VioGymError(f"must be in [1, {MAX_SEED_COUNT}], got {args.seeds}", field="--seeds")
        what, bounds = ax, [[ax.entry(limit)]]
        field = "--axis"
    else:
        with _flag("--dim"):
            what = [parse_dimension(d) for d in args.dim]
        if args.verb == "schedule":
            what = _schedule_space(args) + what
            if not what:
                raise VioGymError("give the dimensions events may take (--dim or --space)", field="--dim")
        bounds = []
        for i, d in enumerate(what):
            for b in (d.low, d.high):
                x = [dd.identity for dd in what]
                x[i] = b
                bounds.append(list(stack_of(what, x)))
        field = "--dim"
        if args.verb == "failure" and not 1 <= args.max_examples <= MAX_TRIALS:
            raise VioGymError(f"must be in [1, {MAX_TRIALS}], got {args.max_examples}", field="--max-examples")
        if args.verb == "worst":
            if not 1 <= args.budget <= MAX_TRIALS:
                raise VioGymError(f"must be in [1, {MAX_TRIALS}], got {args.budget}", field="--budget")
            check_metric(args.objective, "--objective")
        if args.verb == "schedule":
            fixed = _schedule_options(args, options)
            # every dimension at its bound as an event from 0 s: the spec parser sees the schedule keys
            bounds = [[{**e, "at": 0.0} for e in stack] for stack in bounds]
    ResultStore.check_target(out, "search")
    probe = Evaluator(args.estimator, args.sequence, estimator_config=config, sequence_options=options,
                      criterion=criterion)
    specs = [probe.run_spec(stack, args.seed) for stack in bounds] or [probe.run_spec([], args.seed)]
    validate_runs(specs, estimator_field=lambda s: ("--estimator", f"{args.estimator!r} with --config {args.config}"),
                  sequence_field=lambda s: ("--sequence", ""), stack_field=lambda s: (field, "at a bound"))
    return what, criterion, config, options, fixed


def _schedule_space(args: argparse.Namespace) -> list:
    """The dimensions of ``--space`` (its other keys fill the flags not given)."""
    if args.space is None:
        return []
    from vio_gym.search.schedule import ScheduleBudget, load_schedule_space

    space = load_schedule_space(args.space)
    for key, flag in (("horizon", "horizon"), ("onset_step", "onset_step"), ("duration_step", "duration_step")):
        if key in space and getattr(args, flag) is None:
            setattr(args, flag, space[key])
    budget = space.get("budget") or ScheduleBudget()
    for key in ("max_events", "max_strength", "max_duration", "max_energy"):
        if getattr(args, key) is None and "budget" in space:
            setattr(args, key, getattr(budget, key))
    return list(space["dimensions"])


def _schedule_options(args: argparse.Namespace, options: dict) -> dict:
    """The schedule search's grids and budget from the flags, checked (field = the flag):
    ``{"horizon", "onset_step", "duration_step", "budget"}``."""
    from vio_gym.errors import VioGymError, check_number
    from vio_gym.search.schedule import ScheduleBudget

    horizon = args.horizon
    if horizon is None:
        if "duration" not in options:
            raise VioGymError("give the mission length (s), or the sequence option -o duration=...",
                              field="--horizon")
        horizon = options["duration"]
        flag = "--option duration"
    else:
        flag = "--horizon"
    horizon = check_number(horizon, flag, low=0.0, low_open=True, high=366 * 86400.0)
    onset = check_number(0.5 if args.onset_step is None else args.onset_step, "--onset-step", low=0.0,
                         low_open=True, high=horizon)
    duration = check_number(args.duration_step, "--duration-step", low=0.0, low_open=True, high=horizon,
                            optional=True)
    if horizon / onset > MAX_TRIALS:
        raise VioGymError(f"{horizon:g} s / {onset:g} s is more than {MAX_TRIALS} onsets", field="--onset-step")
    if duration is not None and horizon / duration > MAX_TRIALS:
        raise VioGymError(f"{horizon:g} s / {duration:g} s is more than {MAX_TRIALS} durations",
                          field="--duration-step")
    if not 1 <= args.max_examples <= MAX_TRIALS:
        raise VioGymError(f"must be in [1, {MAX_TRIALS}], got {args.max_examples}", field="--max-examples")
    fields = {"max_events": "--max-events", "max_strength": "--max-strength", "max_duration": "--max-duration",
              "max_energy": "--max-energy"}
    try:
        budget = ScheduleBudget(3 if args.max_events is None else args.max_events,
                                1.0 if args.max_strength is None else args.max_strength,
                                args.max_duration, args.max_energy)
    except VioGymError as exc:
        raise VioGymError(exc.message, field=fields.get(exc.field, exc.field)) from None
    return {"horizon": horizon, "onset_step": onset, "duration_step": duration, "budget": budget}


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from vio_gym.atomic import atomic_write
    from vio_gym.cli.run import gt_association_of
    from vio_gym.search import Evaluator, find_failure, find_threshold, worst_case

    assoc = gt_association_of(args)  # a bad --gt-* value fails before anything is written
    from vio_gym.output_folder import guard_output_files

    # a missing folder is made only inside the current one; a user's file is not replaced
    outputs = guard_output_files(args, "json", command="search")
    given = args.gt_association != "auto" or args.gt_max_gap is not None or args.gt_max_diff is not None
    out = Path(args.out) if args.out else Path("results") / "search"
    what, criterion, config, options, fixed = _validate(args, out)
    evaluate = Evaluator(
        args.estimator, args.sequence, estimator_config=config, sequence_options=options,
        criterion=criterion, store=out, tags={"protocol": f"search-{args.verb}"},
        ground_truth=assoc if given else None,
    )
    try:
        if args.verb == "threshold":
            ax = what
            result = find_threshold(evaluate, ax, args.limit, tol=args.tol, start=args.start,
                                    seeds=range(args.seeds))
            for level, failed in result.levels:
                print(f"  {ax.label} = {level:.6g}: {'fails' if failed else 'tracks'}")
            print(result)
        elif args.verb == "failure":
            result = find_failure(evaluate, what, seed=args.seed, max_examples=args.max_examples)
            if not result.found:
                print(f"no failure found in the box ({len(result.runs)} trials)")
            for e in result.examples:
                print(f"  fails with {e.levels}: {'; '.join(e.trial.violations)}")
            for t in result.thresholds.values():
                print(f"  {t}")
            print(f"axes that matter: {', '.join(result.axes) or 'none'} ({result.executed} runs)")
        elif args.verb == "schedule":
            from vio_gym.search.schedule import find_schedule_failure

            result = find_schedule_failure(evaluate, what, seed=args.seed, max_examples=args.max_examples, **fixed)
            for e in result.events:
                print(f"  {e.describe()}")
            print(result)
        else:
            result = worst_case(evaluate, what, budget=args.budget, objective=args.objective, seed=args.seed)
            print(result)
    finally:
        evaluate.save_plan("search", metric="penalised_rmse")
    if args.json:
        with outputs:
            atomic_write(args.json, json.dumps(result.to_dict(), indent=1, default=str))
    print(f"{evaluate.executed} runs -> {out}")
    return 0
