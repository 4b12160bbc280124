"""Single-file outputs (`compare --json/--junit/--markdown`) replace only vio-gym's own
files, and `card`/`compare` judge by the scenario's failure factor as the report does."""

from __future__ import annotations

import json

import pytest

from tests.test_card_compare_fast import BASE, scenario, store_of
from vio_gym.cli import main


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return store_of(tmp_path_factory.mktemp("own") / "base", scenario(BASE))


def test_compare_does_not_replace_a_users_file_and_replaces_its_own(base, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    users = tmp_path / "gate.xml"
    users.write_text("<my notes/>")
    assert main(["compare", str(base), str(base), "--junit", "gate.xml"]) == 2
    err = capsys.readouterr().err
    assert "gate.xml" in err and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert users.read_text() == "<my notes/>"  # before: silently replaced
    assert main(["compare", str(base), str(base), "--junit", "gate.xml", "--overwrite"]) == 0
    assert users.read_text().startswith("<?xml")
    capsys.readouterr()
    # its own file, unchanged since: the next gate run replaces it without being told
    assert main(["compare", str(base), str(base), "--junit", "gate.xml", "--json", "gate.json"]) == 0
    assert json.loads((tmp_path / "gate.json").read_text())["exit_code"] == 0
    (tmp_path / "gate.json").write_text("edited by the user")
    assert main(["compare", str(base), str(base), "--json", "gate.json"]) == 2
    assert (tmp_path / "gate.json").read_text() == "edited by the user"


def _factor_in_plan(store, factor):
    plan = store / "plan.json"
    doc = json.loads(plan.read_text())
    doc["scenario"]["failure_factor"] = factor
    plan.write_text(json.dumps(doc))


def test_card_and_compare_take_the_scenarios_failure_factor(tmp_path, capsys):
    store = store_of(tmp_path / "f", scenario(BASE, seeds=(0,)))
    _factor_in_plan(store, 3.0)
    assert main(["card", str(store)]) == 0
    doc = json.loads(next((store / "cards").glob("*.json")).read_text())
    assert "3 ×" in json.dumps(doc, ensure_ascii=False)  # was always 2 ×, where the report said 3 ×
    capsys.readouterr()
    assert main(["compare", str(store), str(store), "--json", str(tmp_path / "c.json")]) == 0
    assert "3 ×" in (tmp_path / "c.json").read_text(encoding="utf-8") or \
        "3 \\u00d7" in (tmp_path / "c.json").read_text()


def test_results_csv_and_eval_plot_do_not_replace_a_users_file(base, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "table.csv").write_text("mine\n")
    assert main(["results", str(base), "--csv", "table.csv"]) == 2
    assert (tmp_path / "table.csv").read_text() == "mine\n" and "--overwrite" in capsys.readouterr().err
    assert main(["results", str(base), "--csv", "table.csv", "--overwrite"]) == 0
    assert main(["results", str(base), "--csv", "table.csv"]) == 0  # its own now: replaced again
    assert (tmp_path / "table.csv").read_text().startswith("run_id") or "," in (tmp_path / "table.csv").read_text()
    capsys.readouterr()
    import numpy as np

    traj = tmp_path / "t.txt"
    traj.write_text("\n".join(f"{k * 0.1:.1f} {np.cos(k / 5):.6f} {np.sin(k / 5):.6f} 0 0 0 0 1"
                              for k in range(30)) + "\n")
    (tmp_path / "plot.png").write_bytes(b"my picture")
    assert main(["eval", str(traj), str(traj), "--plot", "plot.png"]) == 2
    assert (tmp_path / "plot.png").read_bytes() == b"my picture"
    assert main(["eval", str(traj), str(traj), "--plot", "plot.png", "--overwrite"]) == 0
    assert (tmp_path / "plot.png").read_bytes().startswith(b"\x89PNG")
