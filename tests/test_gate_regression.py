"""The regression gate cannot be fooled by a regression confined to one parameter.

``scenarios/gate.yaml`` as it is (its seeds, protocols and levels), with the scripted
estimator on 2 s of the synthetic tunnel instead of msckf: its rotation tolerance drops
from 1.0° to 0.5°, so the runs at R_IC = ±0.8° that passed are now lost. With the gate's
five seeds that is 10 new failures against 0 fixed and the gate says ``worse`` on R_IC
(exit 1, JUnit failing R_IC); a fresh rerun is ``same`` (exit 0); the same regression
seen with three seeds (the old gate) is ``inconclusive`` (exit 3) and names the number
of seeds that would decide it -- never ``same``.

Every run is real: executed by ``execute_run`` and written to real result stores.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from vio_gym.cli import main
from vio_gym.compare import compare
from vio_gym.sweep import ResultStore, execute_run
from vio_gym.sweep.scenario import parse_scenario, scenario_summary

pytestmark = pytest.mark.slow  # 3 x 65 scripted runs: ~30 s CPU

ROOT = Path(__file__).resolve().parents[1]
SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"
R_IC = "camera-IMU rotation error Δθ_RIC"


def gate(max_rotation_deg: float, seeds: list[int] | None = None):
    data = yaml.safe_load((ROOT / "scenarios" / "gate.yaml").read_text())
    data["sequences"] = [{"id": "synthetic/tunnel", "options": {"duration": 2.0, "imu_noise": False,
                                                               "imu_bias": False}}]
    data["estimators"] = [{"name": SCRIPTED, "label": "scripted",
                           "config": {"max_rotation_deg": max_rotation_deg, "position_noise": 0.01}}]
    data["failure_rule"] = {"lost_timeout": 1.0}
    data["levels"] = str(ROOT / "scenarios" / "levels" / "paper.yaml")
    if seeds is not None:
        data["seeds"] = seeds
    return parse_scenario(data, allow_import=True)


def store(out: Path, sc, records: dict | None = None) -> Path:
    specs = sc.expand()
    with ResultStore(out, create=True) as st:
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            st.write(records[spec.run_id] if records is not None else execute_run(spec))
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gate")
    assert list(gate(1.0).seeds) == [0, 1, 2, 3, 4]  # the gate as committed
    base_records = {s.run_id: execute_run(s) for s in gate(1.0).expand()}
    weak_records = {s.run_id: execute_run(s) for s in gate(0.5).expand()}
    return {
        "base": store(tmp / "base", gate(1.0), base_records),
        "rerun": store(tmp / "rerun", gate(1.0)),  # executed again, from scratch
        "weak": store(tmp / "weak", gate(0.5), weak_records),
        "base3": store(tmp / "base3", gate(1.0, [0, 1, 2]), base_records),
        "weak3": store(tmp / "weak3", gate(0.5, [0, 1, 2]), weak_records),
    }


def test_a_regression_on_one_parameter_is_worse_on_it_exit_1(folders, tmp_path, capsys):
    report = compare(folders["base"], folders["weak"])
    (c,) = report.comparisons
    by = {g.title: g for g in c.groups}
    r = by[R_IC]
    assert r.verdict == "worse" and len(r.new_failures) == 10 and not r.fixed  # +-0.8 deg x 5 seeds
    assert "10 new failures against 0 fixed" in r.why and r.p_worse < 0.01
    assert {g.verdict for t, g in by.items() if t != R_IC} <= {"same", "inconclusive"}
    assert report.verdict == "worse" and report.exit_code == 1
    junit = tmp_path / "gate.xml"
    assert main(["compare", str(folders["base"]), str(folders["weak"]), "--junit", str(junit)]) == 1
    assert "**Verdict: WORSE** (exit code 1" in capsys.readouterr().out
    suite = ET.parse(junit).getroot().find("testsuite")
    failed = {case.get("name") for case in suite.iter("testcase") if case.find("failure") is not None}
    assert failed == {R_IC, "overall"}


def test_the_unperturbed_run_enters_the_pooled_test_once_per_seed(folders):
    (c,) = compare(folders["base"], folders["weak"]).comparisons
    # f x1, c_p 0 px and R_IC 0 deg are the unperturbed run again (b_a x = 0 is 0.1 m/s^2: not)
    copies = [d for d in c.cells if d.unperturbed and d.group != "baseline"]
    assert sorted({d.group for d in copies}) == ["oat/R_IC", "oat/c_p", "oat/f"] and len(copies) == 15
    assert not any(d.unperturbed for d in c.cells if d.group == "oat/b_a")
    assert c.copies == 15 and c.overall.pairs == len(c.cells) - 15


def test_a_fresh_rerun_is_the_same_exit_0(folders, capsys):
    report = compare(folders["base"], folders["rerun"])
    assert report.verdict == "same" and report.exit_code == 0
    assert {g.verdict for g in report.comparisons[0].groups} == {"same"}
    assert main(["compare", str(folders["base"]), str(folders["rerun"])]) == 0
    assert "**Verdict: same** (exit code 0" in capsys.readouterr().out


def test_three_seeds_cannot_tell_and_say_so_never_same(folders, capsys):
    for alpha in (0.01, 0.05):
        report = compare(folders["base3"], folders["weak3"], alpha=alpha)
        (c,) = report.comparisons
        (r,) = [g for g in c.groups if g.title == R_IC]
        assert len(r.new_failures) == 6 and not r.fixed  # the same regression, 6 of 6 runs at +-0.8 deg
        assert r.verdict == "inconclusive" and report.exit_code == 3, (alpha, r.why)
        # 2 new failures per seed; 2^-10 x 7 tests < 0.01 needs 10: five seeds decide it
        if alpha == 0.01:
            assert "`worse` by the failure count with about 5 seeds failing like these (now 3" in r.decide
        assert "`same` is out of reach" in r.decide
    assert main(["compare", str(folders["base3"]), str(folders["weak3"])]) == 3
    out = capsys.readouterr().out
    assert "**Verdict: INCONCLUSIVE** (exit code 3" in out and "### What would decide" in out
