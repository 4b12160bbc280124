"""``vio-gym paper OUT``: the paper's claims beside our measurement, and its figures.

The claims (``--claims``, default the bundled ``scenarios/paper_claims.yaml``) are
judged against the results folder OUT (:mod:`vio_gym.paper`). Printed: what the folder
holds (the full protocol, or a subset: the filter and runs present per system), the
claims table (a verdict resting on a subset says which runs it used), and the cost table
(:mod:`vio_gym.paper.cost`: runs done, wall and CPU hours per system and protocol,
measured or extrapolated to the full protocol). A page is written (``--to``, default
``OUT/paper``: index.html, claims.csv, cost.csv, the sensitivity grids and heatmaps as
PNG). The page folder keeps a manifest of the files written
(:mod:`vio_gym.output_folder`), as ``vio-gym report --to`` does: writing again replaces
those, unchanged, and no other file unless ``--overwrite``.
"""

from __future__ import annotations

import argparse

COMMAND = "paper"
HELP = "judge the paper's claims (paper_claims.yaml) against a sweep's results; write its page and figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="results folder written by 'vio-gym sweep' (of scenarios/paper.yaml)")
    parser.add_argument("--claims", default=None, metavar="FILE",
                        help="claims file (default: the bundled scenarios/paper_claims.yaml)")
    parser.add_argument("--to", default=None, metavar="DIR", help="page folder (default: OUT/paper)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace files in the page folder that vio-gym cannot prove it wrote")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vio_gym.errors import StoreError
    from vio_gym.output_folder import OwnedOutput
    from vio_gym.paper.claims import load_claims
    from vio_gym.paper.page import format_page, write_paper
    from vio_gym.sweep.store import ResultStore

    claims = load_claims(args.claims)  # a bad claims file: one line, before the folder is touched
    to = Path(args.to) if args.to else None
    with ResultStore(args.out) as store:
        guard = OwnedOutput(to if to is not None else store.root / "paper", command="paper",
                            option="--to", overwrite=args.overwrite, error=StoreError)
        guard.check_folder()
        for name in ("index.html", "claims.csv", "cost.csv"):
            guard.check(name)
        with guard:
            page = write_paper(store, to, claims=claims)
    print(format_page(page))
    print(f"paper: {page.index}")
    return 0
