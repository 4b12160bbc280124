"""The fuzz corpus: every verb fed its malformed inputs. Each one is exit code 2 and one
line naming the file or flag and the key, no traceback, nothing written in the working
folder, and an existing results folder left byte for byte as it was.

The cases are the ones an outside review found (``f: -1``, ``1e300``, NaN and infinity
in levels, config, failure rule and timeout, ``--timeout inf``, ``search --metric
bogus``, ``--fixed k=[x``, ``--max-examples 0``, ``run --seed -5``, ``vocab build
--frames -3``, ``cerberus segments --min-speed nan``, ``--address`` with the process
executor, a missing Ray, names with ``..`` or a line break, ...) and more of the same kinds.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.sweep import load_scenario, run_sweep

GOOD = {
    "name": "fuzz",
    "seq": "{id: synthetic/tunnel, options: {duration: 0.5}}",
    "est": "gt_replay",
    "extra": "",
    "pert": "{name: FocalLengthError, scale: $level}",
    "levels": "[0.95, 1.05]",
}
TEMPLATE = """\
name: {name}
sequences: [{seq}]
estimators: [{est}]
{extra}
protocols:
  oat:
    kind: oat
    parameters:
      f:
        perturbation: {pert}
        levels: {levels}
"""


def scenario_text(**changes: str) -> str:
    return TEMPLATE.format(**{**GOOD, **changes})


# (case id, scenario changes or None, argv after the verb's own words, what the line must name)
SWEEP = [
    ("unknown-wrapper", {"pert": "{name: FocalLenghtError, scale: $level}"}, [],
     ["fuzz.yaml", "protocols.oat.parameters.f", "unknown perturbation 'FocalLenghtError'"]),
    ("unknown-wrapper-argument", {"pert": "{name: FocalLengthError, scal: $level}"}, [],
     ["protocols.oat.parameters.f", "unknown argument 'scal'"]),
    ("unknown-config-key", {"est": "{name: gt_replay, config: {positon_noise: 0.1}}"}, [],
     ["estimators[0].config", "positon_noise"]),
    ("level-negative", {"levels": "[-1, 1.05]"}, [], ["protocols.oat.parameters.f", "level -1", "must be > 0"]),
    ("level-1e300", {"levels": "[1.0e+300]"}, [], ["protocols.oat.parameters.f", "level 1e+300", "must be <= 10"]),
    ("level-nan", {"levels": "[.nan, 1.0]"}, [], ["protocols.oat.parameters.f.levels[0]", "finite"]),
    ("level-inf", {"levels": "[1.0, .inf]"}, [], ["protocols.oat.parameters.f.levels[1]", "finite"]),
    ("level-overflow", {"pert": "{name: ImuBias, sensor: accel, magnitude: '10^$level'}", "levels": "[400]"}, [],
     ["protocols.oat.parameters.f", "level 400", "finite"]),
    ("config-nan", {"est": "{name: gt_replay, config: {position_noise: .nan}}"}, [],
     ["estimators[0].config.position_noise", "finite"]),
    ("config-out-of-range", {"est": "{name: gt_replay, config: {position_noise: -1.0}}"}, [],
     ["estimators[0].config"]),
    ("failure-rule-nan", {"extra": "failure_rule: {lost_timeout: .nan}"}, [], ["failure_rule.lost_timeout", "finite"]),
    ("timeout-inf", {"extra": "timeout: .inf"}, [], ["timeout", "finite"]),
    ("timeout-flag-inf", None, ["--timeout", "inf"], ["--timeout", "finite"]),
    ("timeout-flag-negative", None, ["--timeout", "-3"], ["--timeout"]),
    ("workers-zero", None, ["--workers", "0"], ["--workers"]),
    ("address-with-process", None, ["--address", "tcp://127.0.0.1:8786"], ["--address", "process executor"]),
    ("name-dotdot", {"name": "'..'"}, [], ["name", "safe name"]),
    ("name-newline", {"name": '"fuzz\\n"'}, [], ["name", "safe name"]),
    ("label-path", {"est": "{name: gt_replay, label: ../up}"}, [], ["estimators[0].label"]),
    ("unknown-sequence", {"seq": "{id: synthetic/tunel}"}, [], ["sequences[0]", "tunel"]),
    ("unknown-estimator", {"est": "gt_replai"}, [], ["estimators[0].name", "did you mean 'gt_replay'"]),
    ("import-path", {"est": '{name: "os:system", label: s, config: {command: "true"}}'}, [],
     ["estimators[0].name", "--allow-import"]),
    ("unknown-top-key", {"extra": "seed: [0]"}, [], ["seed", "did you mean 'seeds'"]),
    ("negative-seed", {"extra": "seeds: [-1]"}, [], ["seeds[0]"]),
    ("malformed-yaml", {"extra": "seeds: [0, 1"}, [], ["fuzz.yaml", "YAML"]),
    ("unknown-flag", None, ["--wrokers", "2"], ["unrecognized arguments: --wrokers"]),
]
OTHER = [
    ("search-metric", ["search", "threshold", "--axis", "FocalLengthError.scale", "--limit", "1.2",
                       "--metric", "bogus"], ["--metric", "unknown metric 'bogus'"]),
    ("search-objective", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--objective", "bogus"],
     ["--objective", "bogus"]),
    ("search-fixed-yaml", ["search", "threshold", "--axis", "ImuBias.magnitude", "--limit", "1",
                           "--fixed", "k=[x"], ["--fixed k", "malformed YAML"]),
    ("search-fixed-unknown", ["search", "threshold", "--axis", "ImuBias.magnitude", "--limit", "1",
                              "--fixed", "sensr=accel"], ["ImuBias.sensr"]),
    ("search-max-examples", ["search", "failure", "--dim", "ImuBias.magnitude:0:1", "--max-examples", "0"],
     ["--max-examples"]),
    ("search-empty-bounds", ["search", "worst", "--dim", "ImuBias.magnitude:1:0"], ["dimension", "low must be < high"]),
    ("search-nan-bound", ["search", "worst", "--dim", "ImuBias.magnitude:0:nan"], ["high", "finite"]),
    ("search-bound-out-of-range", ["search", "worst", "--dim", "FocalLengthError.scale:0.5:20"],
     ["--dim", "at a bound", "must be <= 10"]),
    ("search-limit-nan", ["search", "threshold", "--axis", "ImuBias.magnitude", "--limit", "nan"], ["--limit"]),
    ("search-limit-identity", ["search", "threshold", "--axis", "FocalLengthError.scale", "--limit", "1"],
     ["--limit", "identity"]),
    ("search-tol-negative", ["search", "threshold", "--axis", "ImuBias.magnitude", "--limit", "1", "--tol", "-1"],
     ["--tol"]),
    ("search-config-nan", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--config",
                           '{"position_noise": NaN}'], ["--config", "finite"]),
    ("search-config-list", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--config", "[1]"],
     ["--config", "JSON object"]),
    ("search-config-key", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--config",
                           '{"positon_noise": 1}'], ["--estimator", "positon_noise"]),
    ("search-unknown-estimator", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--estimator", "nope"],
     ["--estimator", "unknown estimator 'nope'"]),
    ("search-unknown-sequence", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--sequence",
                                 "synthetic/nope"], ["--sequence"]),
    ("search-seed", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--seed", "-5"], ["--seed"]),
    ("search-budget", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--budget", "0"], ["--budget"]),
    ("search-max-rmse", ["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--max-rmse", "nan"],
     ["--max-rmse"]),
    ("run-seed", ["run", "gt_replay", "synthetic/tunnel", "--seed", "-5"], ["--seed"]),
    ("run-seed-text", ["run", "gt_replay", "synthetic/tunnel", "--seed", "abc"], ["--seed", "invalid int"]),
    ("run-duration-nan", ["run", "gt_replay", "synthetic/tunnel", "--duration", "nan"], ["--duration"]),
    ("run-lost-timeout-inf", ["run", "gt_replay", "synthetic/tunnel", "--lost-timeout", "inf"], ["--lost-timeout"]),
    ("run-config-yaml", ["run", "gt_replay", "synthetic/tunnel", "-c", "k=[x"], ["--config k"]),
    ("run-unknown-estimator", ["run", "gt_replai", "synthetic/tunnel"], ["unknown estimator 'gt_replai'"]),
    ("cerberus-min-speed-nan", ["cerberus", "segments", "--ground-truth", "gt.txt", "--min-speed", "nan"],
     ["--min-speed", "finite"]),
    ("cerberus-smooth-negative", ["cerberus", "segments", "--ground-truth", "gt.txt", "--smooth", "-1"],
     ["--smooth"]),
    ("cerberus-max-gap-inf", ["cerberus", "segments", "--ground-truth", "gt.txt", "--max-gap", "inf"],
     ["--max-gap"]),
    ("vocab-frames", ["vocab", "build", "--frames", "-3"], ["--frames"]),
    ("vocab-k", ["vocab", "build", "-k", "1"], ["-k"]),
    ("vocab-duration", ["vocab", "build", "--duration", "nan"], ["--duration"]),
    ("synth-duration", ["synth", "tunnel", "--out", "seq", "--duration", "nan"], ["--duration"]),
    ("synth-seed", ["synth", "tunnel", "--out", "seq", "--seed", "-1"], ["--seed"]),
    ("synth-force-here", ["synth", "tunnel", "--out", ".", "--force"], ["the current folder"]),
    ("cache-prune-size", ["cache", "prune", "--max", "lots"], ["--max"]),
    ("results-not-a-store", ["results", "."], ["not a vio-gym results folder"]),
    ("report-missing", ["report", "no_such_folder"], ["no_such_folder", "does not exist"]),
]


def _tree(root: Path) -> dict[str, bytes]:
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(folder) / name
            out[str(p.relative_to(root))] = p.read_bytes() if p.is_file() and not p.is_symlink() else b"<dir>"
    return out


@pytest.fixture(scope="module")
def existing(tmp_path_factory) -> Path:
    """A finished results folder of the scenario ``fuzz`` (each case targets a copy)."""
    base = tmp_path_factory.mktemp("existing")
    (base / "fuzz.yaml").write_text(scenario_text())
    summary = run_sweep(load_scenario(base / "fuzz.yaml"), base / "out", workers=1, progress=False)
    assert summary.errors == 0 and summary.executed == 3
    return base / "out"


def _expect_one_line(capsys, argv: list[str], needles: list[str]) -> None:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, f"exit {code}: {err}"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vio-gym: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], f"{n!r} not in: {lines[0]}"


@pytest.mark.parametrize("case, changes, argv, needles", SWEEP, ids=[c[0] for c in SWEEP])
def test_sweep_refuses_malformed_input_in_one_line_and_writes_nothing(
        case, changes, argv, needles, existing, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    shutil.copytree(existing, out)
    (tmp_path / "fuzz.yaml").write_text(scenario_text(**(changes or {})))
    before = _tree(tmp_path)
    for dry in ([], ["--dry-run"]):
        if dry and case in ("workers-zero", "address-with-process", "timeout-flag-inf", "timeout-flag-negative"):
            continue  # executor flags: --dry-run runs nothing, but they are still checked
        _expect_one_line(capsys, ["sweep", "fuzz.yaml", "--out", "out", *argv, *dry], needles)
    assert _tree(tmp_path) == before  # the results folder byte for byte, and nothing new


def test_a_missing_ray_is_one_line_before_the_results_folder_is_touched(existing, tmp_path, monkeypatch, capsys):
    from vio_gym.sweep import executors

    monkeypatch.chdir(tmp_path)
    shutil.copytree(existing, tmp_path / "out")
    (tmp_path / "fuzz.yaml").write_text(scenario_text())
    monkeypatch.setitem(executors._PACKAGES, "ray", ("vio_gym_no_such_ray", "the ray executor needs the 'ray' "
                                                      "package (pip install 'vio-gym[ray]')"))
    before = _tree(tmp_path)
    _expect_one_line(capsys, ["sweep", "fuzz.yaml", "--out", "out", "--executor", "ray"],
                     ["--executor", "needs the 'ray' package"])
    assert _tree(tmp_path) == before


@pytest.fixture(scope="module")
def existing_search(tmp_path_factory) -> Path:
    """A results folder written by ``vio-gym search`` (each search case targets a copy)."""
    out = tmp_path_factory.mktemp("existing_search") / "res"
    assert main(["search", "worst", "--dim", "ImuBias.magnitude:0:0.1", "--budget", "1", "-o", "duration=0.5",
                 "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("case, argv, needles", OTHER, ids=[c[0] for c in OTHER])
def test_every_verb_refuses_malformed_input_in_one_line_and_writes_nothing(
        case, argv, needles, existing, existing_search, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    shutil.copytree(existing_search if argv[0] == "search" else existing, tmp_path / "res")
    (tmp_path / "gt.txt").write_text("0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0 1\n")
    if argv[0] == "search":
        argv = [*argv, "--out", "res"]  # an existing results folder: must stay as it is
    before = _tree(tmp_path)
    _expect_one_line(capsys, argv, needles)
    assert _tree(tmp_path) == before
