"""Global sensitivity of the MSCKF: ``scenarios/global_demo.yaml`` next to the demo's OAT ranking.

1. ``global_demo`` (Morris, r = 10, nine sensor parameters + the occlusion rate, 110 runs
   of 10 s of the synthetic tunnel on ``msckf``): μ*, σ with their CIs and σ/μ* per
   parameter, for the penalised RMSE and the probability of failure; run count, wall
   time, the runs' CPU time and the load.
2. The demo sweep's one-at-a-time protocol on ``msckf`` (``scenarios/demo.yaml`` with that
   estimator only: five parameters x five levels on 12 s, plus its baseline and grid):
   the OAT swing (max − min of the penalised RMSE over a parameter's levels) and its
   ranking, beside the Morris ranking; Spearman's ρ over the shared parameters.
3. With ``--sobol``: ``scenarios/global_sobol.yaml`` (N = 32, four parameters, 192 runs),
   its S1 and ST with CIs and its time (the claim "under an hour here").

CPU time of the runs is what the fork server that starts them reaped (``cutime + cstime``
of ``/proc/<pid>/stat``), against one unperturbed 10 s ``msckf`` run measured in this
process as the baseline (``time.process_time``). The machine is shared: wall times
measure the queue too, so the load average is recorded with them.

Run: ``python bench/bench_sensitivity.py [--out DIR] [--workers 2] [--sobol] [--dry-run]``;
``--quick`` shrinks everything to check the script (and writes no section).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from sections import ROOT, bench_arguments, publish


def forkserver_children_cpu() -> float:
    """CPU seconds (user + system) of the run processes the fork server has reaped."""
    from multiprocessing import forkserver

    pid = getattr(forkserver._forkserver, "_forkserver_pid", None)
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[13]) + int(fields[14])) / os.sysconf("SC_CLK_TCK")  # cutime, cstime


def warm(duration: float) -> float:
    """Render the tunnel's frames into the cache once; CPU seconds it took."""
    from vio_gym.data import open_sequence

    t0 = time.process_time()
    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()
    return time.process_time() - t0


def baseline_cpu(duration: float) -> float:
    """CPU seconds of one unperturbed ``msckf`` run of ``duration`` s, in this process."""
    from vio_gym.sweep import RunSpec, execute_run

    spec = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": duration}, estimator="msckf")
    t0 = time.process_time()
    rec = execute_run(spec)
    cpu = time.process_time() - t0
    assert rec.status == "ok", rec.reason
    return cpu


def timed(scenario, out: Path, workers: int) -> dict:
    from vio_gym.sweep import ResultStore, run_sweep

    load0 = os.getloadavg()[0]
    cpu0, t0 = forkserver_children_cpu(), time.perf_counter()
    s = run_sweep(scenario, out, workers=workers, progress=True)
    wall = time.perf_counter() - t0
    cpu = forkserver_children_cpu() - cpu0
    with ResultStore(out) as store:
        rows = store.rows()
    return {"summary": s, "wall": wall, "cpu": cpu, "load": (load0, os.getloadavg()[0]), "rows": rows}


def fmt(v: float, digits: int = 3) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}g}"


