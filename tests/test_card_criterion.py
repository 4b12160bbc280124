"""One meaning of "tolerated": the report's thresholds table and the card agree on every
parameter; a worse estimator judged against the better one's nominal tolerates nothing
the better one fails with smaller errors; card statements say only what was swept.

A small sweep of real scripted runs (the truth replayed with seeded noise; lost past a
rotation error of 0.7°) written to real result stores; at c_p = ±20 px the runs track
with a larger error (their penalised RMSE scaled before storing, as a front-end that
keeps tracking on a shifted principal point would), the case where "tolerated" by the
failure rule alone and by the card's criterion differ.
"""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest

from vio_gym.card import build_cards
from vio_gym.card.build import reference_rows
from vio_gym.cli import main
from vio_gym.metrics.tolerance import Criterion
from vio_gym.sweep import ResultStore, execute_run
from vio_gym.sweep.scenario import parse_scenario, scenario_summary

pytestmark = pytest.mark.slow  # 2 x 26 scripted runs, a report and cards: ~20 s CPU

SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"


def scenario(noise: float):
    return parse_scenario({
        "name": "criterion",
        "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0, "imu_noise": False, "imu_bias": False}}],
        "estimators": [{"name": SCRIPTED, "label": "scripted",
                        "config": {"max_rotation_deg": 0.7, "position_noise": noise}}],
        "seeds": [0, 1], "failure_rule": {"lost_timeout": 1.0}, "baseline": True, "levels": "paper",
        "protocols": {
            "oat": {"kind": "oat", "parameters": {"R_IC": {"levels": [-0.8, -0.4, 0.0, 0.4, 0.8]},
                                                  "c_p": {"levels": [-20, 0, 20]}}},
            "occlusion": {"kind": "grid", "table": "occlusion", "axes": {"rate": [30], "dynamics": [1]}},
        },
    }, allow_import=True)


def folder(path: Path, noise: float, c_p_scale: float, occlusion_scale: float = 1.0) -> Path:
    sc = scenario(noise)

    def edit(rec):
        tags = rec.spec.tags
        scale = c_p_scale if tags.get("parameter") == "c_p" and tags.get("level") != 0 else (
            occlusion_scale if tags.get("protocol") == "occlusion" else 1.0)
        if scale == 1.0:
            return rec
        m = dict(rec.metrics)
        m["penalised_rmse"] = scale * m["penalised_rmse"]
        return replace(rec, metrics=m)

    specs = sc.expand()
    with ResultStore(path, create=True) as st:
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            st.write(edit(execute_run(spec)))
    return path


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("criterion")
    # better: nominal ~0.01 m, 3 x that at c_p +-20 px (not tolerated); worse: 5 x the
    # better's nominal everywhere, 1.5 x its own at c_p +-20 px (tolerated by its own nominal)
    better = folder(tmp / "better", 0.01, 3.0, occlusion_scale=10.0)
    worse = folder(tmp / "worse", 0.05, 1.5)
    return better, worse


def read_card(results: Path, out: Path, *extra: str) -> dict:
    assert main(["card", str(results), "--out", str(out), *extra]) == 0
    (path,) = sorted(out.glob("*.json"))
    return json.loads(path.read_text())


def test_the_report_thresholds_table_and_the_card_agree_on_every_parameter(sweeps, tmp_path):
    better = sweeps[0]
    assert main(["report", str(better), "--to", str(tmp_path / "report")]) == 0
    with open(tmp_path / "report" / "thresholds_oat.csv", newline="") as fh:
        table = {r["parameter"]: r for r in csv.DictReader(fh)}
    card = read_card(better, tmp_path / "cards")
    assert sorted(table) == sorted(p["parameter"] for p in card["parameters"]) == ["R_IC", "c_p"]

    def num(x: str):
        return None if x in ("", "None") else float(x)

    for p in card["parameters"]:
        row = table[p["parameter"]]
        assert num(row["threshold_low"]) == p["below"]["failing"], p["parameter"]
        assert num(row["threshold_high"]) == p["above"]["failing"], p["parameter"]
    # the case that used to differ: c_p +-20 px tracks with 3 x the nominal error -- not
    # tolerated by the card, and no longer "tolerated" by the report's table either
    cp = next(p for p in card["parameters"] if p["parameter"] == "c_p")
    assert (cp["below"]["failing"], cp["above"]["failing"]) == (-20.0, 20.0)
    assert table["c_p"]["failed"] == "4"
    page = (tmp_path / "report" / "index.html").read_text()
    assert "penalised RMSE ≤ 2 × the folder&#x27;s own unperturbed run" in page or \
        "penalised RMSE ≤ 2 × the folder's own unperturbed run" in page  # the page states its criterion


