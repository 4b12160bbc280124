"""A scenario file's sequences read only inside the folders the user named (the scenario's
folder, the current folder, vio_gym's cache) unless --allow-import."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from vio_gym.cli import main

EUROC = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "euroc_v1_01_micro"


def _scenario(folder: Path, sequence: str, options: str = "{duration: 1.0}") -> Path:
    f = folder / "pr.yaml"
    f.write_text(f"name: pr\nsequences: [{{id: '{sequence}', options: {options}}}]\n"
                 "estimators: [gt_replay]\nseeds: [0]\nprotocols: {base: {kind: list, runs: [{label: nominal, perturbations: []}]}}\n")
    return f


@pytest.mark.parametrize("sequence, options", [
    ("euroc:/etc", "{duration: 1.0}"),
    ("bag:/etc/passwd", "{duration: 1.0}"),
    ("synthetic/tunnel", "{duration: 1.0, calibration: /etc/hostname}"),
])
def test_a_sequence_outside_the_named_folders_is_refused(tmp_path, monkeypatch, capsys, sequence, options):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    sc = _scenario(tmp_path, sequence, options)
    assert main(["sweep", str(sc), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pr.yaml" in err and "sequences[0]" in err
    assert "outside the folders the user named" in err and "--allow-import" in err
    assert not (tmp_path / "out").exists()


def test_a_sequence_inside_the_scenarios_folder_is_read_and_allow_import_lifts_the_rule(tmp_path, monkeypatch,
                                                                                         capsys):
    if not (EUROC / "mav0").is_dir():
        pytest.skip("the real EuRoC sequence is not in ../shared/data")
    monkeypatch.chdir(tmp_path)
    inside = tmp_path / "data" / "euroc"
    shutil.copytree(EUROC, inside)
    sc = _scenario(tmp_path, f"euroc:{inside}", "{}")
    assert main(["sweep", str(sc), "--out", str(tmp_path / "out"), "--dry-run"]) == 0
    capsys.readouterr()
    elsewhere = tmp_path / "pr"
    elsewhere.mkdir()
    sc2 = _scenario(elsewhere, f"euroc:{EUROC}", "{}")
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    assert main(["sweep", str(sc2), "--out", str(tmp_path / "out2"), "--dry-run"]) == 2
    assert "outside the folders the user named" in capsys.readouterr().err
    assert main(["sweep", str(sc2), "--out", str(tmp_path / "out2"), "--dry-run", "--allow-import"]) == 0


def test_a_perturbation_argument_not_declared_a_value_may_not_name_a_file(monkeypatch):
    from vio_gym import trust
    from vio_gym.errors import PerturbationError
    from vio_gym.wrappers.spec import parse_spec

    spec = [{"name": "Occlusion", "rate": 0.3, "style": "black"}]
    assert parse_spec(spec)[0].name == "Occlusion"
    undeclared = {k: v for k, v in trust.WRAPPER_KEYS["Occlusion"].items() if k != "style"}
    monkeypatch.setitem(trust.WRAPPER_KEYS, "Occlusion", undeclared)
    parse_spec(spec)  # a plain word is still a value
    monkeypatch.setattr("vio_gym.wrappers.spec._convert", lambda name, arg, value, *a: value)
    with pytest.raises(PerturbationError, match="names a module or a file"):
        parse_spec([{"name": "Occlusion", "rate": 0.3, "style": "/etc/passwd"}])
