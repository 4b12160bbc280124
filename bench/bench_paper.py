"""The paper, reproduced: ``vio-gym paper`` on a results folder of ``scenarios/paper.yaml``.

Writes section ``paper`` of ``bench/RESULTS.md``: what the folder holds (the full
protocol, or a subset: the filter and runs per system), the claims table (each claim's
verdict beside the paper's value, with the runs it used of the full protocol's), the cost
table (per system and protocol: runs done, wall and CPU hours summed over the runs,
measured, or extrapolated to the full protocol, labelled so; each protocol's CPU per run
against the same system's unperturbed runs in the same folder, the baseline), what
``vio-gym paper`` itself costs against reading the folder's results table (its floor),
and the paper's figures (the sensitivity grids and the occlusion heatmaps of both
occluders), copied into ``bench/figures/paper/`` and embedded.

Run: ``python bench/bench_paper.py --results results/paper`` (a folder of
``vio-gym sweep scenarios/paper.yaml``, full or a subset), or without ``--results``:
this bench sweeps a small stated subset itself into ``--scratch`` (default
``results/bench-paper``) -- msckf, the accelerometer bias b_a at its 11 levels, seed 0,
and the unperturbed run: 12 runs of 60 s, about 30 s of CPU each -- a test of the
pipeline, not the paper's protocol. ``--note`` adds a sentence to the section;
``--dry-run`` prints it without writing RESULTS.md or the figures.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from sections import ROOT, bench_arguments, portable_argument, publish, table

FIGURES = ROOT / "bench" / "figures" / "paper"
#: the stated subset the bench sweeps itself (``vio-gym sweep --only``)
DEFAULT_ONLY = {"estimator": ["msckf"], "parameter": ["b_a"], "seed": ["0"]}
CLOCK = time.process_time


def sweep_default(scratch: Path, workers: int) -> Path:
    """Sweep :data:`DEFAULT_ONLY` of ``scenarios/paper.yaml`` into ``scratch`` (resumes)."""
    from vio_gym.sweep.runner import run_sweep
    from vio_gym.sweep.scenario import load_scenario

    os.chdir(ROOT)  # the scenario names its rig relative to the repository root
    sc = load_scenario(ROOT / "scenarios" / "paper.yaml").select(DEFAULT_ONLY, None)
    run_sweep(sc, scratch, workers=workers, progress=True)
    return scratch


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _h(seconds: float | None) -> str:
    if seconds is None:
        return "–"
    return f"{seconds / 3600:.2f}" if seconds >= 36 else f"{seconds / 3600:.4f}"


def companion(folder: Path, claims_file: Path, portable=str) -> list[str]:
    """Markdown of a companion folder judged with its own claims file (e.g.
    ``scenarios/paper_openvins_online.yaml`` with ``scenarios/paper_openvins_online_claims.yaml``):
    what it holds, its claims table and its cost."""
    from vio_gym.paper.claims import evaluate, load_claims
    from vio_gym.paper.cost import costs, full_protocol, subset_statement, with_planned
    from vio_gym.report.table import results_table
    from vio_gym.sweep.store import ResultStore

    claims = load_claims(claims_file)
    with ResultStore(folder) as store:
        _, rows = results_table(store)
        plan = store.plan()
        full = full_protocol(plan, store.root)
    results = evaluate(claims, rows, plan, full=full)
    name = (plan.get("scenario") or {}).get("name", Path(folder).name)
    rel = portable(str(Path(claims_file).resolve())).replace(str(ROOT) + "/", "")
    out = ["", f"### Companion: `{name}` (`vio-gym paper {portable(str(Path(folder).resolve()))} --claims {rel}`)",
           "", " ".join(_cell(line) + "." for line in subset_statement(rows, full)), ""]
    out.append(table(["claim", "verdict", "the paper", "our measurement", "why"],
                     [[f"`{r.claim.id}`", r.verdict, _cell(r.claim.paper), _cell(r.measured), _cell(r.why or "–")]
                      for r in results], align="lllll"))
    total = [c for c in with_planned(costs(rows, full), plan) if c.runs_done]
    if total:
        out += ["", "Cost: " + "; ".join(f"{c.system} {c.protocol} {c.runs_done}/{c.runs_full} runs, "
                                         f"{_h(c.cpu_s)} CPU h, {c.mean_cpu_s:.1f} s per run"
                                         for c in total if c.mean_cpu_s is not None) + "."]
    return out


def build(results: Path, figures_to: Path | None, *, note: str = "",
          also: list[tuple[Path, Path]] = ()) -> tuple[str, list[str]]:
    """(the section's Markdown, the registered estimators it measured) of ``results``;
    the figures are copied into ``figures_to`` (None: not copied, not embedded)."""
    from vio_gym.estimators import load_estimator
    from vio_gym.paper.claims import NOT_MEASURABLE, REPRODUCED, evaluate, load_claims
    from vio_gym.paper.cost import ALL, NOT_MEASURED
    from vio_gym.paper.page import write_paper
    from vio_gym.report.table import results_table
    from vio_gym.sweep.store import ResultStore

    claims = load_claims()
    with ResultStore(results) as store, tempfile.TemporaryDirectory(prefix="bench_paper_") as tmp:
        t0 = CLOCK()
        _, rows = results_table(store)
        t_table = CLOCK() - t0
        plan = store.plan()
        t0 = CLOCK()
        evaluate(claims, rows, plan)
        t_claims = CLOCK() - t0
        t0 = CLOCK()
        page = write_paper(store, Path(tmp) / "page", claims=claims)
        t_page = CLOCK() - t0
        figs = page.figures
        copied: list[str] = []
        if figures_to is not None:
            figures_to.mkdir(parents=True, exist_ok=True)
            for old in figures_to.glob("*.png"):
                old.unlink()
            for name in figs["sensitivity"] + figs["heatmap"]:
                shutil.copyfile(Path(tmp) / "page" / name, figures_to / name)
                copied.append(name)
        times = [(rec.started, rec.finished) for rec in store.records() if rec.status in ("ok", "failed")
                 and rec.started > 0]
        span = (max(f for _, f in times) - min(s for s, _ in times)) if times else None

    results_name = portable_argument(str(Path(results).resolve()))

    def portable(text: object) -> str:  # no path of this machine in RESULTS.md
        out = str(text).replace(str(Path(results).resolve()), results_name)
        return _cell(out.replace(str(ROOT) + "/", ""))

    def cut(text: str, n: int = 240) -> str:
        return text if len(text) <= n else text[: n - 1] + "…"
    body = ["## The paper, reproduced (`bench/bench_paper.py`)", ""]
    if note:
        body += [note, ""]
    body += [f"`vio-gym paper {results_name}` on the results folder of `vio-gym sweep scenarios/paper.yaml`. "
             "**" + portable(page.subset[0]) + ".** " + " ".join(portable(s) + "." for s in page.subset[1:]), ""]
    n = {v: sum(r.verdict == v for r in page.results) for v in (REPRODUCED, "differs", NOT_MEASURABLE)}
    partial = sum(r.partial and r.verdict != NOT_MEASURABLE for r in page.results)
    body += [f"### The paper's claims ({len(page.results)}: {n[REPRODUCED]} reproduced, {n['differs']} differ, "
             f"{n[NOT_MEASURABLE]} not measurable here; {partial} verdicts rest on a subset)", ""]
    body.append(table(["claim", "verdict", "the paper", "our measurement", "why", "runs used / of the full protocol"],
                      [[f"`{r.claim.id}`", r.verdict, _cell(r.claim.paper), _cell(r.measured), cut(portable(r.why or "–")),
                        _cell(("subset: " if r.partial else "") + r.basis if r.basis else "–")]
                       for r in page.results], align="llllll"))
    body += ["", "### What it costs", "",
             "Per system and protocol: runs finished of the full protocol's; wall and CPU hours summed over them "
             "(CPU: each run's process, every thread, and the estimator's child processes, `run_cpu_time`); "
             "the full protocol's hours, **measured** when every run is done, else **extrapolated** (mean per run x "
             "runs of the full protocol). *x unperturbed*: CPU per run against the same system's unperturbed runs "
             "in this folder (the baseline). A sweep on N workers takes about 1/N of the summed wall time.", ""]
    base = {c.system: c.mean_cpu_s for c in page.costs if c.protocol == "baseline" and c.mean_cpu_s}
    idle = {c.system for c in page.costs if c.protocol == ALL and c.runs_done == 0}
    cost_rows, lower = [], False
    for c in page.costs:
        if c.system in idle and c.protocol != ALL:
            continue
        star = "*" if c.runs_done and c.cpu_recorded < c.runs_done else ""
        lower |= bool(star)
        ratio = (f"{c.mean_cpu_s / base[c.system]:.2f}" if c.mean_cpu_s and base.get(c.system)
                 and c.protocol not in ("baseline", ALL) else "–")
        cost_rows.append([c.system, c.protocol if c.protocol != ALL else "**all**", f"{c.runs_done}/{c.runs_full}",
                          _h(c.wall_s) if c.runs_done else "–", (_h(c.cpu_s) + star) if c.runs_done else "–",
                          f"{c.mean_cpu_s:.1f}" if c.mean_cpu_s is not None else "–", ratio,
                          _h(c.full_wall_s), _h(c.full_cpu_s), c.basis if c.basis != NOT_MEASURED else "not measured"])
    body.append(table(["system", "protocol", "runs", "wall h", "CPU h", "CPU s / run", "x unperturbed",
                       "full: wall h", "full: CPU h", "basis"], cost_rows, align="llrrrrrrrl"))
    if lower:
        body += ["", "\\* some runs were recorded before `run_cpu_time` existed: their CPU is the estimator's steps "
                     "alone (`cost_total`), a lower bound."]
    if span is not None:
        body += ["", f"The folder's runs span {span / 3600:.2f} h of wall-clock time from the first start to the "
                     "last finish (resumes and pauses included)."]
    floor = max(t_table, 1e-3)
    again = ", its scenario expanded again to count the full protocol" if page.full.subset else ""
    body += ["", f"`vio-gym paper` itself, CPU in this process: reading the results table (the floor of any "
                 f"analysis, the baseline) {t_table:.3f} s; judging the {len(page.results)} claims {t_claims:.2f} s "
                 f"({t_claims / floor:.0f}x{again}); the whole page with "
                 f"{len(figs['sensitivity']) + len(figs['heatmap'])} figures {t_page:.1f} s ({t_page / floor:.0f}x).",
             ""]
    if copied:
        body += ["### The paper's figures", "",
                 "Sensitivity grid (the paper's Fig. sensitivity_grid: the nine parameters in its 3 x 3 order, "
                 "mean ± std over seeds; a panel without runs says so):", ""]
        body += [f"![{name}](figures/paper/{name})" for name in copied if name.startswith("sensitivity_")]
        heat = [name for name in copied if name.startswith("heatmap_")]
        if heat:
            body += ["", "Occlusion x dynamics heatmaps (the paper's Fig. occlusion_dynamics_heatmaps, one per "
                         "system; `occlusion`: the paper's centred cut-out, `occlusion_actor`: the rendered actor):",
                     ""]
            body += [f"![{name}](figures/paper/{name})" for name in heat]
        else:
            body += ["", "No occlusion grid run in this folder: no heatmap."]
    for folder, claims_file in also:
        body += companion(folder, claims_file, portable_argument)
    labels = sorted({str(r.get("estimator")) for r in rows if r.get("estimator")})
    estimators = []
    for name in labels:
        try:
            load_estimator(name)
            estimators.append(name)
        except Exception:  # noqa: BLE001 - a name not registered here records no version
            pass
    return "\n".join(body).rstrip() + "\n", estimators


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default=None, metavar="DIR",
                    help="a results folder of scenarios/paper.yaml (default: sweep a small stated subset)")
    ap.add_argument("--scratch", default=str(ROOT / "results" / "bench-paper"), metavar="DIR",
                    help="where the default subset is swept (resumed when it exists)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--note", default="", help="a sentence for the section (what the folder is)")
    ap.add_argument("--also", action="append", default=[], metavar="FOLDER=CLAIMS",
                    help="a companion results folder judged with its own claims file (repeatable)")
    bench_arguments(ap)
    args = ap.parse_args()
    note = args.note
    if args.results is None:
        results = sweep_default(Path(args.scratch), args.workers)
        note = (note + " " if note else "") + (
            "This bench swept its own small stated subset (msckf, b_a at its 11 levels, seed 0, and the "
            "unperturbed run; 12 of the protocol's 2,400 runs): a test of the pipeline, not the paper's protocol.")
    else:
        results = Path(args.results)
    also = []
    for item in args.also:
        folder, sep, claims_file = item.partition("=")
        if not sep:
            ap.error(f"--also {item!r}: expected FOLDER=CLAIMS")
        also.append((Path(folder), Path(claims_file)))
    body, estimators = build(results, None if args.dry_run else FIGURES, note=note, also=also)
    publish("paper", body, args, script=__file__, estimators=estimators)


if __name__ == "__main__":
    main()