def _errors(card: dict, parameter: str) -> dict[float, tuple[bool, float]]:
    """level -> (tolerated at every seed, median penalised RMSE) of a card's evidence."""
    (p,) = [p for p in card["parameters"] if p["parameter"] == parameter]
    return {lv["level"]: (lv["passed"] == lv["runs"], lv["median_rmse"]) for lv in p["levels"]}


def test_a_worse_estimator_cannot_look_more_robust(sweeps, tmp_path):
    better, worse = sweeps
    good = read_card(better, tmp_path / "good")
    own = read_card(worse, tmp_path / "own")  # the worse one judged by its own nominal: the defect
    ref = read_card(worse, tmp_path / "ref", "--reference", str(better))
    assert "scripted's in" in ref["criterion"]["text"] and str(better) in ref["criterion"]["text"]

    def fooled(card: dict) -> list[tuple[str, float]]:
        """Levels the card tolerates where the better estimator fails with a smaller error."""
        out = []
        for par in ("R_IC", "c_p"):
            g, w = _errors(good, par), _errors(card, par)
            out += [(par, lv) for lv, (ok, err) in w.items() if ok and not g[lv][0] and g[lv][1] < err]
        return out

    assert sorted(fooled(own)) == [("c_p", -20.0), ("c_p", 20.0)]  # reproduced: 1.5 x its own nominal
    assert fooled(ref) == []
    # by its absolute error, too: one bound in metres for both
    abs_good = read_card(better, tmp_path / "abs-good", "--max-error", "0.02")
    abs_worse = read_card(worse, tmp_path / "abs-worse", "--max-error", "0.02")
    assert abs_good["criterion"]["max_error"] == 0.02 and "absolute criterion" in abs_worse["criterion"]["text"]
    good = abs_good
    assert fooled(abs_worse) == []
    # and the comparison judges both by BASE's nominal: the worse one is worse
    assert main(["compare", str(better), str(worse)]) == 1


def test_reference_options_fail_in_one_line(sweeps, tmp_path, capsys):
    better, worse = sweeps
    assert main(["card", str(worse), "--out", str(tmp_path / "c"), "--reference", str(better),
                 "--reference-label", "nope"]) == 2
    err = capsys.readouterr().err
    assert "--reference-label" in err and "scripted" in err and len(err.strip().splitlines()) == 1
    assert main(["card", str(worse), "--out", str(tmp_path / "c"), "--max-error", "-1"]) == 2
    assert "--max-error" in capsys.readouterr().err
    assert reference_rows(better)[0]["label"] == "scripted"


def test_statements_say_only_what_was_swept_and_name_each_run_once(sweeps):
    better = sweeps[0]
    with ResultStore(better) as st:
        (card,) = build_cards(st, criterion=Criterion())
    by = {s.anchor: s for s in card.statements}
    env = by["envelope-occlusion"]
    # 30 % at d = 1 only, and not tolerated there (10 x the nominal error): no "keep below 30 %
    # at every swept d", which would claim d values never swept and a level never seen tolerated
    assert "at every swept" not in env.text and "keep" not in env.text.lower()
    assert "no tolerated level is known at d = 1 (the only d swept)" in env.text
    assert "30 %, the smallest level swept; nothing smaller was swept" in env.text
    for s in card.statements:
        assert len(s.run_ids) == len(set(s.run_ids)), s.text  # the nominal runs end both sides: once
    r_ic = by["param-oat-R_IC"]
    assert "to within -0.4° / +0.4° (fails at -0.8° / +0.8°)" in r_ic.text
