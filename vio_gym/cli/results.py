"""``vio-gym results OUT``: print the results table of a sweep, or export it."""

from __future__ import annotations

import argparse

COMMAND = "results"
HELP = "print or export (CSV, Parquet) the results table of a sweep folder"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="results folder written by 'vio-gym sweep'")
    parser.add_argument("--csv", metavar="FILE", help="write the table as CSV")
    parser.add_argument("--parquet", metavar="FILE", help="write the table as Parquet (needs pyarrow)")
    parser.add_argument("--all", action="store_true",
                        help="include runs no longer in the scenario's last plan")
    parser.add_argument("--status", choices=("ok", "failed", "error"), help="only runs with this status")
    parser.add_argument("--columns", default=None, metavar="A,B,...|all",
                        help="columns to print (default: a narrow set -- run_id, status, label, protocol, "
                             "point (parameter=level or grid axes), seed, penalised RMSE, ATE %% of path, "
                             "coverage, diverged, reason; a partial final ATE is printed with its span); 'all' prints every column; CSV and Parquet hold every column")
    parser.add_argument("--overwrite", action="store_true",
                        help="let --csv/--parquet replace a file vio-gym cannot prove it wrote")


def run(args: argparse.Namespace) -> int:
    from vio_gym.output_folder import guard_output_files

    # a missing folder is made only inside the current one; a user's file is not replaced
    outputs = guard_output_files(args, "csv", "parquet", command="results")
    from vio_gym.report.table import (
        format_narrow,
        format_table,
        results_table,
        select_columns,
        write_csv,
        write_parquet,
    )
    from vio_gym.sweep.store import ResultStore

    with ResultStore(args.out) as store:
        columns, rows = results_table(store, planned_only=not args.all)
    if args.status:
        rows = [r for r in rows if r["status"] == args.status]
    shown = select_columns(columns, rows, args.columns)  # a bad --columns fails before anything is written
    with outputs:
        if args.csv:
            write_csv(args.csv, columns, rows)
        if args.parquet:
            write_parquet(args.parquet, columns, rows)
    if not (args.csv or args.parquet):
        import os
        import sys

        try:
            print(format_table(shown, rows) if args.columns == "all" else format_narrow(shown, rows))
            sys.stdout.flush()
        except BrokenPipeError:  # `vio-gym results OUT | head`
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0
