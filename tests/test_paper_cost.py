"""What a run of the paper's protocol costs: each run records its CPU time
(``run_cpu_time``: this process plus the estimator's child processes), and
``vio-gym paper`` sums runs done / runs of the full protocol, wall and CPU time per
system and protocol, and extrapolates to the full protocol, labelled so."""

from __future__ import annotations

import pytest
import yaml
from vio_gym_adapters.baselines import GroundTruthReplay

from vio_gym.sweep.execute import execute_run
from vio_gym.sweep.spec import RunSpec

CHILD_CPU = 250.0  # s: what the "child process" of ChildReporting says it used


class ChildReporting(GroundTruthReplay):
    """Ground-truth replay whose (pretend) worker process reports CHILD_CPU seconds."""

    child_cpu_seconds = CHILD_CPU


class ChildBurning(GroundTruthReplay):
    """Ground-truth replay that starts a child process burning BURN s of CPU at reset and
    reaps it (as a native worker is closed and reaped by the episode)."""

    def reset(self, *args, **kwargs):
        import subprocess
        import sys

        subprocess.run([sys.executable, "-c", "import time\nt = time.process_time()\n"
                        f"while time.process_time() - t < {BURN}: pass"], check=True)
        return super().reset(*args, **kwargs)


BURN = 3.0  # s of CPU the child of ChildBurning uses


@pytest.mark.slow  # three 2 s tunnel runs: ~90 s under the background sweep's load
def test_a_run_records_its_cpu_time_with_its_childrens():
    spec = RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 2.0}, estimator="gt_replay")
    plain = execute_run(spec)
    assert plain.status == "ok", plain.reason
    cpu = plain.metrics["run_cpu_time"]
    # the whole run (rendering, wrappers, scoring) costs more CPU than the estimator's steps
    assert cpu > plain.metrics["cost_total"] >= 0.0
    child = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 2.0},
                                estimator="tests.test_paper_cost:ChildReporting"))
    assert child.status == "ok", child.reason
    assert CHILD_CPU < child.metrics["run_cpu_time"] < CHILD_CPU + 10 * max(cpu, 1.0)
    burning = execute_run(RunSpec(sequence="synthetic/tunnel", sequence_options={"duration": 2.0},
                                  estimator="tests.test_paper_cost:ChildBurning"))
    assert burning.status == "ok", burning.reason
    # the reaped child's CPU, as the OS counts it, beyond what the same run costs without it
    # (the ChildReporting run's own part; the first run paid for rendering the frames)
    assert burning.metrics["run_cpu_time"] >= (child.metrics["run_cpu_time"] - CHILD_CPU) + 0.8 * BURN


def test_a_run_cpu_below_its_steps_gives_way_to_the_steps_a_lower_bound():
    from vio_gym.paper.cost import run_cpu

    assert run_cpu({"run_cpu_time": 20.0, "cost_total": 14.0}) == (20.0, True)
    # recorded before run_cpu_time counted the reaped native worker: 1.4 s against 14 s of steps
    assert run_cpu({"run_cpu_time": 1.4, "cost_total": 14.0}) == (14.0, False)
    assert run_cpu({"cost_total": 3.0}) == (3.0, False) and run_cpu({}) == (0.0, False)


# -- a subset store whose costs are known --------------------------------------------------

SCENARIO = {
    "name": "paper",
    "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0}}],
    "estimators": [{"name": "gt_replay", "label": "fast"}, {"name": "gt_replay", "label": "slow"}],
    "seeds": [0, 1], "levels": "paper",
    "protocols": {
        "oat": {"kind": "oat", "parameters": {"b_a": {"levels": [-1.0, 0.0, 1.0]},
                                              "f": {"levels": [0.95, 1.0, 1.05]}}},
        "occlusion": {"kind": "grid", "table": "occlusion", "axes": {"rate": [10, 30], "dynamics": [5, 20]},
                      "seeds": [0]},
    },
}
# per label: 2 baseline + 2 parameters x 3 levels x 2 seeds + 2 x 2 cells x 1 seed = 18 runs
WALL, CPU, STEPS = 10.0, 8.0, 3.0  # s per run: wall, whole-run CPU, estimator steps
SKIPPED_LEVEL = 1.0  # f at this level (2 runs) and b_a at it for seed 1 (1 run) are never written


def _subset():
    from vio_gym.sweep.scenario import parse_scenario

    return parse_scenario(SCENARIO, check_estimators=False).select({"estimator": ["fast"], "protocol": ["oat"]})


