"""The regression gate on a real estimator: ``scenarios/gate.yaml`` for ``msckf`` and for
``msckf`` with twice the believed pixel noise (``pixel_noise`` 6 instead of 3) and with
fewer features (``max_features`` 15 instead of 150), then ``vio-gym compare`` of each
against it (and the other way, and against itself), and the robustness cards -- each
weakened one's judged by its own nominal and by msckf's (``--reference``).

Records the verdict table of the comparison (what a CI log shows), the exit codes, and
the CPU time of ``compare`` and ``card`` against reading the two folders' results tables
(the floor of any analysis of them), all in this process (``time.process_time``); the
sweeps' CPU is that of their run processes (reaped by us or by the fork server).

Run: ``python bench/bench_gate.py [--out results/bench-gate] [--workers 2] [--dry-run]``
(three sweeps of 65 runs; a second run resumes them, so delete ``--out`` after an
estimator changed: run ids do not name the estimator's version).
"""

from __future__ import annotations

import argparse
import io
import os
import resource
import time
from pathlib import Path

from sections import ROOT, bench_arguments, publish

CLOCK = time.process_time
WEAK = {"pix2": {"pixel_noise": 6.0}, "max15": {"max_features": 15}}


def children_cpu() -> float:
    """CPU s of this process's finished children and of the multiprocessing fork server's
    (the process executor's workers are the fork server's children, not ours: it reaps
    them, so their CPU time is in its ``cutime``/``cstime``, never in our RUSAGE_CHILDREN)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    total = r.ru_utime + r.ru_stime
    from multiprocessing import forkserver

    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)
    if pid:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return total
        # fields after the name: state is [0], utime stime cutime cstime are [11:15]
        total += sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")
    return total


def sweep(config: dict, out: Path, workers: int) -> tuple[int, int, float]:
    import yaml

    from vio_gym.sweep.runner import run_sweep
    from vio_gym.sweep.scenario import parse_scenario

    data = yaml.safe_load((ROOT / "scenarios" / "gate.yaml").read_text())
    data["levels"] = str(ROOT / "scenarios" / "levels" / "paper.yaml")
    data["estimators"] = [{"name": "msckf", "label": "msckf", "config": config}]
    before = children_cpu()
    summary = run_sweep(parse_scenario(data), out, workers=workers, progress=False, stream=io.StringIO())
    return summary.planned, summary.executed, children_cpu() - before


def timed(fn, repeats: int = 3) -> tuple[object, float]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = CLOCK()
        out = fn()
        best = min(best, CLOCK() - t0)
    return out, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "results" / "bench-gate"))
    ap.add_argument("--workers", type=int, default=2)
    bench_arguments(ap)
    args = ap.parse_args()
    out = Path(args.out)
    base = out / "msckf"
    planned, n_base, cpu = sweep({}, base, args.workers)
    weak = {}
    for name, cfg in WEAK.items():
        weak[name] = out / f"msckf-{name}"
        _, n, c = sweep(cfg, weak[name], args.workers)
        n_base, cpu = n_base + n, cpu + c

    from vio_gym.card import build_cards
    from vio_gym.card.build import reference_rows
    from vio_gym.compare import compare, to_markdown
    from vio_gym.sweep import ResultStore

    def read_both():
        for folder in (base, weak["max15"]):
            with ResultStore(folder) as st:
                st.rows()

    _, t_read = timed(read_both)
    _, t_cmp = timed(lambda: compare(base, weak["max15"]))

    def cards():
        with ResultStore(base) as st:
            return build_cards(st)

    _, t_card = timed(cards)
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    step_s = 0.0
    for folder in (base, *weak.values()):
        with ResultStore(folder) as st:
            step_s += sum(float(r.get("agent_time_total") or 0.0) for r in st.rows())
    resumed = f" (the rest resumed from `--out`); the estimator's step time summed over all {3 * planned} " \
        f"records: {step_s:.0f} s" if n_base < 3 * planned else ""
    body = [
        "## Regression gate (`bench/bench_gate.py`)",
        "",
        f"`scenarios/gate.yaml` ({planned} runs: msckf on 8 s of the synthetic tunnel, seeds 0-4) for `msckf`, "
        f"for `msckf` with `pixel_noise` 6 (default 3) and with `max_features` 15 (default 150). Sweeps run now: "
        f"{n_base} runs, {cpu:.0f} CPU-s in their run processes{resumed} (load {load}). Both sides of every "
        "comparison are "
        "judged by BASE's nominal; copies of the unperturbed run count once.",
        "",
    ]
    ref = reference_rows(base)
    for name, folder in weak.items():
        cfg = WEAK[name]
        report = compare(base, folder)
        back = compare(folder, base)
        (cmp,) = report.comparisons
        what = ", ".join(f"`{k}: {v}`" for k, v in cfg.items())
        body += [f"### `msckf` → `msckf` with {what}", "",
                 f"`vio-gym compare`: **{report.verdict}**, exit code {report.exit_code}; the other way round: "
                 f"**{back.verdict}** (exit {back.exit_code}). Copies of the unperturbed run left out of the "
                 f"pooled test: {cmp.copies}.", ""]
        md = to_markdown(report).splitlines()
        body += [line for line in md if line.startswith("|") and "| point |" not in line][:len(cmp.groups) + 3]
        body += [f"- would decide {g.title}: {g.decide}" for g in cmp.groups if g.verdict == "inconclusive"]
        body.append("")
        with ResultStore(folder) as st:
            own = build_cards(st)
            against = build_cards(st, reference=ref)
        for label, cards_ in (("its own nominal", own), ("msckf's nominal (`--reference`)", against)):
            body.append(f"Card, judged by {label}:")
            body.append("")
            for c in cards_:
                body += [f"- {s.text}" for s in c.statements[1:]]
            body.append("")
    # one criterion: the report's thresholds table and the cards, on every folder and parameter
    from vio_gym.report.analysis import summary_rows

    agree, total = 0, 0
    for folder in (base, *weak.values()):
        with ResultStore(folder) as st:
            plan, rows = st.plan(), st.rows()
            cards_ = build_cards(st)
        oat = next(p for p in plan["scenario"]["protocols"] if p["kind"] == "oat")
        table = {(t.label, t.parameter): t for t in summary_rows(rows, oat["name"], "penalised_rmse",
                                                                 {p["name"]: p for p in oat["parameters"]})}
        for c in cards_:
            for p in c.parameters:
                t = table[(c.label, p.parameter)]
                total += 1
                agree += (t.lower, t.upper) == (p.below.failing, p.above.failing)
    body += [f"The report's failure-thresholds table and the cards agree on {agree} of {total} parameters "
             "(first failing level on each side; the three folders).", ""]
    itself = compare(base, base)
    body += [f"A folder against itself: **{itself.verdict}** (exit {itself.exit_code}).", "",
             "Card of `msckf` itself:", ""]
    with ResultStore(base) as st:
        for c in build_cards(st):
            body += [f"- {s.text}" for s in c.statements]
    body += [
        "",
        "| step (this process, CPU) | time [ms] | × reading both results tables |",
        "|---|---|---|",
        f"| read both results tables (`ResultStore.rows`) | {t_read * 1000:.0f} | 1 |",
        f"| `compare` (pairing, tests, bootstrap) | {t_cmp * 1000:.0f} | {t_cmp / t_read:.1f} |",
        f"| `build_cards` of one folder (records read for versions) | {t_card * 1000:.0f} | {t_card / t_read:.1f} |",
        "",
        f"Best of 3, load average {load}.",
    ]
    publish("gate", "\n".join(body), args, script=__file__, estimators=["msckf"])


if __name__ == "__main__":
    main()
