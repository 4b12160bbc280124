"""``vio-gym report OUT``: the paper's figures and tables of a sweep, as HTML + PNG.

The report folder (``--to``, default ``OUT/report``) keeps a manifest of the files the
report wrote (:mod:`vio_gym.output_folder`): writing again replaces those, unchanged, and
no other file (``index.html`` of the user's, say) unless ``--overwrite``. A missing parent
folder of ``--to`` is made only inside the current folder.
"""

from __future__ import annotations

import argparse

COMMAND = "report"
HELP = "write the HTML report (sensitivity grid, heatmaps, galleries, tables) of a sweep"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="results folder written by 'vio-gym sweep'")
    parser.add_argument("--to", default=None, help="report folder (default: OUT/report)")
    parser.add_argument("--metric", default=None,
                        help="RMSE to plot: penalised_rmse, ate_rmse, final_ate_rmse (default: the scenario's)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace files in the report folder that vio-gym cannot prove it wrote")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vio_gym.errors import StoreError
    from vio_gym.output_folder import OwnedOutput
    from vio_gym.report import write_report
    from vio_gym.sweep.store import ResultStore

    to = Path(args.to) if args.to else None
    with ResultStore(args.out) as store:
        guard = OwnedOutput(to if to is not None else store.root / "report", command="report",
                            option="--to", overwrite=args.overwrite, error=StoreError)
        guard.check_folder()
        for name in ("index.html", "results.csv"):  # the files every report writes: checked first
            guard.check(name)
        with guard:
            index = write_report(store, to, metric=args.metric)
    print(f"report: {index}")
    return 0
