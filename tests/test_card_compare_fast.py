"""Cards and comparisons in the fast loop: a few real scripted runs (in this process,
written to real result stores), judged, carded and compared.

The long checks (the paper's levels, threshold searches, 20 seed reshuffles) are in
``test_card_scripted.py`` and ``test_compare.py`` (slow)."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import replace

import pytest

from vio_gym.card import build_cards, judge, to_json, write_cards
from vio_gym.cli import main
from vio_gym.compare import compare, to_junit
from vio_gym.sweep import ResultStore, execute_run
from vio_gym.sweep.scenario import parse_scenario, scenario_summary

SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"


def scenario(config, seeds=(0, 1)):
    return parse_scenario({
        "name": "tiny",
        "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0, "imu_noise": False, "imu_bias": False}}],
        "estimators": [{"name": SCRIPTED, "label": "scripted", "config": config}],
        "seeds": list(seeds), "failure_rule": {"lost_timeout": 1.0}, "levels": "paper",
        "protocols": {
            "oat": {"kind": "oat", "parameters": {"R_IC": {"levels": [-0.8, 0.0, 0.4, 0.8]}}},
            "occ": {"kind": "grid", "table": "occlusion", "axes": {"rate": [10, 50], "dynamics": [1]}},
        },
    }, allow_import=True)


def store_of(path, sc, edit=None):
    specs = sc.expand()
    with ResultStore(path, create=True) as st:
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            rec = execute_run(spec)
            st.write(edit(rec) if edit else rec)
    return path


BASE = {"max_rotation_deg": 0.7, "position_noise": 0.01}


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiny")

    def harness_error_at_the_unperturbed_seed_1(rec):
        if rec.spec.tags.get("protocol") == "baseline" and rec.spec.seed == 1:
            return replace(rec, status="error", reason="killed: by SIGKILL from outside the run", metrics={},
                           trajectory=None, ground_truth=None)
        return rec

    base = store_of(tmp / "base", scenario(BASE), harness_error_at_the_unperturbed_seed_1)
    tight = store_of(tmp / "tight", scenario(dict(BASE, max_rotation_deg=0.3)))
    noisy = store_of(tmp / "noisy", scenario(dict(BASE, position_noise=0.03)))
    return base, tight, noisy


def test_card_of_a_few_runs(folders, tmp_path):
    base = folders[0]
    with ResultStore(base) as st:
        (card,) = build_cards(st)
    assert card.harness_errors == 1  # counted, and out of everything else
    assert [s.n for s in card.nominal] == [1, 1, 1, 1]  # the errored unperturbed run is not a nominal
    (r,) = card.parameters
    assert (r.below.tolerated, r.below.failing, r.above.tolerated, r.above.failing) == (0.0, -0.8, 0.4, 0.8)
    assert r.kind == "calibration" and r.axis.unit == "°"
    (env,) = card.envelopes
    assert env.along.label == "occlusion rate p [%]"
    assert [(row.value, row.tracks_up_to, row.first_failing) for row in env.rows] == [(1, 50, None)]
    assert dict((m, n) for m, n, _ in card.failure_modes) == {"lost": 4}  # +-0.8 deg x 2 seeds
    texts = [s.text for s in card.statements]
    assert texts[1] == ("Calibrate camera-IMU rotation (Δθ_RIC) to within +0.4° above nominal (fails at +0.8°); "
                        "below: the nearest swept level, -0.8°, already fails.")
    doc = to_json(card)
    json.dumps(doc, allow_nan=False)  # strict JSON: no NaN
    written = write_cards([card], tmp_path / "cards")
    assert written[0].name == "scripted--synthetic_tunnel.md"
    assert (tmp_path / "cards" / "index.html").read_text().count("<li>") >= len(texts)


def test_judge_holds_each_run_to_its_bound():
    ok = {"run_id": "a", "status": "ok", "penalised_rmse": 0.03, "seed": 0, "sequence": "s"}
    assert judge(ok, 0.04).passed and not judge(ok, 0.02).passed
    assert judge(ok, 0.02).why == "penalised RMSE 0.03 m > bound 0.02 m"
    assert judge({**ok, "silent_divergence": True}, 1.0).why == "silent divergence"
    lost = {**ok, "status": "failed", "reason": "lost: no valid pose since t=0.5 s", "failure_time": 1.5}
    assert judge(lost, 1.0).why == "lost at 1.50 s"
    # the time an init timeout fired is no event (on EuRoC it is a Unix time): not printed
    never = {**ok, "status": "failed", "reason": "init_timeout: no valid pose within 3 s of the start",
             "failure_time": 1403715276.26}
    assert judge(never, 1.0).why == "never initialised"
    crash = {**ok, "status": "failed", "reason": "crashed: killed by SIGSEGV", "penalised_rmse": None}
    assert judge(crash, 1.0).why == "crash" and math.isnan(judge(crash, 1.0).value)


def test_compare_of_a_few_runs(folders, tmp_path, capsys):
    base, tight, noisy = folders
    report = compare(base, tight)
    (c,) = report.comparisons
    assert c.pairing == "seed" and c.errors_base == 1 and c.unpaired_new == 1
    (r,) = [g for g in c.groups if g.group == "oat/R_IC"]
    assert len(r.new_failures) == 2 and not r.fixed  # +0.4 deg, seeds 0 and 1
    assert {(s.side, s.moved) for s in r.shifts} == {("below", "none"), ("above", "inward")}
    # two discordant pairs can neither make a sign test reject nor show the absence of a
    # change: "inconclusive" (exit 3), never "same", and it says how many seeds would decide
    assert r.verdict == "inconclusive" and "2 new failures, 0 fixed" in r.why and report.exit_code == 3
    assert "`worse` by the failure count with about " in r.decide and "seeds failing like these (now 2" in r.decide
    assert c.verdict == "inconclusive" and "camera-IMU rotation error" in c.overall.decide
    root = ET.fromstring(to_junit(report).split("?>", 1)[1])
    assert root.tag == "testsuites" and len(list(root.iter("testcase"))) == len(c.groups) + 1
    skipped = [case.get("name") for case in root.iter("testcase") if case.find("skipped") is not None]
    assert "camera-IMU rotation error Δθ_RIC" in skipped and not list(root.iter("failure"))
    assert main(["compare", str(base), str(noisy), "--json", str(tmp_path / "c.json"),
                 "--junit", str(tmp_path / "c.xml")]) == 1  # three times the error at every point
    out = capsys.readouterr().out
    assert "**Verdict: WORSE** (exit code 1: regression beyond tolerance)" in out
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["format"] == "vio_gym-compare/1" and doc["exit_code"] == 1
    assert doc["comparisons"][0]["overall"]["accuracy"]["median_ratio"] > 2.5
    failed = [case.get("name") for case in ET.parse(tmp_path / "c.xml").iter("testcase")
              if case.find("failure") is not None]
    assert "overall" in failed
    assert main(["compare", str(base), str(base)]) == 0
    assert main(["compare", str(base), str(tight), "--alpha", "2"]) == 2
    assert "--alpha" in capsys.readouterr().err
    for bad in ("-1", "nan", "0.5", "inf"):  # a factor below 1 or not finite: one line, exit 2
        assert main(["compare", str(base), str(tight), "--factor", bad]) == 2
        err = capsys.readouterr().err
        assert "--factor" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert main(["compare", str(base), str(tight), "--max-error", "nan"]) == 2
    assert "--max-error" in capsys.readouterr().err


def test_one_sequence_id_with_two_option_sets_gives_two_cards(tmp_path):
    sc = parse_scenario({
        "name": "two", "sequences": [{"id": "synthetic/tunnel", "options": {"duration": d, "imu_noise": False,
                                                                            "imu_bias": False}} for d in (2.0, 1.5)],
        "estimators": [{"name": SCRIPTED, "label": "scripted", "config": BASE}], "seeds": [0], "levels": "paper",
        "protocols": {"oat": {"kind": "oat", "parameters": {"R_IC": {"levels": [0.0, 0.8]}}}},
    }, allow_import=True)
    store_of(tmp_path / "r", sc)
    with ResultStore(tmp_path / "r") as st:
        cards = build_cards(st)
        pooled = build_cards(st, pooled=True)
    assert sorted(c.sequences[0] for c in cards) == [
        "synthetic/tunnel (duration=1.5, imu_bias=False, imu_noise=False)",
        "synthetic/tunnel (duration=2.0, imu_bias=False, imu_noise=False)"]
    assert all(c.reproduce["sequences"][0]["id"] == "synthetic/tunnel" for c in cards)
    (p,) = pooled
    assert p.pooled and len(p.sequences) == 2 and p.parameters[0].above.failing == 0.8


def test_envelope_says_why_a_tracking_run_is_not_tolerated(tmp_path):
    """A run that tracks to the end with ten times its nominal error is not tolerated: the
    envelope says so (never "fails" without the reason a reader can check on the heatmap)."""
    sc = parse_scenario({
        "name": "env", "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0, "imu_noise": False,
                                                                              "imu_bias": False}}],
        "estimators": [{"name": SCRIPTED, "label": "scripted", "config": BASE}], "seeds": [0],
        "failure_rule": {"lost_timeout": 1.0}, "levels": "paper",
        "protocols": {"occ": {"kind": "grid", "table": "occlusion", "axes": {"rate": [10, 50], "dynamics": [1]}}},
    }, allow_import=True)

    def ten_times_worse_at_50(rec):
        if rec.spec.tags.get("axes", {}).get("rate") == 50:
            m = dict(rec.metrics)
            m["penalised_rmse"] = 10 * m["penalised_rmse"]
            return replace(rec, metrics=m)
        return rec

    with ResultStore(store_of(tmp_path / "env", sc, ten_times_worse_at_50)) as st:
        (card,) = build_cards(st)
    (env,) = card.envelopes
    (row,) = env.rows
    assert (row.tracks_up_to, row.first_failing) == (10, 50)
    (why,) = row.why
    assert why.startswith("penalised RMSE ") and "> bound" in why
    md = (write_cards([card], tmp_path / "cards")[0]).read_text()
    assert "| tolerated up to | first not tolerated | why not |" in md and why in md
