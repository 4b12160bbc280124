"""Global protocols in scenario files: ``morris`` and ``sobol`` parse into SALib designs
whose points are ordinary runs; every bad parameter, range or setting is named before
anything runs or is written; designs are deterministic, and runs shared with another
protocol (or kept when a design grows) are the same runs."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_sweep_scenario import error_of, write

from vio_gym.cli import main
from vio_gym.errors import VioGymError
from vio_gym.sweep.scenario import load_scenario, scenario_summary
from vio_gym.sweep.validation import validate_scenario

ROOT = Path(__file__).resolve().parents[1]

MORRIS = """
name: global
sequences:
  - id: synthetic/tunnel
    options: {duration: 1.0}
estimators: [gt_replay]
seeds: [0]
baseline: false
levels: paper
protocols:
  screen:
    kind: morris
    trajectories: 4
    parameters:
      b_a: {}
      f: {}
      c_p: {range: [-20, 20]}
      occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}
"""


def test_morris_design_is_r_times_d_plus_one_runs_in_the_tables_units(tmp_path):
    s = load_scenario(write(tmp_path, MORRIS))
    (proto,) = s.protocols
    d = proto.design
    assert d.method == "morris" and len(d.X) == 4 * (4 + 1) and d.block == 5
    lows = {f.name: (f.low, f.high, f.unit) for f in d.factors}
    # the paper's extreme levels, in each table's own unit and scale
    assert lows["b_a"] == (-2.0, 2.0, "x: 10^x × nominal")
    assert lows["f"] == (0.89, 1.12, "scale")
    assert lows["c_p"][:2] == (-20.0, 20.0)
    assert lows["occlusion_rate"] == (3.35, 90.0, "%")
    grid = {round(-2.0 + 4.0 * k / 3, 9) for k in range(4)}  # p = 4 levels on [-2, 2]
    assert {round(row[0], 9) for row in d.X} <= grid
    # every run is an ordinary stack built from the level tables' templates
    spec = s.expand()[0]
    names = [p["name"] for p in spec.perturbations]
    assert names == ["ImuBias", "FocalLengthError", "PrincipalPointError", "Occlusion"]
    occ = spec.perturbations[3]
    point = dict(spec.tags["axes"])
    assert occ["rate"] == pytest.approx(point["occlusion_rate"] / 100) and occ["dynamics"] == 1.0
    assert spec.perturbations[0]["x"] == point["b_a"] and spec.perturbations[0]["sensor"] == "accel"


def test_sobol_design_is_n_times_d_plus_two_and_second_order_doubles_the_cross_samples(tmp_path):
    text = MORRIS.replace("kind: morris\n    trajectories: 4", "kind: sobol\n    N: 8")
    s = load_scenario(write(tmp_path, text))
    assert len(s.protocols[0].design.X) == 8 * (4 + 2)
    s2 = load_scenario(write(tmp_path, text.replace("N: 8", "N: 8\n    second_order: true")))
    assert len(s2.protocols[0].design.X) == 8 * (2 * 4 + 2)


def test_the_same_scenario_gives_the_same_runs_and_another_seed_other_runs(tmp_path):
    a = [s.run_id for s in load_scenario(write(tmp_path, MORRIS)).expand()]
    b = [s.run_id for s in load_scenario(write(tmp_path, MORRIS, "again.yaml")).expand()]
    c = [s.run_id for s in load_scenario(write(tmp_path, MORRIS.replace("trajectories: 4",
                                                                         "trajectories: 4\n    seed: 7"))).expand()]
    assert a == b and set(a) != set(c)


def test_more_trajectories_or_base_samples_keep_the_runs_already_planned(tmp_path):
    small = {s.run_id for s in load_scenario(write(tmp_path, MORRIS)).expand()}
    big = {s.run_id for s in load_scenario(write(tmp_path, MORRIS.replace("trajectories: 4", "trajectories: 8"))).expand()}
    assert small < big
    sob = MORRIS.replace("kind: morris\n    trajectories: 4", "kind: sobol\n    N: 4")
    small = {s.run_id for s in load_scenario(write(tmp_path, sob)).expand()}
    big = {s.run_id for s in load_scenario(write(tmp_path, sob.replace("N: 4", "N: 8"))).expand()}
    assert small < big


def test_a_point_shared_by_two_protocols_is_one_run(tmp_path):
    text = MORRIS + """
  screen_again:
    kind: morris
    trajectories: 6
    parameters:
      b_a: {}
      f: {}
      c_p: {range: [-20, 20]}
      occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}
