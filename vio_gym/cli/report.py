"""``vio-gym report OUT``: the paper's figures and tables of a sweep, as HTML + PNG."""

from __future__ import annotations

import argparse

COMMAND = "report"
HELP = "write the HTML report (sensitivity grid, heatmaps, galleries, tables) of a sweep"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="results folder written by 'vio-gym sweep'")
    parser.add_argument("--to", default=None, help="report folder (default: OUT/report)")
    parser.add_argument("--metric", default=None,
                        help="RMSE to plot: penalised_rmse, ate_rmse, final_ate_rmse (default: the scenario's)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vio_gym.report import write_report
    from vio_gym.sweep.store import ResultStore

    with ResultStore(args.out) as store:
        index = write_report(store, Path(args.to) if args.to else None, metric=args.metric)
    print(f"report: {index}")
    return 0