def _record(spec, *, old: bool = False):
    from vio_gym.sweep.spec import RunRecord

    metrics = {"penalised_rmse": 0.1, "ate_rmse": 0.1, "coverage": 1.0, "cost_total": STEPS}
    if not old:
        metrics["run_cpu_time"] = CPU
    return RunRecord(spec, "ok", metrics=metrics, started=100.0, finished=100.0 + WALL)


@pytest.fixture(scope="module")
def subset_store(tmp_path_factory):
    from vio_gym.sweep import ResultStore
    from vio_gym.sweep.scenario import scenario_summary

    sc = _subset()
    specs = sc.expand()
    assert len(specs) == 14  # fast: 2 baseline + 12 oat
    path = tmp_path_factory.mktemp("paper_cost") / "results"
    written = 0
    with ResultStore(path, create=True) as st:
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            t = spec.tags
            if t["protocol"] == "oat" and t["level"] == SKIPPED_LEVEL and (t["parameter"] == "f" or spec.seed == 1):
                continue
            # the b_a runs of seed 0 were recorded before run_cpu_time existed
            st.write(_record(spec, old=t.get("parameter") == "b_a" and spec.seed == 0))
            written += 1
    assert written == 11
    return path


def _load(path):
    from vio_gym.paper.cost import full_protocol
    from vio_gym.report.table import results_table
    from vio_gym.sweep import ResultStore

    with ResultStore(path) as st:
        _, rows = results_table(st)
        plan = st.plan()
        return rows, plan, full_protocol(plan, st.root)


def test_the_full_protocol_of_a_subset_folder_is_its_scenario_before_the_cut(subset_store):
    rows, plan, full = _load(subset_store)
    assert len(plan["runs"]) == 14 and len(full.runs) == 36 and not full.note
    assert full.count("fast") == full.count("slow") == 18
    assert full.count("fast", "oat") == 12 and full.count("slow", "occlusion") == 4
    assert full.subset == {"only": {"estimator": ["fast"], "protocol": ["oat"]}}


def test_the_cost_table_sums_what_was_run_and_extrapolates_what_was_not(subset_store):
    from vio_gym.paper.cost import (
        EXTRAPOLATED,
        MEASURED,
        NOT_MEASURED,
        costs,
        format_costs,
        with_planned,
    )

    rows, plan, full = _load(subset_store)
    got = {(c.system, c.protocol): c for c in with_planned(costs(rows, full), plan)}
    base, oat, occ, total = (got[("fast", p)] for p in ("baseline", "oat", "occlusion", "all"))
    assert (base.runs_done, base.runs_full, base.basis) == (2, 2, MEASURED)
    assert base.wall_s == pytest.approx(2 * WALL) and base.cpu_s == pytest.approx(2 * CPU)
    assert base.full_cpu_s == pytest.approx(2 * CPU)
    assert (oat.runs_done, oat.runs_full, oat.runs_planned) == (9, 12, 12)
    assert oat.basis == f"{EXTRAPOLATED} from 9/12 runs"
    # 3 of the 9 (b_a, seed 0) count their estimator steps alone
    assert oat.cpu_recorded == 6 and oat.cpu_s == pytest.approx(6 * CPU + 3 * STEPS)
    assert oat.full_wall_s == pytest.approx(12 * WALL)
    assert oat.full_cpu_s == pytest.approx((6 * CPU + 3 * STEPS) / 9 * 12)
    assert (occ.runs_done, occ.runs_full, occ.basis, occ.full_cpu_s) == (0, 4, NOT_MEASURED, None)
    assert (total.runs_done, total.runs_full, total.runs_planned) == (11, 18, 14)
    assert total.basis == f"{EXTRAPOLATED} (without occlusion: not measured)"
    assert total.full_wall_s == pytest.approx(2 * WALL + 12 * WALL)
    slow = got[("slow", "all")]
    assert (slow.runs_done, slow.runs_full, slow.basis, slow.runs_planned) == (0, 18, NOT_MEASURED, 0)
    text = format_costs(list(got.values()))
    assert "a lower bound" in text  # the runs without run_cpu_time are flagged
    assert [ln.split()[:3] for ln in text.splitlines() if ln.startswith("slow")] == [["slow", "all", "0/18"]]
    row = oat.row()
    assert row["full_wall_h"] == pytest.approx(12 * WALL / 3600, abs=1e-4) and row["basis"].startswith(EXTRAPOLATED)


