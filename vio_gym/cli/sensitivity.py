"""``vio-gym sensitivity OUT``: Morris and Sobol' indices of the global protocols of a sweep.

Prints, per global protocol, sequence and estimator label, the indices of the metric
(penalised RMSE by default: failed runs count with their drift-penalised value) and of
the probability of failure (where any run failed), with their confidence intervals and
units, ranked, and beside the one-at-a-time ranking of the same estimator when the
folder (or ``--oat FOLDER``) has an ``oat`` protocol. ``--to DIR`` also writes the
μ*–σ plot or the Sobol' bars and a CSV; ``--json FILE`` every number.
"""

from __future__ import annotations

import argparse

COMMAND = "sensitivity"
HELP = "Morris / Sobol' indices (μ*, σ, S1, ST with CIs) of a sweep's global protocols"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="results folder written by 'vio-gym sweep' (a scenario with morris/sobol protocols)")
    parser.add_argument("--metric", default=None,
                        help="response: penalised_rmse, ate_rmse or final_ate_rmse (default: the scenario's)")
    parser.add_argument("--response", choices=("metric", "failure", "both"), default="both",
                        help="analyse the metric, the failure indicator, or both (default; failure only "
                             "where a run failed)")
    parser.add_argument("--protocol", action="append", default=None, help="only this global protocol (repeatable)")
    parser.add_argument("--oat", metavar="FOLDER", default=None,
                        help="results folder of a sweep with an oat protocol to rank against (default: this folder's)")
    parser.add_argument("--to", metavar="DIR", default=None, help="write the plots (PNG) and a CSV of the indices here")
    parser.add_argument("--json", metavar="FILE", default=None, help="write every index as JSON")
    parser.add_argument("--overwrite", action="store_true",
                        help="let --json replace a file vio-gym cannot prove it wrote")


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows]
    return "\n".join(line.rstrip() for line in lines)


def format_result(r, factors: list[dict], comparison=None) -> str:
    """The text block of one result (indices, CIs, units, ranks, the OAT ranking)."""
    from vio_gym.report.sensitivity import index_caption, index_rows

    head = (f"{r.method} '{r.protocol}' — {index_caption(r)}\n"
            f"  {r.used} of {r.planned} {'trajectories' if r.method == 'morris' else 'base samples'} "
            f"({r.runs} runs, {r.failed} failed)")
    if r.excluded:
        head += "; left out: " + ", ".join(f"{n} {k}" for k, n in sorted(r.excluded.items()))
    if not r.ok:
        return head + f"\n  no indices: {r.note}"
    text = head + "\n" + "\n".join("  " + line for line in _table(*index_rows(r, factors, comparison)).splitlines())
    if comparison is not None:
        rho = "–" if comparison.spearman != comparison.spearman else f"{comparison.spearman:.2f}"
        text += (f"\n  OAT ranking from {comparison.source}: {comparison.shared} shared parameters, "
                 f"Spearman rho = {rho} (OAT swing: max − min of the metric over the levels, others unperturbed)")
    return text


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from vio_gym.atomic import atomic_write
    from vio_gym.errors import StoreError
    from vio_gym.output_folder import check_output_options, guard_output_files
    from vio_gym.sensitivity.analysis import FAILURE, analyse, global_protocols
    from vio_gym.sensitivity.oat import compare, oat_effects
    from vio_gym.sweep.store import ResultStore

    check_output_options(args, "to")  # a missing folder is made only inside the current one
    outputs = guard_output_files(args, "json", command="sensitivity")  # ...and a user's file is not replaced
    metrics = ("penalised_rmse", "ate_rmse", "final_ate_rmse")
    if args.metric is not None and args.metric not in metrics:
        raise StoreError(f"unknown metric {args.metric!r}; choose {', '.join(metrics)}", field="--metric")
    with ResultStore(args.out) as store:
        summary = store.plan().get("scenario") or {}
        rows = store.rows()
    protos = global_protocols(summary)
    if not protos:
        kinds = ", ".join(sorted({p.get("kind", "?") for p in summary.get("protocols", [])})) or "none"
        raise StoreError(f"no morris or sobol protocol in this folder's plan (its protocols: {kinds}); "
                         "run a scenario with one first", file=args.out)
    names = {p["name"] for p in protos}
    for name in args.protocol or ():
        if name not in names:
            raise StoreError(f"no global protocol {name!r} (global protocols: {', '.join(sorted(names))})",
                             field="--protocol")
    metric = args.metric or summary.get("metric") or "penalised_rmse"
    responses = {"metric": [metric], "failure": [FAILURE], "both": None}[args.response]
    results = analyse(summary, rows, metric=metric, responses=responses, protocols=args.protocol)
    if args.oat:
        with ResultStore(args.oat) as other:
            oat_summary = other.plan().get("scenario") or {}
            oat = oat_effects(oat_summary, other.rows(), metric)
        if not oat:
            raise StoreError("no oat protocol with finished runs in this folder", file=args.oat, field="--oat")
        source = f"{args.oat} ({oat_summary.get('name', '?')})"
    else:
        oat, source = oat_effects(summary, rows, metric), "this folder's oat protocol"
    factors = {p["name"]: p["design"]["factors"] for p in protos}
    tables = {p["name"]: {f["name"]: f.get("table", "") for f in p["design"]["factors"]} for p in protos}
    blocks, comparisons = [], {}
    for r in results:
        cmp = None
        if r.ok and r.response != FAILURE and r.label in oat:
            cmp = compare(r, oat[r.label], factor_tables=tables[r.protocol], source=source)
            comparisons[id(r)] = cmp
        blocks.append(format_result(r, factors[r.protocol], cmp))
    print("\n\n".join(blocks))
    if args.to:
        from vio_gym.report.sensitivity import global_section

        to = Path(args.to)
        to.mkdir(parents=True, exist_ok=True)
        for p in protos:
            if args.protocol and p["name"] not in args.protocol:
                continue
            global_section(p, results, to, oat=oat or None, oat_source=source)
        print(f"plots and CSV: {to}")
    if args.json:
        doc = []
        for r in results:
            d = r.to_json()
            cmp = comparisons.get(id(r))
            if cmp is not None:
                d["oat"] = {"source": cmp.source, "spearman": None if cmp.spearman != cmp.spearman else cmp.spearman,
                            "rows": [{"parameter": c.parameter, "rank": c.rank, "oat_parameter": c.oat_parameter,
                                      "oat_swing": c.oat_swing, "oat_rank": c.oat_rank} for c in cmp.rows]}
            doc.append(d)
        with outputs:
            atomic_write(args.json, json.dumps(doc, indent=1, allow_nan=False))
    return 0
