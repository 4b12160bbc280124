"""A scenario file's ``levels:`` table file is data it names: read only inside the
folders the user named (the scenario's folder, the current folder) and vio_gym's own,
unless ``--allow-import`` (:func:`vio_gym.trust.check_read`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.errors import ScenarioError
from vio_gym.sweep.scenario import load_scenario

TABLE = "tables:\n  f: {perturbation: {name: FocalLengthError, scale: $level}, levels: [0.9, 1.1]}\n"
SCENARIO = ("sequences: [synthetic/tunnel]\nestimators: [gt_replay]\nlevels: {levels}\n"
            "protocols:\n  oat: {{kind: oat, parameters: {{f: {{}}}}}}\n")


@pytest.fixture
def folders(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, Path]:
    a, b = tmp_path / "a", tmp_path / "b"
    (a / "levels").mkdir(parents=True)
    b.mkdir()
    (a / "levels" / "l.yaml").write_text(TABLE)
    (b / "l.yaml").write_text(TABLE)
    monkeypatch.chdir(a)
    return a, b


def test_a_table_file_outside_the_named_folders_is_refused(folders) -> None:
    a, b = folders
    (a / "s.yaml").write_text(SCENARIO.format(levels="../b/l.yaml"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(a / "s.yaml", check_estimators=False)
    err = info.value
    assert err.field == "levels" and str(b / "l.yaml") in err.message and "--allow-import" in err.message
    assert "\n" not in str(err) and str(a / "s.yaml") in str(err)
    # with permission it is read
    s = load_scenario(a / "s.yaml", check_estimators=False, allow_import=True)
    assert [p.levels for p in s.protocols[0].parameters] == [(0.9, 1.1)]


@pytest.mark.parametrize("levels", ["levels/l.yaml", "paper"])
def test_a_table_file_in_the_scenarios_folder_or_bundled_is_read(folders, levels: str) -> None:
    a, _ = folders
    (a / "s.yaml").write_text(SCENARIO.format(levels=levels))
    s = load_scenario(a / "s.yaml", check_estimators=False)
    assert s.protocols[0].parameters[0].name == "f"


def test_the_cli_refuses_it_with_exit_2(folders, capsys) -> None:
    a, _ = folders
    (a / "s.yaml").write_text(SCENARIO.format(levels="../b/l.yaml"))
    assert main(["sweep", str(a / "s.yaml"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "levels" in err and "--allow-import" in err