def minutes(s: float) -> str:
    return f"{s / 60:.1f} min"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="results folders here (default: a temporary folder)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sobol", action="store_true", help="also run scenarios/global_sobol.yaml")
    ap.add_argument("--quick", action="store_true", help="tiny sizes to check the script; writes no section")
    bench_arguments(ap)
    args = ap.parse_args()
    args.dry_run = args.dry_run or args.quick

    import tempfile

    import yaml

    from vio_gym.sensitivity.analysis import FAILURE, analyse
    from vio_gym.sensitivity.oat import compare, oat_effects
    from vio_gym.sweep import load_scenario, parse_scenario

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_sensitivity_"))
    out.mkdir(parents=True, exist_ok=True)
    scen_dir = ROOT / "scenarios"

    def scenario(name: str, edit):
        """A bundled scenario edited in memory (its level tables: the bundled ones)."""
        data = yaml.safe_load((scen_dir / f"{name}.yaml").read_text())
        edit(data)
        data["levels"] = "paper"
        return parse_scenario(data)

    def quick_global(d):
        d["name"] += "_quick"
        d["sequences"][0]["options"]["duration"] = 3.0
        proto = next(iter(d["protocols"].values()))
        if proto["kind"] == "morris":
            proto["trajectories"] = 2
        else:
            proto["N"] = 4

    def demo_msckf(d):
        d["name"] = "demo_msckf" + ("_quick" if args.quick else "")
        d["estimators"] = ["msckf"]
        if args.quick:
            d["sequences"][0]["options"]["duration"] = 3.0
            d["protocols"] = {"oat": d["protocols"]["oat"]}

    glob = scenario("global_demo", quick_global) if args.quick else load_scenario(scen_dir / "global_demo.yaml")
    duration = float(glob.sequences[0][1]["duration"])
    render = warm(duration)
    warm(3.0 if args.quick else 12.0)
    base = baseline_cpu(duration)
    print(f"baseline: one unperturbed {duration:g} s msckf run {base:.2f} CPU s (frames rendered in {render:.1f} s)",
          flush=True)

    g = timed(glob, out / glob.name, args.workers)
    demo = scenario("demo", demo_msckf)
    d = timed(demo, out / demo.name, args.workers)
    sob = None
    if args.sobol:
        sscen = scenario("global_sobol", quick_global) if args.quick else load_scenario(scen_dir / "global_sobol.yaml")
        warm(float(sscen.sequences[0][1]["duration"]))
        sob = timed(sscen, out / sscen.name, args.workers)

    from vio_gym.sweep.scenario import scenario_summary

    gsum = scenario_summary(glob)
    results = {r.response: r for r in analyse(gsum, g["rows"])}
    metric = gsum["metric"]
    morris = results[metric]
    oat = oat_effects(scenario_summary(demo), d["rows"], metric).get("msckf", {})
    tables = {f["name"]: f.get("table", "") for f in gsum["protocols"][0]["design"]["factors"]}
    cmp = compare(morris, oat, factor_tables=tables, source="demo")
    factors = {f["name"]: f for f in gsum["protocols"][0]["design"]["factors"]}

    from vio_gym.sensitivity.analysis import morris_class

    gs, ds = g["summary"], d["summary"]
    demo_duration = float(demo.sequences[0][1]["duration"])
    oat_proto = next(p for p in demo.protocols if p.kind == "oat")
    demo_what = (f"its {len(oat_proto.parameters)} parameters × "
                 f"{'/'.join(sorted({str(len(p.levels)) for p in oat_proto.parameters}))} levels"
                 + ("".join(f", {p.kind} `{p.name}`" for p in demo.protocols if p.kind != "oat"))
                 + (", baseline" if demo.baseline else ""))
    lines = [
        "## Global sensitivity: Morris screening of the MSCKF (`bench/bench_sensitivity.py`)",
        "",
        f"`scenarios/global_demo.yaml`: Morris, r = {glob.protocols[0].design.settings['trajectories']}, p = 4, "
        f"{len(factors)} parameters over the paper's extreme levels, {gs.planned} runs of {duration:g} s of the "
        f"synthetic tunnel on `msckf` ({gs.failed} failed, {gs.errors} errors), {args.workers} workers: "
        f"**{minutes(g['wall'])} wall** at load {g['load'][0]:.1f}→{g['load'][1]:.1f}; the runs' CPU "
        f"{g['cpu']:.0f} s = {g['cpu'] / max(gs.executed, 1):.2f} s a run = "
        f"{g['cpu'] / max(gs.executed, 1) / base:.2f}× one unperturbed run measured in the same process "
        f"({base:.2f} s).",
        "",
        f"Response: `{metric}` (m; failed runs with their drift-penalised RMSE), mean {fmt(morris.mean)} m over the "
        f"design. μ*, σ in m per parameter range; ± = 95 % CI half-widths (bootstrap). OAT: the demo sweep's "
        f"one-at-a-time protocol on `msckf` ({ds.planned} runs of {demo_duration:g} s: {demo_what}; "
        f"{minutes(d['wall'])} wall), swing = max − min of `{metric}` over the levels.",
        "",
        "| rank | parameter | range | μ* ± CI (m) | σ ± CI (m) | σ/μ* | reading | OAT swing (m) | OAT rank |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    top = max(morris.indices["mu_star"])
    for row in cmp.rows:
        i = morris.names.index(row.parameter)
        f = factors[row.parameter]
        ix = morris.indices
        ratio = morris.interaction()[i]
        lines.append(
            f"| {row.rank} | `{row.parameter}` | [{fmt(f['low'])}, {fmt(f['high'])}] {f['unit']} | "
            f"{fmt(ix['mu_star'][i])} ± {fmt(ix['mu_star_conf'][i], 2)} | {fmt(ix['sigma'][i])} ± "
            f"{fmt(ix['sigma_conf'][i], 2)} | {fmt(ratio, 2)} | {morris_class(ix['mu_star'][i], ratio, top)} | "
            f"{fmt(row.oat_swing)} | {row.oat_rank or '–'} |")
    interacting = [row.parameter for row in cmp.rows
                   if morris_class(morris.indices["mu_star"][morris.names.index(row.parameter)],
                                   morris.interaction()[morris.names.index(row.parameter)], top)
                   == "non-linear or interacting"]
    lines += [
        "",
        f"Spearman ρ of the Morris and OAT rankings over the {cmp.shared} shared parameters: "
        f"{fmt(cmp.spearman, 2)}. Non-negligible parameters with σ/μ* ≥ 1 (their effect depends on where the "
        f"others are — interaction or non-linearity): {', '.join(f'`{p}`' for p in interacting) or 'none'}.",
    ]
    fail = results.get(FAILURE)
    if fail is not None and fail.ok:
        order = fail.ranking()
        lines += [
            "",
            f"Probability of failure ({fail.failed} of {fail.runs} runs failed), μ* (failure probability per range) "
            "± CI, most important first: "
            + ", ".join(f"`{n}` {fmt(fail.indices['mu_star'][fail.names.index(n)], 2)} ± "
                        f"{fmt(fail.indices['mu_star_conf'][fail.names.index(n)], 2)}" for n in order[:5]) + ".",
        ]
    if sob is None:
        sscen = load_scenario(scen_dir / "global_sobol.yaml")
        n_sobol = len(sscen.expand())
        per_run = g["wall"] / max(gs.executed, 1)
        lines += [
            "",
            f"`scenarios/global_sobol.yaml` ({n_sobol} runs of "
            f"{float(sscen.sequences[0][1]['duration']):g} s on `msckf`) was not run here (`--sobol`); at this "
            f"run's {per_run:.1f} s wall a run with {args.workers} workers it would take about "
            f"{minutes(n_sobol * per_run)} (an extrapolation, not a measurement).",
        ]
    else:
        ss = sob["summary"]
        (sres,) = [r for r in analyse(scenario_summary(sscen), sob["rows"], responses=[metric])]
        lines += [
            "",
            f"`scenarios/global_sobol.yaml`: Sobol', N = {sscen.protocols[0].design.settings['N']}, "
            f"{len(sres.names)} parameters, {ss.planned} runs ({ss.failed} failed, {ss.errors} errors): "
            f"**{minutes(sob['wall'])} wall** at load {sob['load'][0]:.1f}→{sob['load'][1]:.1f}, runs' CPU "
            f"{sob['cpu']:.0f} s. Var({metric}) = {fmt(sres.variance)} m².",
            "",
            "| parameter | S1 ± CI | ST ± CI | ST − S1 |",
            "|---|---|---|---|",
        ]
        if sres.ok:
            for n in sres.ranking():
                i = sres.names.index(n)
                ix = sres.indices
                lines.append(f"| `{n}` | {fmt(ix['S1'][i], 2)} ± {fmt(ix['S1_conf'][i], 2)} | {fmt(ix['ST'][i], 2)} ± "
                             f"{fmt(ix['ST_conf'][i], 2)} | {fmt(ix['ST'][i] - ix['S1'][i], 2)} |")
        else:
            lines.append(f"| – | {sres.note} | | |")
    publish("sensitivity", "\n".join(lines), args, script=__file__, estimators=["msckf"])
    print(f"results folders: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
