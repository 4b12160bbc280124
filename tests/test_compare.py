"""``vio-gym compare BASE NEW``: no false alarm when only the seeds change, ``worse`` on
the right parameters (exit 1) when the estimator is weakened, exit 2 when the folders
cannot be compared.

The runs are real (the scripted estimator on the synthetic tunnel, executed by
``execute_run`` and written to real result stores); a pool of twelve seeds is run once
and each "sweep with other seeds" is a store holding three of them.
"""

from __future__ import annotations

import random
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from vio_gym.cli import main
from vio_gym.compare import compare
from vio_gym.sweep import ResultStore, execute_run
from vio_gym.sweep.scenario import parse_scenario, scenario_summary

pytestmark = pytest.mark.slow  # a pool of 156 runs, 40 stores: ~35 s CPU (~3 min wall at load 15)

SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"
CONFIG = {"max_rotation_deg": 0.7, "max_accel_bias": 0.25, "position_noise": 0.01}
OPTIONS = {"duration": 2.0, "imu_noise": False, "imu_bias": False}


def scenario(seeds, config=CONFIG, rule=None):
    return parse_scenario({
        "name": "gate",
        "sequences": [{"id": "synthetic/tunnel", "options": OPTIONS}],
        "estimators": [{"name": SCRIPTED, "label": "scripted", "config": config}],
        "seeds": list(seeds),
        "failure_rule": rule or {"lost_timeout": 1.0},
        "levels": "paper",
        "protocols": {"oat": {"kind": "oat", "parameters": {
            "R_IC": {"levels": [-1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2]},
            "b_a": {"levels": [-0.8, -0.4, 0.0, 0.4, 0.8]}}}},
    }, allow_import=True)


def run_store(out: Path, sc, records: dict | None = None) -> Path:
    """A results folder of scenario ``sc``: runs taken from ``records`` or executed here."""
    specs = sc.expand()
    with ResultStore(out, create=True) as store:
        store.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            rec = records[spec.run_id] if records is not None else execute_run(spec)
            store.write(rec)
    return out


@pytest.fixture(scope="module")
def pool(tmp_path_factory):
    """Every run at twelve seeds, once (13 points x 12 seeds)."""
    sc = scenario(range(12))
    records = {}
    for spec in sc.expand():
        records[spec.run_id] = execute_run(spec)
    return records


def test_the_same_sweep_with_other_seeds_never_raises_an_alarm_20_times(pool, tmp_path):
    rng = random.Random(17)
    alarms_without_tolerance = 0
    for k in range(20):
        seeds = rng.sample(range(12), 12)
        base = run_store(tmp_path / f"base{k}", scenario(sorted(seeds[:6])), pool)
        new = run_store(tmp_path / f"new{k}", scenario(sorted(seeds[6:])), pool)
        report = compare(base, new)
        (c,) = report.comparisons
        assert c.pairing == "other seeds (the seed is the unit)"
        # 6 seeds against 6 can reach alpha = 0.01 even after Holm over the 4 tests: the test has power
        assert c.overall.accuracy.min_p * (len(c.groups) + 1) < 0.01
        # never worse or better; "same" where the seeds show it, else "inconclusive" (exit 3)
        assert report.verdict in ("same", "inconclusive") and report.exit_code != 1, \
            (seeds, [(g.title, g.why) for g in c.groups])
        assert {g.verdict for g in c.groups} <= {"same", "inconclusive"}
        assert not any(g.new_failures or g.fixed for g in c.groups)  # the scripted boundaries do not move
        strict = compare(base, new, tolerance=0.0)
        alarms_without_tolerance += strict.verdict in ("worse", "better")
    # without the tolerance only the tests' family-wise alpha = 0.01 guards: a calibrated test
    # raises few alarms (binomial(20, 0.01): P(more than 2) < 0.1 %)
    assert alarms_without_tolerance <= 2
    assert main(["compare", str(base), str(new)]) in (0, 3)


