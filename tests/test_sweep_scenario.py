"""Scenario files: validation names the key, expansion gives frozen, stable runs, and a
bad file exits 2 without touching an existing results folder."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.errors import ScenarioError
from vio_gym.sweep.scenario import load_scenario, parse_scenario
from vio_gym.sweep.spec import RunSpec

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
name: tiny
sequences:
  - id: synthetic/tunnel
    options: {duration: 3.0}
estimators:
  - gt_replay
  - {name: dead_reckoning, label: dr}
seeds: 3
protocols:
  oat:
    kind: oat
    parameters:
      b_a:
        perturbation: {name: ImuBias, accel_scale: "10^$level"}
        levels: [-2.0, 0.0, 2.0]
      f:
        perturbation: {name: FocalLengthError, scale: $level}
        levels: [0.89, 1.0, 1.12]
  occlusion:
    kind: grid
    axes: {p: [3.35, 30, 90], d: [0.05, 20]}
    perturbation: {name: Occlusion, fraction: "$p/100", dynamic_factor: $d}
"""


def write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def error_of(tmp_path: Path, text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    return info.value


def test_expansion_counts_baseline_oat_and_grid_per_estimator_and_seed(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    specs = s.expand()
    per_estimator = 1 + 3 + 3 + 3 * 2  # baseline + two oat parameters + 3x2 grid
    assert len(specs) == per_estimator * 2 * 3
    assert len({sp.run_id for sp in specs}) == len(specs)


def test_templates_substitute_levels_with_paper_scaling(tmp_path):
    specs = load_scenario(write(tmp_path, GOOD)).expand()
    ba = [sp for sp in specs if sp.tags.get("parameter") == "b_a" and sp.tags["level"] == -2.0][0]
    assert ba.perturbations[0]["accel_scale"] == pytest.approx(0.01)
    occ = [sp for sp in specs if sp.tags.get("axes") == {"p": 3.35, "d": 20}][0]
    assert occ.perturbations[0]["fraction"] == pytest.approx(0.0335)
    assert occ.perturbations[0]["dynamic_factor"] == 20


def test_run_spec_is_frozen_hashable_picklable_and_its_id_is_stable(tmp_path):
    spec = load_scenario(write(tmp_path, GOOD)).expand()[5]
    with pytest.raises(TypeError):
        spec.perturbations[0]["x"] = 1  # type: ignore[index]
    with pytest.raises(AttributeError):
        spec.seed = 3  # type: ignore[misc]
    again = RunSpec.from_dict(spec.to_dict())
    assert again == spec and hash(again) == hash(spec) and again.run_id == spec.run_id
    assert pickle.loads(pickle.dumps(spec)).run_id == spec.run_id
    # the run id is a pure function of content: changing the seed changes it
    assert RunSpec.from_dict({**spec.to_dict(), "seed": 99}).run_id != spec.run_id


def test_unknown_key_is_named_with_the_closest_allowed_key(tmp_path):
    err = error_of(tmp_path, GOOD.replace("seeds: 3", "seedz: 3"))
    assert err.field == "seedz" and "did you mean 'seeds'" in str(err)
    err = error_of(tmp_path, GOOD.replace("levels: [0.89", "levls: [0.89"))
    assert err.field == "protocols.oat.parameters.f.levls"
    assert str(tmp_path / "s.yaml") in str(err)


def test_unknown_estimator_suggests_the_closest_registered_name(tmp_path):
    err = error_of(tmp_path, GOOD.replace("- gt_replay", "- gt_replya"))
    assert err.field == "estimators[0].name"
    assert "did you mean 'gt_replay'" in str(err)


def test_empty_level_list_is_an_error_naming_the_parameter(tmp_path):
    err = error_of(tmp_path, GOOD.replace("levels: [0.89, 1.0, 1.12]", "levels: []"))
    assert err.field == "protocols.oat.parameters.f.levels" and "empty" in str(err)


def test_unreadable_yaml_reports_file_and_line(tmp_path):
    err = error_of(tmp_path, "name: x\nsequences: [a, b\nestimators: [c]\n")
    assert err.file == str(tmp_path / "s.yaml") and err.line is not None
    assert "not valid YAML" in str(err)
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "missing.yaml")


def test_template_must_use_its_axes(tmp_path):
    err = error_of(tmp_path, GOOD.replace("dynamic_factor: $d", "dynamic_factor: $speed"))
    assert err.field == "protocols.occlusion.perturbation" and "$speed" in str(err)
    err = error_of(tmp_path, GOOD.replace('accel_scale: "10^$level"', "accel_scale: 2.0"))
    assert "does not use $level" in str(err)


def test_level_tables_are_read_from_the_levels_file(tmp_path):
    (tmp_path / "levels").mkdir()
    write(tmp_path / "levels", "b_g:\n  perturbation: {name: ImuBias, gyro_scale: '10^$level'}\n"
          "  levels: [-1.0, 0.0, 1.0]\n  nominal: 0.0\n"
          "p: {perturbation: {name: Occlusion, rate: '$level/100'}, levels: [10, 50]}\n", "t.yaml")
    text = """
name: t
sequences: [synthetic/tunnel]
estimators: [gt_replay]
baseline: false
levels: levels/t.yaml
protocols:
  oat: {kind: oat, parameters: {b_g: {}}}
  g: {kind: grid, axes: {p: p}, perturbation: {name: Occlusion, rate: "$p/100"}}
"""
    s = load_scenario(write(tmp_path, text))
    assert [sp.tags.get("level") for sp in s.expand()][:3] == [-1.0, 0.0, 1.0]
    assert len(s.expand()) == 5
    assert s.expand()[-1].perturbations[0]["rate"] == 0.5
    assert s.parameter("oat", "b_g").nominal == 0.0
    err = error_of(tmp_path, text.replace("{b_g: {}}", "{b_gg: {}}"))
    assert "did you mean 'b_g'" in str(err)


def test_bad_scenario_exits_2_and_leaves_the_results_folder_untouched(tmp_path, capsys):
    out = tmp_path / "results"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    before = sorted((p.name, p.stat().st_mtime_ns) for p in out.iterdir())
    for bad in (GOOD.replace("seeds: 3", "seedz: 3"), GOOD.replace("- gt_replay", "- orbslam"),
                "name: [unclosed", GOOD.replace("levels: [-2.0, 0.0, 2.0]", "levels: []"),
                GOOD.replace("id: synthetic/tunnel", "id: synthetic/tunel")):  # fails preflight
        code = main(["sweep", str(write(tmp_path, bad)), "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2
        assert err.startswith("vio-gym: error: ") and err.count("\n") == 1
    assert sorted((p.name, p.stat().st_mtime_ns) for p in out.iterdir()) == before


def test_shipped_scenarios_validate():
    for name in ("smoke", "demo", "paper_oat", "paper_occlusion", "gate"):
        path = ROOT / "scenarios" / f"{name}.yaml"
        s = load_scenario(path, check_estimators=False)
        assert s.expand(), name


def test_paper_oat_has_nine_parameters_with_eleven_levels_and_three_seeds():
    s = load_scenario(ROOT / "scenarios" / "paper_oat.yaml", check_estimators=False)
    params = [p for proto in s.protocols for p in proto.parameters]
    assert sorted(p.name for p in params) == sorted(
        ["b_a", "b_g", "R_IC", "sigma_a", "sigma_g", "t_IC", "f", "c_p", "k1"])
    assert all(len(p.levels) == 11 for p in params)
    assert s.seeds == (0, 1, 2)


def test_paper_occlusion_is_the_ten_by_nine_grid():
    s = load_scenario(ROOT / "scenarios" / "paper_occlusion.yaml", check_estimators=False)
    (proto,) = s.protocols
    axes = dict(proto.axes)
    assert list(axes.values())[0] == (3.35, 10, 20, 30, 40, 50, 60, 70, 80, 90)
    assert list(axes.values())[1] == (0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20)


def test_parse_scenario_does_not_mutate_its_input():
    import copy

    import yaml

    data = yaml.safe_load(GOOD)
    before = copy.deepcopy(data)
    parse_scenario(data, check_estimators=False).expand()
    assert data == before


def test_paper_level_tables_convert_percent_and_keep_fixed_arguments():
    s = load_scenario(ROOT / "scenarios" / "paper_occlusion.yaml", check_estimators=False)
    specs = [sp for sp in s.expand() if sp.tags.get("protocol") == "occlusion"]
    first = specs[0]
    assert first.tags["axes"] == {"rate": 3.35, "dynamics": 0.05}
    assert dict(first.perturbations[0]) == {
        "name": "Occlusion", "style": "textured", "rate": 0.0335, "dynamics": 0.05}
    oat = load_scenario(ROOT / "scenarios" / "paper_oat.yaml", check_estimators=False)
    t_ic = oat.parameter("oat", "t_IC")
    assert t_ic.levels == (-5, -4, -3, -2, -1, 0, 1, 2, 3, 4, 5) and t_ic.unit == "cm"
