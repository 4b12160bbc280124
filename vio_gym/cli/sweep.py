"""``vio-gym sweep SCENARIO``: run every run of a scenario file into a results folder.

Exit codes: 0 every run has a result (``ok`` or ``failed``); 1 some runs ended in
``error`` (the harness could not finish them: run the same command again to retry
them); 2 bad input (nothing was run or written).
"""

from __future__ import annotations

import argparse

COMMAND = "sweep"
HELP = "run a scenario file (resumable) on a process pool, Dask or Ray"
#: The most runs in flight ``--workers`` may ask for (each is a process of its own).
MAX_WORKERS = 1024


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario YAML file, or a bundled scenario's name (smoke, demo, ...)")
    parser.add_argument("--out", default=None, help="results folder (default: results/<scenario name>)")
    parser.add_argument("--executor", choices=("process", "dask", "ray"), default="process",
                        help="where runs execute (default: local process pool)")
    parser.add_argument("--workers", type=int, default=None, help="runs in flight (default: cores)")
    parser.add_argument("--address", default=None, help="scheduler address of a Dask or Ray cluster")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again runs recorded as failed (errors are always run again)")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per run before it is killed (default: the scenario's)")
    parser.add_argument("--dry-run", action="store_true",
                        help="validate (build every estimator and perturbation stack) and list the runs, run nothing")
    parser.add_argument("--allow-import", action="store_true",
                        help="allow estimators named module:Class, config values that name code (fail_if, a build or "
                             "spec that is not vio-gym's own) and files outside the scenario's folder, the "
                             "current folder and vio-gym's cache: they import or run code the scenario names")
    parser.add_argument("--only", action="append", default=None, metavar="KEY=VALUE",
                        help="run only the runs that match: estimator=, sequence=, protocol=, parameter=, seed= "
                             "(wildcards; repeat: several values of one key are any of them, different keys all "
                             "of them); the baseline runs of what is kept stay")
    parser.add_argument("--fraction", type=float, default=None, metavar="F",
                        help="run about F (0 < F <= 1) of each protocol's runs, chosen deterministically and "
                             "stratified (every oat level, grid axis level and list run keeps a run; a Morris or Sobol' "
                             "design keeps its first trajectories or base samples); the results folder records "
                             "the subset")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vio_gym.errors import VioGymError, check_number
    from vio_gym.sweep.executors import check_executor
    from vio_gym.sweep.runner import describe_run, run_sweep
    from vio_gym.sweep.scenario import MAX_SECONDS, MIN_TIMEOUT, load_scenario
    from vio_gym.sweep.validation import validate_scenario

    check_executor(args.executor, workers=args.workers, address=args.address)
    if args.workers is not None and args.workers > MAX_WORKERS:
        raise VioGymError(f"must be at most {MAX_WORKERS}, got {args.workers}", field="--workers")
    if args.timeout is not None:  # the bounds of a scenario's timeout (1 s to 7 days)
        check_number(args.timeout, "--timeout", low=MIN_TIMEOUT, high=MAX_SECONDS)
    from vio_gym.sweep.subset import check_fraction, describe_subset, parse_only

    only = parse_only(args.only)
    fraction = None if args.fraction is None else check_fraction(args.fraction)
    scenario = load_scenario(args.scenario, allow_import=args.allow_import)
    full = None
    if only or fraction is not None:
        full = len(scenario.expand())
        scenario = scenario.select(only, fraction)
    if args.dry_run:
        specs = scenario.expand()
        checked = validate_scenario(scenario, specs)
        for spec in specs:
            print(f"{spec.run_id}  {describe_run(spec)}")
        of = "" if full is None else f" of {full} (subset: {describe_subset(scenario.subset)})"
        print(f"{len(specs)} runs{of} ({checked.estimators} estimator configs, {checked.environments} "
              f"environments and {checked.stacks} perturbation stacks built and valid)")
        return 0
    out = Path(args.out) if args.out else Path("results") / scenario.name
    summary = run_sweep(
        scenario,
        out,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        retry_failed=args.retry_failed,
        timeout=args.timeout,
        progress=not args.quiet,
    )
    of = "" if full is None else f" of {full} (subset: {describe_subset(scenario.subset)})"
    print(
        f"{summary.planned} runs{of}: {summary.skipped} already finished, {summary.executed} run now "
        f"({summary.failed} failed, {summary.errors} errors) in {summary.seconds:.0f} s -> {summary.out}"
    )
    if summary.errors:
        import sys

        print(f"vio-gym: {summary.errors} runs ended in error (the harness, not the estimator: killed from "
              "outside, harness timeout or executor); run the same command again to rerun them",
              file=sys.stderr)
        return 1
    return 0