def test_the_subset_is_stated_and_each_verdict_says_which_runs_it_used(subset_store):
    from vio_gym.paper.claims import NOT_MEASURABLE, REPRODUCED, evaluate, parse_claims
    from vio_gym.paper.cost import subset_statement

    rows, plan, full = _load(subset_store)
    lines = subset_statement(rows, full)
    assert lines[0] == ("SUBSET: this folder was swept with the filter estimator=fast protocol=oat (plan.json); "
                        "it holds 11 of the 36 runs of the full protocol")
    assert lines[1].endswith("fast 11/18, slow 0/18")
    base = {"section": "V", "quote": "q", "quantity": "x", "paper": "y"}
    claims = parse_claims({"claims": [
        dict(base, id="stable-ba", systems=["fast"], rule={"kind": "stable", "protocol": "oat", "parameters": ["b_a"]}),
        dict(base, id="stable-both", systems=["fast", "slow"],
             rule={"kind": "stable", "protocol": "oat", "parameters": ["b_a", "f"]}),
        dict(base, id="grid", systems=["fast"], rule={"kind": "cell", "protocol": "occlusion", "at": {"rate": 30},
                                                      "statistic": "max", "low": 0.0, "high": 1.0}),
        dict(base, id="none", systems=["fast"], rule={"kind": "none", "reason": "no run decides it"}),
    ]})
    got = {r.claim.id: r for r in evaluate(claims, rows, plan, full=full)}
    assert got["stable-ba"].verdict == REPRODUCED and got["stable-ba"].partial
    assert got["stable-ba"].basis == "fast b_a: 5/6 runs"
    assert got["stable-both"].basis == "fast b_a: 5/6, f: 4/6 runs; slow b_a: 0/6, f: 0/6 runs"
    assert "outside its subset (estimator=fast protocol=oat)" in got["stable-both"].why
    assert got["grid"].verdict == NOT_MEASURABLE and got["grid"].basis == "fast occlusion at rate=30: 0/2 runs"
    assert (got["none"].basis, got["none"].partial) == ("", False)


def test_a_whole_folder_says_so_and_no_verdict_rests_on_a_subset(tmp_path):
    from vio_gym.paper.claims import evaluate, parse_claims
    from vio_gym.paper.cost import MEASURED, costs, subset_statement
    from vio_gym.sweep import ResultStore
    from vio_gym.sweep.scenario import parse_scenario, scenario_summary

    sc = parse_scenario(dict(SCENARIO, estimators=[{"name": "gt_replay", "label": "fast"}]), check_estimators=False)
    specs = sc.expand()
    with ResultStore(tmp_path / "r", create=True) as st:
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            st.write(_record(spec))
    rows, plan, full = _load(tmp_path / "r")
    assert subset_statement(rows, full)[0] == "the folder holds the full protocol: 18/18 runs"
    total = next(c for c in costs(rows, full) if c.protocol == "all")
    assert total.basis == MEASURED and total.cpu_s == pytest.approx(18 * CPU) == total.full_cpu_s
    claim = {"id": "c", "section": "V", "quote": "q", "quantity": "x", "paper": "y", "systems": ["fast"],
             "rule": {"kind": "onset", "protocol": "occlusion", "axis": "rate", "after": 30}}
    (r,) = evaluate(parse_claims({"claims": [claim]}), rows, plan)  # full: from the plan
    assert r.basis == "fast occlusion: 4/4 runs" and not r.partial


def test_a_scenario_that_cannot_be_expanded_again_falls_back_to_the_plan_and_says_why():
    from vio_gym.paper.cost import full_protocol

    plan = {"scenario": {"subset": {"fraction": 0.5}, "path": None,
                         "source": dict(SCENARIO, levels="nowhere/levels.yaml")},
            "runs": [{"run_id": "x", "spec": {"estimator": "gt_replay", "seed": 0,
                                              "tags": {"label": "fast", "protocol": "baseline"}}}]}
    full = full_protocol(plan)
    assert len(full.runs) == 1 and full.count("fast", "baseline") == 1
    assert full.note.startswith("cannot expand the scenario before its cut") and "counts are of the folder's plan" \
        in full.note


