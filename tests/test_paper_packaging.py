"""The wheel ships what ``vio-gym paper`` and ``vio-gym sweep paper`` read: the paper's
scenario, its claims, its level tables and its rig (the Alphasense Core calibration that
``scenarios/paper.yaml`` renders through)."""

from __future__ import annotations

import zipfile

import pytest
import yaml
from _venvs import ROOT, build_wheel, session_dir

from vio_gym.paper.claims import default_claims_path, load_claims
from vio_gym.sweep.scenario import bundled_dir


def _needed() -> list[str]:
    """Files of ``scenarios/`` the paper's commands read, as the wheel names them."""
    out = ["vio_gym/scenarios/paper.yaml", "vio_gym/scenarios/paper_claims.yaml"]
    for folder in ("levels", "rigs"):
        files = sorted((ROOT / "scenarios" / folder).glob("*.yaml"))
        assert files, folder
        out += [f"vio_gym/scenarios/{folder}/{p.name}" for p in files]
    return out


def test_the_claims_and_the_rig_are_where_the_package_looks():
    assert default_claims_path() == bundled_dir() / "paper_claims.yaml"
    assert load_claims().claims  # the bundled file parses
    assert (bundled_dir() / "rigs" / "alphasense_core.yaml").is_file()
    assert (bundled_dir() / "levels" / "paper.yaml").is_file()


@pytest.mark.slow  # builds the wheel from a copy of the tree: ~30 s
def test_the_wheel_ships_the_papers_scenario_claims_levels_and_rig(tmp_path_factory):
    names = set(zipfile.ZipFile(build_wheel(session_dir(tmp_path_factory))).namelist())
    missing = [n for n in _needed() if n not in names]
    assert not missing, f"not in the wheel: {missing}"


def test_the_papers_rig_path_reads_the_shipped_rig_from_any_folder(tmp_path, monkeypatch):
    from vio_gym.calibration import Calibration
    from vio_gym.errors import CalibrationError

    rig = "scenarios/rigs/alphasense_core.yaml"
    shipped = Calibration.from_yaml(ROOT / rig)
    monkeypatch.chdir(tmp_path)  # not the repository's root: the name finds the shipped file
    assert Calibration.from_yaml(rig) == shipped
    for other in ("scenarios/rigs/missing.yaml", "scenarios/rigs/../paper.yaml", "rigs/alphasense_core.yaml",
                  "x/scenarios/rigs/alphasense_core.yaml"):
        with pytest.raises(CalibrationError, match="file not found"):
            Calibration.from_yaml(other)
    # a file the user keeps under that name in the current folder is the one read
    own = tmp_path / rig
    own.parent.mkdir(parents=True)
    data = yaml.safe_load((ROOT / rig).read_text())
    data["cameras"][0]["intrinsics"][0] += 1.0
    own.write_text(yaml.safe_dump(data))
    assert Calibration.from_yaml(rig) != shipped
