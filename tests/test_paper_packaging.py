"""The wheel ships what ``vio-gym paper`` and ``vio-gym sweep paper`` read: the paper's
scenario, its claims, its level tables and its rig (the Alphasense Core calibration that
``scenarios/paper.yaml`` renders through)."""

from __future__ import annotations

import zipfile

import pytest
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
