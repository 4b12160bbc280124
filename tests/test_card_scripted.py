"""The robustness card on an estimator whose boundaries are known by construction.

``ScriptedReplay`` loses track past |Δθ_RIC| > 0.7° and |b_a| > 0.25 m/s². A sweep of
the paper's levels (R_IC every 0.4° to ±2°, b_a = 0.1·10^x m/s² with x every 0.4 to ±2)
must give tolerated intervals whose brackets contain those boundaries and are one level
step wide; ``search threshold`` runs stored in the same folder must sharpen them to the
search's ``tol``. Everything runs through the command line, as a user would.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from vio_gym.cli import main

pytestmark = pytest.mark.slow  # a 69-run sweep and two threshold searches: ~15 s CPU, ~60 s wall at load 15

SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"
CONFIG = {"max_rotation_deg": 0.7, "max_accel_bias": 0.25, "position_noise": 0.005}
OPTIONS = {"duration": 2.0, "imu_noise": False, "imu_bias": False}
X_BOUNDARY = math.log10(0.25 / 0.1)  # |b_a| = 0.1 * 10^x = 0.25 m/s^2


def scenario(tmp: Path) -> Path:
    data = {
        "name": "scripted-card",
        "sequences": [{"id": "synthetic/tunnel", "options": OPTIONS}],
        "estimators": [{"name": SCRIPTED, "label": "scripted", "config": CONFIG}],
        "seeds": [0, 1, 2],
        "failure_rule": {"lost_timeout": 1.0},
        "timeout": 120,
        "baseline": True,
        "levels": "paper",
        "protocols": {"oat": {"kind": "oat", "parameters": {"R_IC": {}, "b_a": {}}}},
    }
    path = tmp / "scripted.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("card")
    out = tmp / "results"
    assert main(["sweep", str(scenario(tmp)), "--out", str(out), "--allow-import", "--quiet"]) == 0
    return out


def card_json(results: Path, *extra: str) -> dict:
    out = results / "cards-test"
    assert main(["card", str(results), "--out", str(out), *extra]) == 0
    (path,) = sorted(out.glob("*.json"))
    return json.loads(path.read_text())


def param(card: dict, name: str) -> dict:
    (p,) = [p for p in card["parameters"] if p["parameter"] == name]
    return p


def test_oat_intervals_contain_the_true_boundaries_one_level_step_wide(results):
    card = card_json(results)
    assert card["format"] == "vio_gym-card/1" and card["label"] == "scripted"
    r = param(card, "R_IC")
    assert r["nominal"] == 0.0 and not r["nominal_failed"]
    for side, boundary in (("below", -0.7), ("above", 0.7)):
        s = r[side]
        assert s["source"] == "oat levels" and s["reached"]
        lo, hi = sorted((s["tolerated"], s["failing"]))
        assert lo < boundary < hi, (side, s)
        assert s["width"] == pytest.approx(0.4)  # one step of the paper's R_IC levels
        assert s["seeds"] == [0, 1, 2]
    b = param(card, "b_a")
    above = b["above"]
    assert (above["tolerated"], above["failing"]) == (0.0, 0.4)  # x: 0.1 m/s^2 passes, 0.2512 fails
    assert above["tolerated"] < X_BOUNDARY < above["failing"] and above["width"] == pytest.approx(0.4)
    assert not b["below"]["reached"] and b["below"]["swept_to"] == -2.0  # smaller biases never fail


def test_statements_read_the_numbers_off_the_intervals(results):
    card = card_json(results)
    text = {s["anchor"]: s["text"] for s in card["statements"]}
    assert "Calibrate camera-IMU rotation (Δθ_RIC) to within -0.4° / +0.4° (fails at -0.8° / +0.8°)" \
        in text["param-oat-R_IC"]
    assert "at or below 0.1 m/s² (fails from 0.2512 m/s²)" in text["param-oat-b_a"]
    assert "no failure down to 0.001 m/s²" in text["param-oat-b_a"]
    assert text["nominal"].startswith("Unperturbed: ATE ")
    md = (results / "cards-test" / "scripted--synthetic_tunnel.md").read_text()
    assert '<a id="param-oat-R_IC"></a>' in md and "(#param-oat-R_IC)" in md  # each statement links its evidence
    assert "lost" in {m[0] for m in card["failure_modes"]}
    html = (results / "cards-test" / "scripted--synthetic_tunnel.html").read_text()
    assert "id='param-oat-b_a'" in html and "href='#param-oat-b_a'" in html


def test_card_names_what_reproduces_it(results):
    card = card_json(results)
    rep = card["reproduce"]
    assert rep["estimator"] == {"name": SCRIPTED, "config": CONFIG, "label": "scripted"}
    assert rep["sequences"] == [{"id": "synthetic/tunnel", "options": OPTIONS}]
    assert rep["seeds"] == [0, 1, 2] and rep["failure_rule"] == {"lost_timeout": 1.0}
    assert rep["versions"]["vio_gym"] and rep["versions"]["estimator"] == ["unversioned"]
    assert any(c.startswith("vio-gym sweep ") and "scenario.yaml" in c for c in rep["commands"])


def test_a_threshold_search_in_the_same_folder_sharpens_the_brackets_to_its_tol(results):
    common = ["--estimator", SCRIPTED, "--allow-import", "--config", json.dumps(CONFIG), "--seeds", "3",
              "-o", "duration=2.0", "-o", "imu_noise=false", "-o", "imu_bias=false", "--out",
              str(results / "search")]
    assert main(["search", "threshold", "--axis", "ExtrinsicRotationError.angle", "--fixed", "axis=seed",
                 "--fixed", "mode=rig", "--limit", "2", "--tol", "0.01", *common]) == 0
    assert main(["search", "threshold", "--axis", "ImuBias.x", "--fixed", "sensor=accel", "--fixed", "nominal=0.1",
                 "--fixed", "axis=seed", "--limit", "2", "--tol", "0.005", *common]) == 0
    card = card_json(results)
    above = param(card, "R_IC")["above"]
    assert above["source"] == "search threshold"
    assert above["tolerated"] < 0.7 < above["failing"] and above["width"] <= 0.01
    assert above["seeds"] == [0, 1, 2]
    assert param(card, "R_IC")["below"]["source"] == "oat levels"  # the search walked up only
    ba = param(card, "b_a")["above"]
    assert ba["source"] == "search threshold"
    assert ba["tolerated"] < X_BOUNDARY < ba["failing"] and ba["width"] <= 0.005
    text = {s["anchor"]: s["text"] for s in card["statements"]}
    assert "sharpened by a threshold search" in text["param-oat-R_IC"]


def test_a_search_of_another_estimator_config_is_not_used(results, tmp_path):
    other = dict(CONFIG, max_rotation_deg=0.3)
    search = tmp_path / "other-search"
    assert main(["search", "threshold", "--estimator", SCRIPTED, "--allow-import", "--config", json.dumps(other),
                 "-o", "duration=2.0", "-o", "imu_noise=false", "-o", "imu_bias=false", "--axis",
                 "ExtrinsicRotationError.angle", "--fixed", "axis=seed", "--fixed", "mode=rig", "--limit", "2",
                 "--tol", "0.05", "--out", str(search)]) == 0
    out = tmp_path / "cards"
    assert main(["card", str(results), "--out", str(out), "--search", str(search)]) == 0
    (path,) = out.glob("*.json")
    r = param(json.loads(path.read_text()), "R_IC")
    # the in-folder search (if the test above ran) or the OAT levels, never the 0.3 deg estimator's
    assert r["above"]["tolerated"] < 0.7 < r["above"]["failing"]


def test_card_errors_name_the_option(results, capsys):
    assert main(["card", str(results), "--estimator", "nope"]) == 2
    err = capsys.readouterr().err
    assert "--estimator" in err and "scripted" in err
    assert main(["card", str(results), "--sequence", "euroc/x"]) == 2
    assert "--sequence" in capsys.readouterr().err
    assert main(["card", str(results), "--factor", "0.5"]) == 2
    assert "--factor" in capsys.readouterr().err