def test_a_tighter_boundary_is_worse_on_that_parameter_only(pool, tmp_path, capsys):
    seeds = [0, 1, 2, 3, 4]
    base = run_store(tmp_path / "base", scenario(seeds), pool)
    weak = run_store(tmp_path / "weak", scenario(seeds, dict(CONFIG, max_rotation_deg=0.3)))
    report = compare(base, weak)
    (c,) = report.comparisons
    assert c.pairing == "seed"
    verdicts = {g.group: g.verdict for g in c.groups}
    assert verdicts == {"baseline": "same", "oat/R_IC": "worse", "oat/b_a": "same"}
    (r,) = [g for g in c.groups if g.group == "oat/R_IC"]
    assert len(r.new_failures) == 10 and not r.fixed  # +-0.4 deg x 5 seeds now lost
    assert {(s.side, s.base_failing, s.new_failing, s.moved) for s in r.shifts} == {
        ("below", -0.8, -0.4, "inward"), ("above", 0.8, 0.4, "inward")}
    junit = tmp_path / "gate.xml"
    assert main(["compare", str(base), str(weak), "--junit", str(junit), "--json", str(tmp_path / "c.json")]) == 1
    out = capsys.readouterr().out
    assert "**Verdict: WORSE** (exit code 1" in out and "new failure, camera-IMU rotation error" in out
    suite = ET.parse(junit).getroot().find("testsuite")
    failed = {case.get("name") for case in suite.iter("testcase") if case.find("failure") is not None}
    assert failed == {"camera-IMU rotation error Δθ_RIC", "overall"}
    # and the other way round it is a fix, not a regression
    assert compare(weak, base).verdict == "better"


def test_a_noisier_estimator_is_worse_by_its_errors(pool, tmp_path):
    seeds = [0, 1, 2]
    base = run_store(tmp_path / "base", scenario(seeds), pool)
    noisy = run_store(tmp_path / "noisy", scenario(seeds, dict(CONFIG, position_noise=0.03)))
    report = compare(base, noisy)
    (c,) = report.comparisons
    assert c.overall.verdict == "worse" and c.overall.accuracy.median_ratio > 2.5
    assert c.overall.accuracy.ci[0] > 1.1  # the bootstrap interval of the median ratio clears the tolerance
    assert report.exit_code == 1


def test_folders_that_cannot_be_compared_exit_2_saying_why(pool, tmp_path, capsys):
    base = run_store(tmp_path / "base", scenario([0]), pool)
    other_rule = run_store(tmp_path / "rule", scenario([0], rule={"lost_timeout": 2.0}))
    assert main(["compare", str(base), str(other_rule)]) == 2
    err = capsys.readouterr().err
    assert "not comparable" in err and "lost_timeout: 1.0 in BASE, 2.0 in NEW" in err
    assert main(["compare", str(base), str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    other = parse_scenario({
        "name": "gate", "sequences": [{"id": "synthetic/tunnel", "options": dict(OPTIONS, duration=1.5)}],
        "estimators": [{"name": SCRIPTED, "label": "scripted", "config": CONFIG}], "seeds": [0],
        "levels": "paper", "protocols": {"oat": {"kind": "oat", "parameters": {"R_IC": {"levels": [0.0]}}}},
    }, allow_import=True)
    elsewhere = run_store(tmp_path / "elsewhere", other)
    assert main(["compare", str(base), str(elsewhere)]) == 2
    assert "no run of NEW" in capsys.readouterr().err
    assert main(["compare", str(base), str(base), "--label", "nope"]) == 2
    assert "--base-label" in capsys.readouterr().err


def test_harness_errors_are_never_paired(pool, tmp_path):
    from dataclasses import replace

    seeds = [0, 1, 2]
    sc = scenario(seeds)
    broken = dict(pool)
    victim = next(s for s in sc.expand() if s.tags.get("parameter") == "R_IC" and s.tags.get("level") == 0.4)
    broken[victim.run_id] = replace(pool[victim.run_id], status="error", reason="killed: by SIGKILL from outside",
                                    metrics={}, trajectory=None, ground_truth=None)
    base = run_store(tmp_path / "base", sc, pool)
    new = run_store(tmp_path / "new", sc, broken)
    (c,) = compare(base, new).comparisons
    assert c.errors_new == 1 and c.unpaired_base == 1
    assert c.verdict == "same"
