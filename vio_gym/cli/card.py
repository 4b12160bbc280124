"""``vio-gym card RESULTS``: robustness cards (Markdown, HTML, JSON) of a sweep.

The cards folder (``--out``, default ``RESULTS/cards``) keeps a manifest of the files
written (:mod:`vio_gym.output_folder`): writing again replaces those, unchanged, and no
other file unless ``--overwrite``; every file the cards would replace is checked before
any is written. A missing parent folder of ``--out`` is made only inside the current folder.
"""

from __future__ import annotations

import argparse

COMMAND = "card"
HELP = "write a robustness card per estimator and sequence of a sweep (Markdown, HTML, JSON)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", help="results folder written by 'vio-gym sweep'")
    parser.add_argument("--estimator", default=None, help="only this estimator (its label or its name)")
    parser.add_argument("--sequence", default=None, help="only this sequence id")
    parser.add_argument("--pooled", action="store_true",
                        help="one card per estimator over all its sequences (a level fails if it fails on any)")
    parser.add_argument("--out", default=None, help="cards folder (default: RESULTS/cards)")
    parser.add_argument("--factor", type=float, default=None,
                        help="a run is tolerated when it tracks and its penalised RMSE is at most FACTOR x the "
                             "unperturbed run's of the same seed (default: the scenario's failure_factor, "
                             "as the report uses, else 2)")
    parser.add_argument("--floor", type=float, default=0.001,
                        help="the smallest RMSE bound, in metres (default 0.001)")
    parser.add_argument("--max-error", type=float, default=None, metavar="METRES",
                        help="absolute criterion instead: tolerated when it tracks and its penalised RMSE is at "
                             "most METRES (the same bound for every estimator: cards that compare)")
    parser.add_argument("--reference", default=None, metavar="DIR",
                        help="relative to another results folder's unperturbed runs (e.g. the default "
                             "estimator's), not each card's own, so a worse estimator cannot look more robust")
    parser.add_argument("--reference-label", default=None, metavar="LABEL",
                        help="the estimator of --reference (default: its only one)")
    parser.add_argument("--search", action="append", default=[], metavar="DIR",
                        help="a results folder of 'vio-gym search threshold' runs to sharpen the brackets "
                             "(repeatable; folders inside RESULTS are found on their own)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace files in the cards folder that vio-gym cannot prove it wrote")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from vio_gym.card import Criterion, build_cards, write_cards
    from vio_gym.card.build import reference_rows
    from vio_gym.errors import StoreError
    from vio_gym.output_folder import OwnedOutput
    from vio_gym.sweep.store import ResultStore

    with ResultStore(args.results) as store:
        out = Path(args.out) if args.out else store.root / "cards"
        guard = OwnedOutput(out, command="card", option="--out", overwrite=args.overwrite, error=StoreError)
        guard.check_folder()
        ref = None if args.reference is None else reference_rows(args.reference, args.reference_label)
        what = "" if not ref else f"{ref[0]['label']}'s in {args.reference}"
        factor = args.factor
        if factor is None:  # the report's default, so the two pages judge alike
            factor = (store.plan().get("scenario") or {}).get("failure_factor") or 2.0
        cards = build_cards(store, estimator=args.estimator, sequence=args.sequence, pooled=args.pooled,
                            criterion=Criterion(factor=factor, floor=args.floor, max_error=args.max_error,
                                                reference=what), searches=args.search, reference=ref)
        for name in ["index.html", *(f"{c.name}.{ext}" for c in cards for ext in ("md", "html", "json"))]:
            guard.check(name)  # all of them before any is written
        with guard:
            written = write_cards(cards, out, report=store.root / "report" / "index.html")
    for card, path in zip(cards, written):
        print(f"card: {path} ({len(card.statements)} statements)")
        for s in card.statements:
            print(f"  - {s.text}")
    print(f"index: {out / 'index.html'}")
    return 0
