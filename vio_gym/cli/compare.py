"""``vio-gym compare BASE NEW``: did NEW make the estimator less robust or less accurate?

Exit code 0: ``same`` (shown within the tolerance) or ``better``; 1: ``worse`` (a parameter
or the pooled test); 3: ``inconclusive`` (no regression shown, and no equivalence either:
the summary says which seeds or levels would decide); 2: the folders cannot be compared,
or bad input (one line says why).
"""

from __future__ import annotations

import argparse

COMMAND = "compare"
HELP = ("compare two results folders run by run: better/same (exit 0), worse (exit 1) or inconclusive "
        "(exit 3)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("base", help="results folder of the reference (e.g. main's estimator)")
    parser.add_argument("new", help="results folder of the candidate (e.g. this commit's)")
    parser.add_argument("--label", default=None, help="the estimator label to compare in both folders")
    parser.add_argument("--base-label", default=None, help="the estimator label in BASE")
    parser.add_argument("--new-label", default=None, help="the estimator label in NEW")
    parser.add_argument("--metric", default=None,
                        help="error metric of the accuracy test: penalised_rmse (default: BASE's scenario metric), "
                             "ate_rmse, final_ate_rmse")
    parser.add_argument("--alpha", type=float, default=0.01,
                        help="family-wise level of the tests, Holm over the parameters (default 0.01)")
    parser.add_argument("--tolerance", type=float, default=0.10,
                        help="relative change of the median error ratio that counts (default 0.10 = 10 %%)")
    parser.add_argument("--factor", type=float, default=None,
                        help="a run of either folder is tolerated when it tracks and its penalised RMSE is at most "
                             "FACTOR x BASE's unperturbed run of the same seed (default: BASE's scenario "
                             "failure_factor, else 2, as the card and the report)")
    parser.add_argument("--max-error", type=float, default=None, metavar="METRES",
                        help="absolute criterion instead: tolerated when it tracks and its penalised RMSE is at "
                             "most METRES, in both folders")
    parser.add_argument("--equivalence-alpha", type=float, default=0.05,
                        help="level of the equivalence tests behind 'same' (default 0.05)")
    parser.add_argument("--failure-margin", type=float, default=0.2,
                        help="'same' must show that fewer than this fraction of the pairs fail only in NEW "
                             "(default 0.2)")
    parser.add_argument("--floor", type=float, default=0.001, help="smallest RMSE that counts, metres (default 0.001)")
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the comparison as JSON")
    parser.add_argument("--junit", default=None, metavar="FILE", help="also write JUnit XML (a case per parameter)")
    parser.add_argument("--markdown", default=None, metavar="FILE", help="also write the Markdown summary")
    parser.add_argument("--overwrite", action="store_true",
                        help="let --json/--junit/--markdown replace files vio-gym cannot prove it wrote")


def run(args: argparse.Namespace) -> int:
    import sys

    from vio_gym.atomic import atomic_write
    from vio_gym.card import Criterion
    from vio_gym.compare import compare, to_json_text, to_junit, to_markdown
    from vio_gym.output_folder import guard_output_files

    # a missing folder is made only inside the current one; a user's file is not replaced
    outputs = guard_output_files(args, "json", "junit", "markdown", command="compare")
    base_label = args.base_label or args.label
    new_label = args.new_label or args.label
    factor = args.factor
    if factor is None:  # BASE's scenario's, as its card and report judge
        from vio_gym.sweep.store import ResultStore

        with ResultStore(args.base) as base:
            factor = (base.plan().get("scenario") or {}).get("failure_factor") or 2.0
    report = compare(args.base, args.new, base_label=base_label, new_label=new_label, metric=args.metric,
                     alpha=args.alpha, tolerance=args.tolerance, floor=args.floor,
                     criterion=Criterion(factor=factor, floor=args.floor, max_error=args.max_error),
                     equivalence_alpha=args.equivalence_alpha, failure_margin=args.failure_margin)
    text = to_markdown(report)
    sys.stdout.write(text)
    with outputs:
        if args.markdown:
            atomic_write(args.markdown, text)
        if args.json:
            atomic_write(args.json, to_json_text(report))
        if args.junit:
            atomic_write(args.junit, to_junit(report))
    return report.exit_code
