"""``vio-gym sweep SCENARIO``: run every run of a scenario file into a results folder."""

from __future__ import annotations

import argparse

COMMAND = "sweep"
HELP = "run a scenario file (resumable) on a process pool, Dask or Ray"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="scenario YAML file (see scenarios/)")
    parser.add_argument("--out", default=None, help="results folder (default: results/<scenario name>)")
    parser.add_argument("--executor", choices=("process", "dask", "ray"), default="process",
                        help="where runs execute (default: local process pool)")
    parser.add_argument("--workers", type=int, default=None, help="runs in flight (default: cores)")
    parser.add_argument("--address", default=None, help="scheduler address of a Dask or Ray cluster")
    parser.add_argument("--retry-failed", action="store_true", help="run again runs recorded as failed")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per run before it is killed (default: the scenario's)")
    parser.add_argument("--dry-run", action="store_true", help="validate and list the runs, run nothing")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vio_gym.errors import VioGymError
    from vio_gym.sweep.runner import describe_run, run_sweep
    from vio_gym.sweep.scenario import load_scenario

    if args.workers is not None and args.workers < 1:
        raise VioGymError(f"must be >= 1, got {args.workers}", field="--workers")
    if args.timeout is not None and not args.timeout > 0:
        raise VioGymError(f"must be > 0, got {args.timeout}", field="--timeout")
    scenario = load_scenario(args.scenario)
    if args.dry_run:
        specs = scenario.expand()
        for spec in specs:
            print(f"{spec.run_id}  {describe_run(spec)}")
        print(f"{len(specs)} runs")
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
    print(
        f"{summary.planned} runs: {summary.skipped} already finished, {summary.executed} run now "
        f"({summary.failed} failed, {summary.errors} errors) in {summary.seconds:.0f} s -> {summary.out}"
    )
    return 0
