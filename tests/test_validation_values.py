"""Scenario validation types and ranges every value (issue 26 part 4a): each case an
outside review found passing validation and crashing later, or silently taken as absent,
is one ScenarioError naming the file and the field; the limits themselves still pass."""

from __future__ import annotations

import pytest

from vio_gym.cli import main
from vio_gym.errors import PerturbationError, ScenarioError, SequenceError
from vio_gym.sweep import load_scenario
from vio_gym.sweep.validation import validate_scenario

GOOD = """\
name: values
sequences: [{id: synthetic/tunnel, options: {duration: 0.5}}]
estimators: [gt_replay]
EXTRA
protocols:
  oat:
    kind: oat
    parameters:
      f: {perturbation: {name: FocalLengthError, scale: $level}, levels: [0.95, 1.05]}
"""


def write(tmp_path, text: str):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


def error_of(tmp_path, text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.file == str(tmp_path / "s.yaml"), info.value
    assert "\n" not in str(info.value)
    return info.value


def extra(line: str) -> str:
    return GOOD.replace("EXTRA", line)


BASE = extra("")


@pytest.mark.parametrize(("line", "field", "words"), [
    ("timeout: 1.0e+300", "timeout", "at most 604800"),
    ("timeout: 9223372036854775808", "timeout", "at most"),
    ("timeout: 1.0e-9", "timeout", "at least 1"),
    ("failure_rule: {lost_timeout: 1.0e+300}", "failure_rule.lost_timeout", "at most"),
    ("failure_rule: {init_timeout: 1.0e-9}", "failure_rule.init_timeout", "at least 0.01"),
    ("failure_rule: {divergence: " + "9" * 400 + "}", "failure_rule.divergence", "finite"),
    ("seeds: [9223372036854775808]", "seeds[0]", "2**63 - 1"),
    ("seeds: 1000000000", "seeds", "10000"),
])
def test_times_seeds_and_integers_are_bounded(tmp_path, line, field, words):
    err = error_of(tmp_path, extra(line))
    assert err.field == field and words in err.message, err


def test_the_bounds_themselves_pass(tmp_path):
    s = load_scenario(write(tmp_path, extra("timeout: 604800\nseeds: [0, 9223372036854775807]\n"
                                            "failure_rule: {lost_timeout: 0.01, init_timeout: 604800}")))
    assert s.timeout == 604800 and s.seeds == (0, 2**63 - 1)
    assert {spec.seed for spec in s.expand()} == {0, 2**63 - 1}


@pytest.mark.parametrize(("old", "new", "field"), [
    ("options: {duration: 0.5}", "options: 0", "sequences[0].options"),
    ("options: {duration: 0.5}", "options: []", "sequences[0].options"),
    ("options: {duration: 0.5}", "options: false", "sequences[0].options"),
    ("estimators: [gt_replay]", "estimators: [{name: gt_replay, config: ''}]", "estimators[0].config"),
    ("estimators: [gt_replay]", "estimators: [{name: gt_replay, config: 0}]", "estimators[0].config"),
    ("EXTRA", "failure_rule: false", "failure_rule"),
    ("EXTRA", "failure_rule: 0", "failure_rule"),
    ("EXTRA", "name: ''", "name"),
    ("EXTRA", "name: 0", "name"),
    ("EXTRA", "description: 0", "description"),
])
def test_a_falsy_value_where_a_mapping_or_name_is_required_is_an_error_not_absent(tmp_path, old, new, field):
    err = error_of(tmp_path, (GOOD if old == "EXTRA" else BASE).replace(old, new))
    assert err.field == field, err


def test_a_falsy_parameter_entry_does_not_expand_to_the_whole_level_table(tmp_path):
    text = GOOD.replace("EXTRA", "levels: paper").replace(
        "f: {perturbation: {name: FocalLengthError, scale: $level}, levels: [0.95, 1.05]}", "f: 0")
    err = error_of(tmp_path, text)
    assert err.field == "protocols.oat.parameters.f" and "mapping" in err.message
    # null still means "everything from the table" (what {} means): the paper's 11 levels
    s = load_scenario(write(tmp_path, text.replace("f: 0", "f:")))
    assert len(s.protocols[0].parameters[0].levels) == 11


def test_null_options_are_absent(tmp_path):
    s = load_scenario(write(tmp_path, BASE.replace("options: {duration: 0.5}", "options:")))
    assert dict(s.sequences[0][1]) == {}


@pytest.mark.parametrize(("text", "field", "line"), [
    (extra("seeds: [0]\nseeds: [1]"), "seeds", 5),
    (BASE.replace("{duration: 0.5}", "{duration: 0.5, duration: 2.0}"), "duration", 2),
    (BASE.replace("levels: [0.95, 1.05]}", "levels: [0.95, 1.05], levels: [2]}"), "levels", 9),
])
def test_a_key_written_twice_is_an_error_naming_the_line(tmp_path, text, field, line):
    err = error_of(tmp_path, text)
    assert err.field == field and err.line == line and "twice" in err.message, err


@pytest.mark.parametrize("deep", ["[" * 1200 + "]" * 1200, "{a: " * 1200 + "1" + "}" * 1200, "[" * 40 + "]" * 40])
def test_deep_nesting_is_one_error_with_the_line(tmp_path, deep):
    err = error_of(tmp_path, extra(f"description: {deep}"))
    assert "nested deeper than 32" in err.message and err.line == 4, err


@pytest.mark.parametrize(("old", "new", "field"), [
    ("kind: oat", "kind: [oat]", "protocols.oat.kind"),
    ("kind: oat", "kind: {oat: 1}", "protocols.oat.kind"),
    ("levels: [0.95, 1.05]", "levels: [0.95, '1.05']", "protocols.oat.parameters.f.levels[1]"),
    ("levels: [0.95, 1.05]", "levels: [0.95, accel]", "protocols.oat.parameters.f.levels[1]"),
    ("levels: [0.95, 1.05]", "levels: [0.95, " + "9" * 30 + "]", "protocols.oat.parameters.f.levels[1]"),
    ("scale: $level", "scale: $level*1..2", "protocols.oat.parameters.f.perturbation.scale"),
    ("scale: $level", "scale: $level/0", "protocols.oat.parameters.f.perturbation.scale"),
    ("f: {", "1: {", "protocols.oat.parameters.1"),
])
def test_wrong_types_in_protocols_are_one_line_errors(tmp_path, old, new, field):
    err = error_of(tmp_path, BASE.replace(old, new))
    assert err.field == field, err


GRID = """\
name: grid
sequences: [{id: synthetic/tunnel, options: {duration: 0.5}}]
estimators: [gt_replay]
protocols:
  g:
    kind: grid
    axes: {p: [10, 50], d: [1.0]}
    perturbation: {name: Occlusion, rate: "$p*0.01", dynamics: $d}
"""


def test_names_as_levels_of_a_scaled_axis_are_refused_where_they_are(tmp_path):
    err = error_of(tmp_path, GRID.replace("p: [10, 50]", "p: [low, high]"))
    assert err.field == "protocols.g.axes.p[0]" and "$p" in err.message, err
    assert len(load_scenario(write(tmp_path, GRID)).expand()) == 3  # numbers: fine


def test_a_grid_table_named_by_a_list_is_an_error(tmp_path):
    err = error_of(tmp_path, GRID.replace("axes: {p: [10, 50], d: [1.0]}", "table: [occlusion]"))
    assert err.field == "protocols.g.table", err


def test_a_sequence_too_short_to_judge_is_refused_by_validation(tmp_path):
    s = load_scenario(write(tmp_path, BASE.replace("duration: 0.5", "duration: 1.0e-9")))
    with pytest.raises(SequenceError) as info:
        validate_scenario(s)
    assert info.value.field == "sequences[0]" and "at least 10" in info.value.message, info.value
    validate_scenario(load_scenario(write(tmp_path, BASE)))  # 0.5 s: 11 frames


def test_a_level_table_with_a_key_twice_names_the_table_file(tmp_path):
    (tmp_path / "levels.yaml").write_text("tables:\n  f:\n    perturbation: {name: FocalLengthError, scale: $level}\n"
                                          "    levels: [0.9, 1.1]\n    levels: [1.2]\n")
    text = GOOD.replace("EXTRA", "levels: levels.yaml").replace(
        "f: {perturbation: {name: FocalLengthError, scale: $level}, levels: [0.95, 1.05]}", "f: {}")
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    assert info.value.file == str(tmp_path / "levels.yaml") and info.value.line == 5, info.value


def test_a_perturbation_spec_file_with_a_key_twice_is_refused(tmp_path):
    from vio_gym.wrappers import perturb
    from vio_gym.wrappers.testing import tiny_env

    path = tmp_path / "spec.yaml"
    path.write_text("- name: ImuBias\n  magnitude: 0.1\n  magnitude: 5.0\n")
    with pytest.raises(PerturbationError) as info:
        perturb(tiny_env(), str(path))
    assert info.value.line == 3 and "twice" in info.value.message


@pytest.mark.parametrize(("argv", "flag"), [
    (["sweep", "S", "--timeout", "1e300"], "--timeout"),
    (["sweep", "S", "--timeout", "0.5"], "--timeout"),
    (["sweep", "S", "--workers", "9223372036854775808"], "--workers"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "--seed", "9223372036854775808"], "--seed"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "--budget", "9223372036854775808"],
     "--budget"),
    (["search", "threshold", "--axis", "FocalLengthError.scale", "--limit", "1.2", "--seeds", "100000000"],
     "--seeds"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "--config", '{"k": ' + "9" * 30 + "}"],
     "--config"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "-o", "seed=9223372036854775808"],
     "--option"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05", "-o", "duration=1e-9"], "--sequence"),
    (["search", "worst", "--dim", "FocalLengthError.scale:0.95:1.05:0"], "--dim dimension FocalLengthError.scale"),
    (["search", "worst", "--dim", "../up=FocalLengthError.scale:0.95:1.05"], "--dim"),
    (["search", "threshold", "--axis", "Nope.scale", "--limit", "1.2"], "--axis"),
])
def test_command_line_values_beyond_what_is_stored_are_one_line(tmp_path, monkeypatch, capsys, argv, flag):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.yaml").write_text(extra(""))
    argv = [a if a != "S" else "s.yaml" for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vio-gym: error: ") and flag in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]  # nothing written