"""
    s = load_scenario(write(tmp_path, text))
    specs = s.expand()
    runs = s.design_runs()
    first, again = runs["screen"][0]["run_ids"], runs["screen_again"][0]["run_ids"]
    assert len(first) == 20 and len(again) == 30
    assert again[:20] == first  # the larger design's first trajectories are the same runs
    assert len(specs) == len(set(again))  # nothing planned twice
    assert {sp.run_id for sp in specs} == set(again)


def test_design_rows_map_to_planned_runs_and_the_summary_keeps_the_design(tmp_path):
    s = load_scenario(write(tmp_path, MORRIS.replace("seeds: [0]", "seeds: [0, 1]")))
    summary = scenario_summary(s)
    design = summary["protocols"][0]["design"]
    assert design["method"] == "morris" and design["block"] == 5 and len(design["X"]) == 20
    assert [e["seed"] for e in design["runs"]] == [0, 1]
    planned = {sp.run_id: sp for sp in s.expand()}
    for entry in design["runs"]:
        for i, rid in enumerate(entry["run_ids"]):
            spec = planned[rid]
            assert spec.seed == entry["seed"]
            assert dict(spec.tags["axes"]) == dict(zip(s.protocols[0].design.names, design["X"][i]))


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (("f: {}", "f: {range: [1.1, 0.9]}"), "protocols.screen.parameters.f.range", "low must be below high"),
        (("f: {}", "k2: {}"), "protocols.screen.parameters.k2", "did you mean 'k1'"),
        (("f: {}", "f: {rnage: [0.9, 1.1]}"), "protocols.screen.parameters.f.rnage", "did you mean 'range'"),
        (("trajectories: 4", "trajectories: 1"), "protocols.screen.trajectories", "integer >= 2"),
        (("trajectories: 4", "trajectories: 4\n    levels: 5"), "protocols.screen.levels", "must be even"),
        (("f: {}", "f: {distribution: cauchy}"), "protocols.screen.parameters.f.distribution.name", "one of uniform"),
        (("f: {}", "f: {distribution: {name: triangular, peak: 2.0}}"), "protocols.screen.parameters.f.distribution.peak",
         "must lie in the range"),
        (("f: {}", "f: {distribution: {name: normal, mean: 1.0, sd: 0}}"), "protocols.screen.parameters.f.distribution.sd",
         "must be > 0"),
        (("f: {}", "f: {distribution: {name: normal, mean: 1.0}}"), "protocols.screen.parameters.f.distribution.sd",
         "is required"),
        (("b_a: {}", "b_a: {distribution: log-uniform}"), "protocols.screen.parameters.b_a.distribution.name",
         "a log-uniform range must be positive"),
        (("hold: {dynamics: 1}", "hold: {}"), "protocols.screen.parameters.occlusion_rate.hold",
         "axis 'dynamics' of table 'occlusion' is no parameter"),
        (("hold: {dynamics: 1}", "hold: {dynamics: 1, style: 2}"),
         "protocols.screen.parameters.occlusion_rate.hold.style", "is no other axis"),
        (("axis: rate,", "axis: speed,"), "protocols.screen.parameters.occlusion_rate.axis", "has no axis 'speed'"),
        (("axis: rate, ", ""), "protocols.screen.parameters.occlusion_rate.axis", "say which one"),
        (("b_a: {}", "b_a: {axis: x}"), "protocols.screen.parameters.b_a.axis", "has one axis"),
        (("b_a: {}", "blur: {perturbation: {name: MotionBlur, length: $level}}"), "protocols.screen.parameters.blur.range",
         "is required for an inline perturbation"),
        (("kind: morris", "kind: morriss"), "protocols.screen.kind", "one of oat, grid, list, morris, sobol"),
    ],
)
def test_a_bad_global_protocol_names_the_file_and_key(tmp_path, edit, field, message):
    err = error_of(tmp_path, MORRIS.replace(*edit))
    assert err.field == field, err
    assert message in err.message, err
    assert err.file and err.file.endswith("s.yaml")


@pytest.mark.parametrize(("n", "hint"), [(6, "try 4 or 8"), (100, "try 64 or 128")])
def test_sobol_n_must_be_a_power_of_two(tmp_path, n, hint):
    err = error_of(tmp_path, MORRIS.replace("kind: morris\n    trajectories: 4", f"kind: sobol\n    N: {n}"))
    assert err.field == "protocols.screen.N" and hint in err.message


def test_a_range_a_wrapper_refuses_is_named_by_parameter_before_anything_runs(tmp_path):
    s = load_scenario(write(tmp_path, MORRIS.replace("b_a: {}", "b_a: {range: [-2, 12]}")))
    with pytest.raises(VioGymError) as info:
        validate_scenario(s)
    assert info.value.field == "protocols.screen.parameters.b_a"
    assert "level 12.0" in info.value.message and "ImuBias.x" in info.value.message
    s = load_scenario(write(tmp_path, MORRIS.replace("range: [-20, 20]", "range: [-20, 2000]")))
    with pytest.raises(VioGymError) as info:
        validate_scenario(s)
    assert info.value.field == "protocols.screen.parameters.c_p"


def test_a_bad_global_scenario_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "results"
    for bad in (MORRIS.replace("f: {}", "f: {range: [0.9]}"), MORRIS.replace("b_a: {}", "b_a: {range: [-2, 12]}")):
        code = main(["sweep", str(write(tmp_path, bad)), "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("vio-gym: error: ") and err.count("\n") == 1, err
        assert "protocols.screen.parameters" in err
    assert not out.exists()


def test_scenarios_without_global_protocols_do_not_import_salib(tmp_path):
    import subprocess
    import sys

    code = ("import sys; from vio_gym.sweep import load_scenario; "
            f"load_scenario({str(ROOT / 'scenarios' / 'demo.yaml')!r}, check_estimators=False); "
            "print('SALib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_shipped_global_scenarios_have_the_documented_sizes():
    demo = load_scenario(ROOT / "scenarios" / "global_demo.yaml", check_estimators=False)
    (proto,) = demo.protocols
    assert proto.kind == "morris" and proto.design.settings["trajectories"] == 10
    names = [f.name for f in proto.design.factors]
    assert names[:9] == ["b_a", "b_g", "sigma_a", "sigma_g", "R_IC", "t_IC", "f", "c_p", "k1"]
    assert names[9] == "occlusion_rate" and len(names) == 10
    assert len(demo.expand()) == 110
    assert demo.estimators[0][0] == "msckf" and demo.sequences[0][1]["duration"] == 10.0
    sob = load_scenario(ROOT / "scenarios" / "global_sobol.yaml", check_estimators=False)
    (proto,) = sob.protocols
    assert proto.kind == "sobol" and not proto.design.settings["second_order"]
    assert len(sob.expand()) == proto.design.settings["N"] * (len(proto.design.factors) + 2)


def test_the_documented_scenario_block_parses_and_validates():
    import re

    import yaml

    from vio_gym.sweep.scenario import parse_scenario

    text = (ROOT / "docs" / "sensitivity.md").read_text()
    block = re.search(r"```yaml\n(.*?)```", text, re.S).group(1)
    data = yaml.safe_load(block)
    data.update({"name": "doc", "levels": "paper", "estimators": ["gt_replay"], "baseline": False,
                 "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 1.0}}]})
    s = parse_scenario(data)
    (proto,) = s.protocols
    assert [f.name for f in proto.design.factors] == ["b_a", "f", "R_IC", "c_p", "occlusion_rate", "blur"]
    assert len(s.expand()) <= 10 * 7
    checked = validate_scenario(s)
    assert checked.stacks >= len(s.expand())


def test_occlusion_rate_and_dynamics_share_one_wrapper_and_dynamics_may_be_log_uniform(tmp_path):
    text = MORRIS.replace("occlusion_rate: {table: occlusion, axis: rate, hold: {dynamics: 1}}",
                          "occlusion_rate: {table: occlusion, axis: rate}\n"
                          "      occlusion_dynamics: {table: occlusion, axis: dynamics, distribution: log-uniform}")
    s = load_scenario(write(tmp_path, text))
    d = s.protocols[0].design
    dyn = [row[4] for row in d.X]
    assert min(dyn) == pytest.approx(0.05) and max(dyn) == pytest.approx(20.0)
    # the Morris grid in log space: 0.05 * 400^(k/3)
    assert {round(v, 6) for v in dyn} <= {round(0.05 * 400 ** (k / 3), 6) for k in range(4)}
    spec = s.expand()[0]
    (occ,) = [p for p in spec.perturbations if p["name"] == "Occlusion"]
    point = dict(spec.tags["axes"])
    assert occ["rate"] == pytest.approx(point["occlusion_rate"] / 100) and occ["dynamics"] == point["occlusion_dynamics"]


def test_points_without_a_result_leave_their_whole_unit_out_and_say_why(tmp_path):
    """The analysis over a plan's design: a trajectory with a point not run, in error or
    without a value is left out whole; the rest is analysed (here: a linear response)."""
    from vio_gym.sensitivity.analysis import analyse

    s = load_scenario(write(tmp_path, MORRIS.replace("trajectories: 4", "trajectories: 6")))
    summary = scenario_summary(s)
    design = summary["protocols"][0]["design"]
    ids = design["runs"][0]["run_ids"]
    rows = []
    for i, (rid, x) in enumerate(zip(ids, design["X"])):
        value = 0.1 * (x[0] + 2.0) / 4.0  # linear in b_a: μ* = 0.1 m per range, others 0
        status = "error" if i == 7 else "ok"  # trajectory 1 (rows 5-9)
        if i == 12:  # trajectory 2: no value of the metric
            value = None
        rows.append({"run_id": rid, "status": status, "penalised_rmse": value})
    rows = [r for k, r in enumerate(rows) if k != 17]  # trajectory 3: a point not run yet
    (res,) = analyse(summary, rows)
    assert res.planned == 6 and res.used == 3
    assert dict(res.excluded) == {"error": 1, "no value": 1, "not run": 1}
    assert res.indices["mu_star"][0] == pytest.approx(0.1) and res.indices["sigma"][0] == pytest.approx(0.0, abs=1e-12)
    assert res.indices["mu_star"][1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
