"""``bench/bench_paper.py`` builds section ``paper`` of RESULTS.md from a results folder:
the subset statement, the claims table with the runs each verdict used, the cost table
(measured / extrapolated, against the unperturbed runs), and the figures copied and
embedded; RESULTS.md names no path of this machine."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

from tests.test_paper_cost import CPU, _record, _subset

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    sys.path.insert(0, str(ROOT / "bench"))
    spec = importlib.util.spec_from_file_location("bench_paper", ROOT / "bench" / "bench_paper.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    from vio_gym.sweep import ResultStore
    from vio_gym.sweep.scenario import scenario_summary

    sc = _subset()
    path = tmp_path_factory.mktemp("bench_paper") / "results"
    with ResultStore(path, create=True) as st:
        specs = sc.expand()
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            st.write(_record(spec))
    return path


@pytest.mark.slow  # two 3x3 figures: ~15 s at load 4
def test_the_section_states_the_subset_claims_cost_and_embeds_the_figures(folder, tmp_path):
    figures = tmp_path / "figures"
    figures.mkdir()
    (figures / "stale.png").write_bytes(b"old")  # a figure of an earlier run goes
    body, estimators = _bench().build(folder, figures, note="A test folder.")
    assert body.startswith("## The paper, reproduced (`bench/bench_paper.py`)\n\nA test folder.")
    assert "**SUBSET: this folder was swept with the filter estimator=fast protocol=oat" in body
    assert "| `openvins-ba-threshold` | not measurable here |" in body
    # 14 runs of 18 per label, every oat run done: measured; the grid not
    assert "| fast | oat | 12/12 |" in body and "| measured |" in body
    assert re.search(r"\| fast \| \*\*all\*\* \| 14/18 \|.*extrapolated \(without occlusion: not measured\) \|", body)
    # CPU per run of the oat runs against the unperturbed ones of the same system: 1.00
    assert re.search(rf"\| fast \| oat \| 12/12 \| [\d.]+ \| [\d.]+ \| {CPU:.1f} \| 1\.00 \|", body)
    assert "| slow | **all** | 0/18 |" in body
    assert sorted(p.name for p in figures.iterdir()) == ["sensitivity_all.png", "sensitivity_fast.png"]
    assert "![sensitivity_fast.png](figures/paper/sensitivity_fast.png)" in body
    assert "No occlusion grid run in this folder" in body
    assert estimators == ["gt_replay"]
    assert str(folder) not in body and not re.search(r"(?<![\w.])/(?:tmp|root|home|work|var)/", body)


def test_a_companion_folder_is_judged_with_its_own_claims(folder, tmp_path):
    import yaml

    claims = tmp_path / "companion_claims.yaml"
    claims.write_text(yaml.safe_dump({"claims": [
        {"id": "fast-stable", "section": "V", "quote": "q", "quantity": "x", "paper": "stable", "systems": ["fast"],
         "rule": {"kind": "stable", "protocol": "oat", "parameters": ["b_a"]}}]}))
    text = "\n".join(_bench().companion(folder, claims))
    assert "### Companion: `" in text and "--claims" in text
    assert "SUBSET: this folder was swept with the filter estimator=fast protocol=oat" in text
    assert re.search(r"\| `fast-stable` \| reproduced \| stable \| fast: \d+ of \d+ runs tolerated \|", text)
    assert "fast oat 12/12 runs" in text