@pytest.mark.slow  # two 3x3 figures: ~15 s at load 4
def test_vio_gym_paper_states_the_subset_first_and_writes_cost_csv(subset_store, tmp_path, capsys):
    import csv

    from vio_gym.cli import main

    claims = tmp_path / "claims.yaml"
    claims.write_text(yaml.safe_dump({"claims": [
        {"id": "stable-ba", "section": "V", "quote": "q", "quantity": "x", "paper": "y", "systems": ["fast"],
         "rule": {"kind": "stable", "protocol": "oat", "parameters": ["b_a"]}}]}))
    to = tmp_path / "page"
    assert main(["paper", str(subset_store), "--claims", str(claims), "--to", str(to)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("SUBSET: this folder was swept with the filter estimator=fast protocol=oat")
    assert "stable-ba: on a subset: fast b_a: 5/6 runs" in out
    assert out.index("stable-ba") < out.index("full CPU h")  # claims, then the cost
    assert "extrapolated from 9/12 runs" in out
    with open(to / "cost.csv", newline="") as fh:
        rows = {(r["system"], r["protocol"]): r for r in csv.DictReader(fh)}
    assert rows[("fast", "oat")]["runs_done"] == "9" and rows[("fast", "oat")]["runs_full"] == "12"
    assert rows[("slow", "all")]["basis"] == "not measured"
    page = (to / "index.html").read_text()
    assert "SUBSET: this folder" in page and "What the protocol costs" in page and "subset: fast b_a: 5/6" in page
    claims_csv = (to / "claims.csv").read_text()
    assert "basis" in claims_csv.splitlines()[0] and "subset: fast b_a: 5/6 runs" in claims_csv
    assert {"sensitivity_all.png", "sensitivity_fast.png", "cost.csv"} <= {p.name for p in to.iterdir()}


def test_subsets_swept_one_after_another_add_up_in_the_statement_and_the_cost(tmp_path):
    from vio_gym.paper.cost import costs, subset_statement
    from vio_gym.sweep import ResultStore
    from vio_gym.sweep.scenario import parse_scenario, scenario_summary

    whole = parse_scenario(SCENARIO, check_estimators=False)
    with ResultStore(tmp_path / "r", create=True) as st:
        for only in ({"estimator": ["fast"], "protocol": ["oat"]}, {"estimator": ["slow"], "protocol": ["occlusion"]}):
            sc = whole.select(only)
            specs = sc.expand()
            st.begin(sc.name, None, scenario_summary(sc), specs)
            for spec in specs:
                st.write(_record(spec))
    rows, plan, full = _load(tmp_path / "r")
    assert len(full.runs) == 36
    lines = subset_statement(rows, full)
    assert lines[0].startswith("SUBSET: this folder was swept with the filter estimator=fast protocol=oat + "
                               "estimator=slow protocol=occlusion (plan.json); it holds 20 of the 36 runs")
    assert lines[1].endswith("fast 14/18, slow 6/18")  # slow: its 2 unperturbed runs and the 4 cells
    got = {(c.system, c.protocol): c for c in costs(rows, full)}
    assert got[("slow", "occlusion")].basis == "measured" and got[("slow", "oat")].basis == "not measured"
    assert got[("fast", "oat")].cpu_s == pytest.approx(12 * CPU)
    from vio_gym.paper.claims import NOT_MEASURABLE, evaluate, parse_claims

    claim = {"id": "c", "section": "V", "quote": "q", "quantity": "x", "paper": "y", "systems": ["slow"],
             "rule": {"kind": "stable", "protocol": "oat", "parameters": ["b_a"]}}
    (res,) = evaluate(parse_claims({"claims": [claim]}), rows, plan, full=full)
    assert res.verdict == NOT_MEASURABLE  # the union of filters is named once, on the page's first line
    assert res.why == ("slow: not in this folder: protocol 'oat' of slow is outside the 2 subsets it was swept "
                       "with (plan.json; the page's first line lists them)")


def test_the_reports_paper_section_states_the_subset_the_basis_and_the_cost(subset_store):
    from vio_gym.paper.page import report_section
    from vio_gym.sweep import ResultStore

    rows, plan, _ = _load(subset_store)
    with ResultStore(subset_store) as st:
        page = "\n".join(report_section(st, rows, plan))
    assert "SUBSET: this folder was swept with the filter estimator=fast protocol=oat" in page
    assert page.index("SUBSET") < page.index("The paper's claims beside our measurement") < page.index(
        "What the protocol costs")
    assert "runs used / of the full protocol" in page and "extrapolated" in page
