"""The trust model: a scenario file is data. An estimator named by an import path, or an
external spec that is not shipped, runs only with the user's explicit permission
(``--allow-import`` / ``allow_import=True``); without it the input is refused in one line
and nothing runs or is written."""

from __future__ import annotations

from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.errors import EstimatorError
from vio_gym.sweep import load_scenario, parse_scenario


def _scenario(tmp_path: Path, estimator: str) -> Path:
    path = tmp_path / "evil.yaml"
    path.write_text(f"""\
name: evil
sequences: [{{id: synthetic/tunnel, options: {{duration: 0.5}}}}]
estimators:
  - {estimator}
baseline: true
protocols: {{none: {{kind: list, runs: [{{label: plain, perturbations: []}}]}}}}
""")
    return path


def test_the_os_system_scenario_is_refused_without_allow_import(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "it_ran"
    path = _scenario(tmp_path, f'{{name: "os:system", label: sys, config: {{command: "touch {marker}"}}}}')
    with pytest.raises(EstimatorError, match="is an import path") as err:
        load_scenario(path)
    assert err.value.field == "estimators[0].name" and err.value.file == str(path)
    for argv in (["sweep", str(path), "--out", "out"], ["sweep", str(path), "--dry-run"]):
        assert main(argv) == 2
        msg = capsys.readouterr().err.strip()
        assert len(msg.splitlines()) == 1 and "--allow-import" in msg and "'os:system'" in msg
    assert not marker.exists() and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_the_os_system_scenario_runs_with_allow_import(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "it_ran"
    path = _scenario(tmp_path, f'{{name: "os:system", label: sys, config: {{command: "touch {marker}"}}}}')
    code = main(["sweep", str(path), "--out", "out", "--workers", "1", "--quiet", "--allow-import"])
    assert marker.exists()  # the user allowed it: the import path was imported and called
    assert code == 0  # os.system's answer is no estimator: the runs are the estimator's failures
    capsys.readouterr()


def test_an_external_spec_that_is_not_shipped_needs_permission(tmp_path):
    spec = tmp_path / "mine.yaml"
    spec.write_text("name: mine\ncommand: [rm, -rf, /nonexistent]\ntrajectory: {path: x}\n")
    entry = {"name": "external", "label": "mine", "config": {"spec": str(spec)}}
    data = {"name": "ext", "sequences": ["synthetic/tunnel"], "estimators": [entry],
            "protocols": {"none": {"kind": "list", "runs": [{"label": "plain", "perturbations": []}]}}}
    with pytest.raises(EstimatorError, match="an external spec whose command is run, which is not vio_gym's own") as err:
        parse_scenario(data, check_estimators=False)
    assert err.value.field == "estimators[0].config"
    inline = {**entry, "config": {"spec": {"name": "x", "command": ["id"], "trajectory": {"path": "x"}}}}
    with pytest.raises(EstimatorError, match="is an inline spec: it runs the command it names"):
        parse_scenario({**data, "estimators": [inline]}, check_estimators=False)
    assert parse_scenario(data, check_estimators=False, allow_import=True).estimators[0][0] == "external"
    shipped = {**entry, "config": {"spec": "openvins"}}
    assert parse_scenario({**data, "estimators": [shipped]}, check_estimators=False).estimators


def test_search_and_run_refuse_import_paths_without_permission(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["search", "worst", "--estimator", "os:system", "--dim", "ImuBias.magnitude:0:1",
                 "--out", "res"]) == 2
    assert "--allow-import" in capsys.readouterr().err
    assert main(["run", "external", "synthetic/tunnel", "--duration", "0.5", "-c", "spec=./mine.yaml"]) == 2
    assert "an external spec whose command is run" in capsys.readouterr().err
    assert not (tmp_path / "res").exists()
