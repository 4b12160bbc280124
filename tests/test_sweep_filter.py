"""The run filter: ``--only KEY=VALUE`` keeps the matching runs (and their baselines),
``--fraction F`` keeps about F of each protocol point's runs, deterministically and
stratified, a global design keeps its first blocks; the store records the subset."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.errors import VioGymError
from vio_gym.sweep.scenario import parse_scenario, scenario_summary
from vio_gym.sweep.subset import describe_subset, parse_only

ROOT = Path(__file__).resolve().parents[1]

SCENARIO = {
    "name": "filt",
    "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 3.0}}],
    "estimators": ["gt_replay", {"name": "dead_reckoning", "label": "dr"},
                   {"name": "gt_replay", "label": "gt2"}],
    "seeds": 3,
    "levels": "paper",
    "protocols": {
        "oat": {"kind": "oat", "parameters": {"b_a": {}, "f": {}}},
        "grid": {"kind": "grid", "seeds": [0], "axes": {"p": [10, 50, 90], "d": [0.1, 1.0]},
                 "perturbation": {"name": "Occlusion", "rate": "$p*0.01", "dynamics": "$d"}},
        "extra": {"kind": "list", "runs": [{"label": "clean", "perturbations": []},
                                           {"label": "blur", "perturbations": [{"name": "MotionBlur", "length": 5}]}]},
        "screen": {"kind": "morris", "trajectories": 10, "parameters": {"b_a": {}, "f": {}}},
    },
}


@pytest.fixture(scope="module")
def scenario():
    return parse_scenario(SCENARIO, check_estimators=False)


def _stratum(spec) -> str:
    from vio_gym.sweep.spec import thaw

    return json.dumps({k: thaw(v) for k, v in spec.tags.items() if k != "label"}, sort_keys=True)


def test_only_estimator_protocol_parameter_seed_sequence(scenario) -> None:
    full = scenario.expand()
    s = scenario.select({"estimator": ["dr"], "protocol": ["oat"]})
    specs = s.expand()
    assert {sp.label for sp in specs} == {"dr"}
    assert {sp.tags["protocol"] for sp in specs} == {"baseline", "oat"}  # the baseline stays
    assert {sp.run_id for sp in specs} == {sp.run_id for sp in full
                                           if sp.label == "dr" and sp.tags["protocol"] in ("baseline", "oat")}
    # an estimator by name keeps both of its labels; wildcards
    assert {sp.label for sp in scenario.select({"estimator": ["gt_replay"]}).expand()} == {"gt_replay", "gt2"}
    assert {sp.label for sp in scenario.select({"estimator": ["gt*"]}).expand()} == {"gt_replay", "gt2"}
    # parameter: oat parameters and list labels; other protocols are left out
    p = scenario.select({"parameter": ["f", "blur"]}).expand()
    assert {(sp.tags["protocol"], sp.tags.get("parameter")) for sp in p} == {
        ("baseline", None), ("oat", "f"), ("extra", "blur")}
    # seed: the grid (seed 0 only) goes with seed=1
    s1 = scenario.select({"seed": ["1"]}).expand()
    assert {sp.seed for sp in s1} == {1} and "grid" not in {sp.tags["protocol"] for sp in s1}
    s0 = scenario.select({"seed": ["0"], "protocol": ["grid"]}).expand()
    assert Counter(sp.tags["protocol"] for sp in s0) == {"baseline": 3, "grid": 3 * 6}
    assert scenario.select({"sequence": ["synthetic/*"]}).expand() == full
    only_base = scenario.select({"protocol": ["baseline"]}).expand()
    assert {sp.tags["protocol"] for sp in only_base} == {"baseline"} and len(only_base) == 3 * 3


def test_only_axis_keeps_grid_cells(scenario) -> None:
    """axis=NAME=VALUE: values of one axis are any of them, different axes all of them; the
    protocols without the axis are left out; a name or level that matches nothing is an
    error naming --only."""
    one = scenario.select({"axis": ["p=90", "d=0.1"]}).expand()
    cells = [sp for sp in one if sp.tags["protocol"] == "grid"]
    assert {sp.tags["protocol"] for sp in one} == {"baseline", "grid"}
    assert len(cells) == 3 and {(sp.tags["axes"]["p"], sp.tags["axes"]["d"]) for sp in cells} == {(90, 0.1)}
    row = scenario.select({"axis": ["p=10", "p=5*"], "estimator": ["dr"]}).expand()
    assert sorted((sp.tags["axes"]["p"], sp.tags["axes"]["d"]) for sp in row if sp.tags["protocol"] == "grid") == [
        (10, 0.1), (10, 1.0), (50, 0.1), (50, 1.0)]
    for bad, text in ((["q=1"], "matches no axis"), (["p=33"], "matches no level of axis p"),
                      (["p"], "axis=NAME=VALUE")):
        with pytest.raises(VioGymError) as e:
            scenario.select({"axis": bad})
        assert text in str(e.value) and e.value.field == "--only"


def _levels_of(spec) -> set[str]:
    """What a subset must keep of a run's point: its oat parameter and level, its list
    label, or each of its grid axis values."""
    from vio_gym.sweep.spec import thaw

    axes = spec.tags.get("axes")
    if axes:
        return {json.dumps([a, thaw(v)]) for a, v in axes.items()}
    return {_stratum(spec)}


def test_the_fraction_is_deterministic_stratified_balanced_and_a_subset(scenario) -> None:
    full = scenario.expand()
    full_ids = {sp.run_id for sp in full}
    a = scenario.select(fraction=0.2)
    specs = a.expand()
    assert [sp.run_id for sp in specs] == [sp.run_id for sp in scenario.select(fraction=0.2).expand()]
    assert {sp.run_id for sp in specs} <= full_ids
    by_proto = Counter(sp.tags["protocol"] for sp in specs)
    # oat: 22 levels x 9 runs = 198 -> round(39.6) = 40 (>= the 22 levels); grid: 6 cells x 3
    # runs (its one seed) = 18 -> 4 (>= 3 rates); list: 2 x 9 = 18 -> 4; the 9 baselines
    assert by_proto == {"baseline": 9, "oat": 40, "grid": 4, "extra": 4, "screen": by_proto["screen"]}
    # every oat parameter and level, list label and grid axis level keeps a run
    for proto in ("oat", "grid", "extra"):
        want = set().union(*(_levels_of(sp) for sp in full if sp.tags["protocol"] == proto))
        got = set().union(*(_levels_of(sp) for sp in specs if sp.tags["protocol"] == proto))
        assert got == want, proto
    # not every grid cell: 4 of 6
    assert len({_stratum(sp) for sp in specs if sp.tags["protocol"] == "grid"}) == 4
    # the estimators and seeds share the work evenly
    kept = [sp for sp in specs if sp.tags["protocol"] in ("oat", "grid", "extra")]
    per_label = Counter(sp.label for sp in kept)
    assert max(per_label.values()) - min(per_label.values()) <= 1
    per_seed = Counter(sp.seed for sp in kept if sp.tags["protocol"] == "oat")
    assert max(per_seed.values()) - min(per_seed.values()) <= 1
    # a smaller fraction keeps only the cover: every level once
    tiny = Counter(sp.tags["protocol"] for sp in scenario.select(fraction=0.01).expand())
    assert (tiny["oat"], tiny["grid"], tiny["extra"]) == (22, 3, 2)


def test_a_global_design_keeps_its_first_trajectories(scenario) -> None:
    s = scenario.select({"protocol": ["screen"]}, fraction=0.3)
    design = s.protocols[0].design
    full_design = scenario.protocols[3].design
    assert design.settings["trajectories"] == 3 and design.blocks == 3
    assert design.X == full_design.X[: 3 * full_design.block]
    ids = {sp.run_id for sp in s.expand()}
    runs = s.design_runs()["screen"]
    assert len(runs) == 3 * 3 and all(len(r["run_ids"]) == len(design.X) and set(r["run_ids"]) <= ids
                                      for r in runs)
    full_runs = {(r["label"], r["seed"]): r["run_ids"] for r in scenario.design_runs()["screen"]}
    assert all(r["run_ids"] == full_runs[(r["label"], r["seed"])][: len(design.X)] for r in runs)
    summary = scenario_summary(s)
    assert summary["protocols"][0]["design"]["settings"]["trajectories"] == 3
    # sobol: a power of two of base samples
    sob = parse_scenario({**SCENARIO, "protocols": {"v": {"kind": "sobol", "N": 16, "parameters": {
        "b_a": {}, "f": {}}}}}, check_estimators=False).select(fraction=0.3)
    assert sob.protocols[0].design.settings["N"] == 8 and sob.protocols[0].design.blocks == 8


def test_the_summary_records_the_subset_and_a_full_scenario_has_none(scenario) -> None:
    assert "subset" not in scenario_summary(scenario)
    s = scenario.select({"estimator": ["dr"], "protocol": ["oat", "grid"]}, fraction=0.5)
    assert scenario_summary(s)["subset"] == {"only": {"estimator": ["dr"], "protocol": ["oat", "grid"]},
                                             "fraction": 0.5}
    assert describe_subset(s.subset) == "estimator=dr protocol=oat protocol=grid, fraction 0.5"
    assert scenario.select() is scenario and scenario.select(fraction=1.0) is scenario


@pytest.mark.parametrize("only, fraction, field, text", [
    ({"estimator": ["nope"]}, None, "--only", "estimator=nope matches no estimator"),
    ({"protocol": ["nope"]}, None, "--only", "protocol=nope matches no protocol"),
    ({"parameter": ["zz"]}, None, "--only", "parameter=zz matches no parameter"),
    ({"seed": ["7"]}, None, "--only", "seed=7 is no seed"),
    ({"seed": ["x"]}, None, "--only", "takes an integer"),
    ({"level": ["1"]}, None, "--only", "unknown key 'level'"),
    (None, 0.0, "--fraction", "must be in (0, 1]"),
    (None, 1.5, "--fraction", "must be in (0, 1]"),
    (None, float("nan"), "--fraction", "must be a number"),
])
def test_a_bad_filter_is_one_line_naming_the_option(scenario, only, fraction, field, text) -> None:
    with pytest.raises(VioGymError) as info:
        scenario.select(only, fraction)
    assert info.value.field == field and text in info.value.message and "\n" not in str(info.value)


def test_a_filter_that_keeps_no_run_is_an_error() -> None:
    s = parse_scenario({**SCENARIO, "baseline": False}, check_estimators=False)
    with pytest.raises(VioGymError, match="protocol=baseline keeps no run"):
        s.select({"protocol": ["baseline"]})


def test_describe_subset_reads_what_it_can_of_a_malformed_record() -> None:
    assert describe_subset("x") == "" and describe_subset({"only": 3, "fraction": "a"}) == ""
    assert describe_subset({"only": {"seed": 1}, "fraction": True}) == "seed=1"


def test_parse_only() -> None:
    assert parse_only(["estimator=msckf", "protocol=oat", "estimator=openvins", "estimator=msckf"]) == {
        "estimator": ("msckf", "openvins"), "protocol": ("oat",)}
    for bad in ("estimator", "estimator=", "=x", "colour=red"):
        with pytest.raises(VioGymError):
            parse_only([bad])


def test_the_paper_scenario_subset_counts() -> None:
    """The paper's runs: one estimator's OAT is its 297 runs and 3 baselines; a 10 %
    fraction keeps every one of the 99 OAT levels and every rate and dynamics level of
    each grid, in about a tenth of the runs."""
    from vio_gym.sweep.scenario import load_scenario

    path = ROOT / "scenarios" / "paper.yaml"
    s = load_scenario(path, check_estimators=False)
    full = s.expand()
    one = s.select({"estimator": ["msckf"], "protocol": ["oat"]}).expand()
    oat = next(p for p in s.protocols if p.name == "oat")
    n_levels = sum(len(q.levels) for q in oat.parameters)
    assert len(one) == len(s.seeds_of(None)) + len(s.seeds_of(oat)) * n_levels
    tenth = s.select(fraction=0.1).expand()
    for proto in {sp.tags["protocol"] for sp in full} - {"baseline"}:
        want = set().union(*(_levels_of(sp) for sp in full if sp.tags["protocol"] == proto))
        assert set().union(*(_levels_of(sp) for sp in tenth if sp.tags["protocol"] == proto)) == want, proto
    assert len(tenth) <= 0.11 * len(full)


def test_cli_dry_run_shows_the_subset_count(tmp_path: Path, capsys) -> None:
    import yaml

    p = tmp_path / "filt.yaml"
    p.write_text(yaml.safe_dump({**SCENARIO, "estimators": ["gt_replay", {"name": "dead_reckoning",
                                                                          "label": "dr"}]}))
    assert main(["sweep", str(p), "--dry-run", "--only", "estimator=dr", "--only", "protocol=oat"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    n_full = len(parse_scenario(yaml.safe_load(p.read_text()), check_estimators=False).expand())
    # 3 baselines + (11 + 11 levels) x 3 seeds
    assert last.startswith(f"{3 + 22 * 3} runs of {n_full} (subset: estimator=dr protocol=oat)")
    assert main(["sweep", str(p), "--dry-run", "--fraction", "2"]) == 2
    err = capsys.readouterr().err
    assert "--fraction" in err and len(err.strip().splitlines()) == 1
    assert main(["sweep", str(p), "--dry-run", "--only", "estimator=nope"]) == 2
    err = capsys.readouterr().err
    assert "--only" in err and "estimator=nope" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_a_subset_sweep_is_recorded_in_the_store(tmp_path: Path) -> None:
    import yaml

    from vio_gym.sweep import ResultStore

    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump({
        "name": "tiny", "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 1.0}}],
        "estimators": ["gt_replay", {"name": "gt_replay", "label": "gt2"}], "seeds": 2,
        "protocols": {"oat": {"kind": "oat", "parameters": {"f": {
            "perturbation": {"name": "FocalLengthError", "scale": "$level"}, "levels": [0.98, 1.02]}}}}}))
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--workers", "1", "--quiet",
                 "--only", "estimator=gt2", "--fraction", "0.5"]) == 0
    store = ResultStore(out)
    plan = store.plan()
    assert plan["scenario"]["subset"] == {"only": {"estimator": ["gt2"]}, "fraction": 0.5}
    # 2 baselines + 2 levels x round(0.5 x 2 seeds)
    assert len(plan["runs"]) == 2 + 2 and all(r["spec"]["tags"]["label"] == "gt2" for r in plan["runs"])
    assert set(store.statuses()) == {r["run_id"] for r in plan["runs"]}
    # the report says so
    assert main(["report", str(out)]) == 0
    page = (out / "report" / "index.html").read_text(encoding="utf-8")
    assert "<b>Subset</b> of the scenario: estimator=gt2, fraction 0.5." in page


def test_merge_plans_keeps_a_whole_plan_and_replaces_another_scenarios(scenario) -> None:
    from vio_gym.sweep.subset import merge_plans

    def plan_of(s):
        return {"scenario": scenario_summary(s), "runs": [{"run_id": r.run_id, "spec": {}} for r in s.expand()]}

    whole = plan_of(scenario)
    part = plan_of(scenario.select({"estimator": ["dr"], "protocol": ["oat"]}))
    # a subset into a folder planned whole: the whole plan stays
    assert merge_plans(whole, part["scenario"], part["runs"]) == whole
    # the whole scenario after a subset: the whole plan
    assert merge_plans(part, whole["scenario"], whole["runs"]) == whole
    # another scenario's plan (another source) is replaced
    other = parse_scenario({**SCENARIO, "seeds": 2}, check_estimators=False)
    again = plan_of(other.select({"estimator": ["dr"], "protocol": ["oat"]}))
    assert merge_plans(part, again["scenario"], again["runs"]) == again
    # a stranger's plan.json of the wrong shape is replaced, never read further
    assert merge_plans({"scenario": {"subset": 3}, "runs": "x"}, part["scenario"], part["runs"]) == part


@pytest.mark.slow
def test_subsets_run_one_after_another_into_one_folder_add_up(tmp_path: Path) -> None:
    """Two subsets of one scenario in one folder: the plan holds both (the report, cards
    and `vio-gym paper` read the plan), the summary unites their protocols and parameters
    and says which filters made it; the whole scenario after them is the whole plan; an
    edited scenario replaces the plan, as before."""
    import yaml

    from vio_gym.sweep import ResultStore

    p = tmp_path / "tiny.yaml"
    data = {
        "name": "tiny", "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 1.0}}],
        "estimators": ["gt_replay", {"name": "gt_replay", "label": "gt2"}], "seeds": 2,
        "protocols": {"oat": {"kind": "oat", "parameters": {
            "f": {"perturbation": {"name": "FocalLengthError", "scale": "$level"}, "levels": [0.98, 1.02]},
            "c": {"perturbation": {"name": "PrincipalPointError", "offset": "$level"}, "levels": [-5, 5]}}},
            "grid": {"kind": "grid", "seeds": [0], "axes": {"p": [10, 50]},
                     "perturbation": {"name": "Occlusion", "rate": "$p*0.01", "dynamics": 1.0}}}}
    p.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    sweep = ["sweep", str(p), "--out", str(out), "--workers", "1", "--quiet"]
    assert main([*sweep, "--only", "estimator=gt2", "--only", "parameter=f", "--only", "seed=0"]) == 0
    first = {r["run_id"] for r in ResultStore(out).plan()["runs"]}
    assert len(first) == 1 + 2  # gt2's seed-0 baseline, f at two levels
    assert main([*sweep, "--only", "estimator=gt_replay", "--only", "protocol=grid"]) == 0
    store = ResultStore(out)
    plan = store.plan()
    ids = [r["run_id"] for r in plan["runs"]]
    # gt_replay (by name: both labels): 2 x 2 baselines + 2 x 2 grid cells, one baseline shared
    assert len(ids) == len(set(ids)) == 3 + 8 - 1
    assert first <= set(ids) and set(store.statuses()) == set(ids)
    assert {r["run_id"] for r in store.rows()} == set(ids)
    summary = plan["scenario"]
    assert [q["name"] for q in summary["protocols"]] == ["oat", "grid"]
    assert [q["name"] for q in summary["protocols"][0]["parameters"]] == ["f"]
    assert summary["seeds"] == [0, 1]
    assert [dict(a) for a in [dict([x]) for x in summary["protocols"][1]["axes"]]] == [{"p": [10, 50]}]
    assert summary["subset"] == {"union": [
        {"only": {"estimator": ["gt2"], "parameter": ["f"], "seed": ["0"]}},
        {"only": {"estimator": ["gt_replay"], "protocol": ["grid"]}}]}
    assert describe_subset(summary["subset"]) == ("estimator=gt2 parameter=f seed=0 + "
                                                  "estimator=gt_replay protocol=grid")
    assert main(["report", str(out)]) == 0
    page = (out / "report" / "index.html").read_text(encoding="utf-8")
    assert ("<b>Subset</b> of the scenario: estimator=gt2 parameter=f seed=0 + "
            "estimator=gt_replay protocol=grid.") in page
    # the same subset again changes nothing
    assert main([*sweep, "--only", "estimator=gt_replay", "--only", "protocol=grid"]) == 0
    assert ResultStore(out).plan() == plan
    # a dry run writes no plan; a third subset is added
    assert main([*sweep, "--dry-run", "--only", "seed=1"]) == 0
    assert ResultStore(out).plan() == plan
    assert main([*sweep, "--only", "estimator=gt2", "--only", "protocol=baseline"]) == 0
    assert ResultStore(out).plan()["scenario"]["subset"]["union"][-1] == {
        "only": {"estimator": ["gt2"], "protocol": ["baseline"]}}
    # an edited scenario (another source) is its own plan
    data["seeds"] = 1
    p.write_text(yaml.safe_dump(data))
    assert main([*sweep, "--only", "estimator=gt2", "--only", "protocol=baseline"]) == 0
    assert [r["spec"]["tags"]["label"] for r in ResultStore(out).plan()["runs"]] == ["gt2"]


@pytest.mark.slow
def test_a_fraction_of_a_morris_design_is_analysed_as_the_smaller_design(tmp_path: Path) -> None:
    """An analytic estimator (known response) swept on half of an 8-trajectory design:
    the analysis sees a 4-trajectory Morris design, every unit used."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from sensitivity_helpers import PARAMETERS, analytic_scenario

    from vio_gym.sensitivity.analysis import analyse
    from vio_gym.sweep import ResultStore, load_scenario, run_sweep

    p = tmp_path / "half.yaml"
    p.write_text(analytic_scenario("half", {"m": {"kind": "morris", "trajectories": 8, "parameters": PARAMETERS}}))
    s = load_scenario(p, allow_import=True).select(fraction=0.5)
    summary = run_sweep(s, tmp_path / "half", workers=2, progress=False)
    assert summary.planned == len(s.expand()) <= 4 * 4 and summary.errors == 0
    store = ResultStore(tmp_path / "half")
    plan = store.plan()["scenario"]
    assert plan["subset"] == {"fraction": 0.5}
    (res,) = analyse(plan, store.rows())
    assert res.method == "morris" and res.used == res.planned == 4 and res.note == ""
    assert list(res.names) == ["f", "sigma_a", "sigma_g"]
    assert all(v == v for v in res.indices["mu_star"])  # no NaN


def test_merged_grid_levels_and_seeds_are_in_ascending_order() -> None:
    """A figure draws a grid's axes in the summary's order: subsets run high level first
    still give ascending axes."""
    from vio_gym.sweep.subset import merge_plans

    def plan(d, seeds, sub):
        summary = {"name": "g", "path": None, "metric": "m", "failure_factor": 2.0, "timeout": 1.0, "source": {},
                   "seeds": seeds, "subset": sub,
                   "protocols": [{"name": "grid", "kind": "grid", "parameters": [], "axes": [["d", d]]}]}
        return {"scenario": summary, "runs": [{"run_id": f"r{d[0]}", "spec": {}}]}

    a, b = plan([20], [2], {"only": {"axis": ["d=20"]}}), plan([0.05, 5], [0], {"only": {"axis": ["d=0.05"]}})
    merged = merge_plans(a, b["scenario"], b["runs"])
    assert merged["scenario"]["protocols"][0]["axes"] == [["d", [0.05, 5, 20]]]
    assert merged["scenario"]["seeds"] == [0, 2]
