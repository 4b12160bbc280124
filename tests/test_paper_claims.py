"""Every claim of ``scenarios/paper_claims.yaml`` judged from a small store whose runs are
made exactly: each run's outcome and RMSE is a known function of its label, parameter,
level and grid cell (a scripted estimator's answers, written as its records), so every
claim's verdict is known in advance."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from vio_gym.cli import main
from vio_gym.errors import ScenarioError
from vio_gym.paper.claims import (
    DIFFERS,
    NOT_MEASURABLE,
    REPRODUCED,
    evaluate,
    load_claims,
    parse_claims,
)
from vio_gym.sweep import ResultStore
from vio_gym.sweep.scenario import parse_scenario, scenario_summary
from vio_gym.sweep.spec import RunRecord

REPO = Path(__file__).resolve().parents[1]
CLAIMS = REPO / "scenarios" / "paper_claims.yaml"
LABELS = ("orbslam3", "openvins", "msckf", "sliding_window", "schurvins")  # schurvins: planned, never finished
NOMINAL = 0.1  # every unperturbed run's penalised RMSE (m)


def scenario():
    return parse_scenario({
        "name": "paper",
        "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 2.0}}],
        "estimators": [{"name": "gt_replay", "label": lb} for lb in LABELS],
        "seeds": [0], "levels": "paper",
        "protocols": {
            "oat": {"kind": "oat", "parameters": {
                "b_a": {}, "sigma_a": {}, "b_g": {"levels": [-2.0, 0.0, 2.0]},
                "sigma_g": {"levels": [-2.0, 0.0, 2.0]}, "R_IC": {"levels": [-2.0, 0.0, 2.0]},
                "t_IC": {"levels": [-5, 0, 5]}, "f": {"levels": [0.89, 0.95, 1.0, 1.05, 1.12]},
                "c_p": {"levels": [-50, -20, 0, 20, 50]}, "k1": {"levels": [0.5, 1.0, 2.0]}}},
            "occlusion": {"kind": "grid", "table": "occlusion", "axes": {"rate": [10, 30, 90], "dynamics": [5, 20]}},
        },
    }, check_estimators=False)


def answer(spec) -> tuple[bool, float]:
    """(failed, penalised RMSE) of a run: the scripted truth every verdict follows from."""
    t = spec.tags
    lb, proto, par, lv, axes = t["label"], t["protocol"], t.get("parameter"), t.get("level"), t.get("axes") or {}
    if proto == "baseline":
        return False, NOMINAL
    if proto == "oat":
        if par == "b_a" and ((lb == "openvins" and lv >= 0.8) or (lb == "msckf" and lv >= 0.4)):
            return True, 3.0  # diverged: the drift penalty's RMSE
        if par == "sigma_a" and lb == "openvins" and lv >= 0.4:
            return True, 2.0  # fails one level earlier than the paper says
        if par == "R_IC" and lb == "openvins" and lv == 2.0:
            return False, 0.5  # tracks, but 5x its nominal: not tolerated
        if lb == "orbslam3" and par == "f":
            return False, NOMINAL + 0.5 * abs(lv - 1.0)  # linear in |f - 1|, within 2x nominal
        if lb == "orbslam3" and par == "c_p":
            return False, NOMINAL + 0.001 * abs(lv)  # linear in |c_p|
        return False, NOMINAL
    rate = axes["rate"]
    if lb == "openvins" and rate >= 30:
        return True, 5.0 if rate == 30 else 8.0  # fails from 30 %, peaking at 5 m there
    if lb in ("msckf", "sliding_window") and rate >= 90:
        return True, 4.0  # the optimiser fails as often as the filter: the paradigm ordering differs
    return False, NOMINAL


EXPECTED = {
    "openvins-ba-threshold": REPRODUCED,
    "openvins-sigma-a-threshold": DIFFERS,
    "openvins-visual-extrinsic-stable": DIFFERS,
    "orbslam3-intrinsics-linear": REPRODUCED,
    "orbslam3-most-balanced": REPRODUCED,
    "schurvins-imu-noise-resilient": NOT_MEASURABLE,
    "schurvins-ric-sensitive": NOT_MEASURABLE,
    "schurvins-illumination": NOT_MEASURABLE,
    "airslam-imu-noise": NOT_MEASURABLE,
    "paradigm-inertial-bias": REPRODUCED,
    "paradigm-spatial-miscalibration": DIFFERS,
    "distortion-robust": REPRODUCED,
    "openvins-intrinsics-vs-optimisation": REPRODUCED,
    "openvins-occlusion-onset": REPRODUCED,
    "openvins-occlusion-peak": REPRODUCED,
    "openvins-occlusion-most-susceptible": REPRODUCED,
    "orbslam3-occlusion-90-d20": REPRODUCED,
    "airslam-occlusion-30": NOT_MEASURABLE,
    "airslam-occlusion-80-d20": NOT_MEASURABLE,
    "paradigm-occlusion": DIFFERS,
    # the store has no runs of the rendered occluder's grid
    "openvins-occlusion-onset-actor": NOT_MEASURABLE,
    "openvins-occlusion-peak-actor": NOT_MEASURABLE,
    "orbslam3-occlusion-90-d20-actor": NOT_MEASURABLE,
    "paradigm-occlusion-actor": NOT_MEASURABLE,
}


@pytest.fixture(scope="module")
def store_path(tmp_path_factory) -> Path:
    sc = scenario()
    specs = sc.expand()
    path = tmp_path_factory.mktemp("paper") / "results"
    with ResultStore(path, create=True) as st:
        st.begin(sc.name, None, scenario_summary(sc), specs)
        for spec in specs:
            if spec.tags["label"] == "schurvins":
                continue
            failed, rmse = answer(spec)
            st.write(RunRecord(spec, "failed" if failed else "ok", "lost: no pose for 1.0 s" if failed else None,
                               1.0 if failed else None,
                               metrics={"penalised_rmse": rmse, "ate_rmse": rmse, "coverage": 0.5 if failed else 1.0},
                               started=0.0, finished=1.0))
    return path


@pytest.fixture(scope="module")
def results(store_path):
    with ResultStore(store_path) as st:
        return {r.claim.id: r for r in evaluate(load_claims(CLAIMS), st.rows(), st.plan())}


def test_every_claim_of_the_file_is_judged_with_the_verdict_its_runs_imply(results):
    ids = [c["id"] for c in yaml.safe_load(CLAIMS.read_text())["claims"]]
    assert sorted(results) == sorted(ids) == sorted(EXPECTED)
    got = {cid: r.verdict for cid, r in results.items()}
    assert got == EXPECTED


def test_the_measurements_and_reasons_name_what_decided(results):
    ba = results["openvins-ba-threshold"]
    assert "tolerated to 0.4, first failing 0.8" in ba.measured and len(ba.runs) == 4  # x = 0.8, 1.2, 1.6, 2.0
    sa = results["openvins-sigma-a-threshold"]
    assert "paper's tolerated level 0.4, ours 0" in sa.why and "paper's failing level 0.8, ours 0.4" in sa.why
    assert "not tolerated: R_IC at 2" in results["openvins-visual-extrinsic-stable"].why
    assert "f R²=1.00" in results["orbslam3-intrinsics-linear"].measured
    assert "max 5 m over 2 cell(s) at rate = 30" in results["openvins-occlusion-peak"].measured
    assert "first failing rate = 30" in results["openvins-occlusion-onset"].measured
    pocc = results["paradigm-occlusion"]
    assert "sliding_window (0.333) is not below msckf (0.333)" in pocc.why
    assert "schurvins: none of its" in pocc.why  # judged without it, and says so
    assert "schurvins: none of its" in results["schurvins-ric-sensitive"].why and "planned runs" in \
        results["schurvins-ric-sensitive"].why
    assert "CUDA and TensorRT" in results["airslam-imu-noise"].why
    assert "perturbs no illumination" in results["schurvins-illumination"].why
    assert "openvins: the folder's scenario has no protocol 'occlusion_actor'" in \
        results["openvins-occlusion-peak-actor"].why
    balanced = results["orbslam3-most-balanced"]
    assert "orbslam3 0" in balanced.measured and "not judged: airslam" in balanced.why


@pytest.mark.slow  # eleven figures: ~60 s at load 14
def test_vio_gym_paper_prints_the_table_and_writes_the_page(store_path, tmp_path, capsys):
    to = tmp_path / "page"
    assert main(["paper", str(store_path), "--claims", str(CLAIMS), "--to", str(to)]) == 0
    out = capsys.readouterr().out
    assert "24 claims: 10 reproduced, 4 differs, 10 not measurable here" in out
    assert "openvins-ba-threshold" in out
    names = sorted(p.name for p in to.iterdir())
    for name in ("index.html", "claims.csv", "sensitivity_all.png", "sensitivity_openvins.png",
                 "heatmap_occlusion_openvins.png", "heatmap_occlusion_orbslam3.png", "heatmap_occlusion_all.png",
                 ".vio_gym_output"):
        assert name in names
    page = (to / "index.html").read_text()
    assert "The paper's claims beside our measurement" in page and "5.54 m" in page
    assert (to / "claims.csv").read_text().count("\n") == 25
    (to / "index.html").write_text("the user's page")  # not vio-gym's any more: refused without --overwrite
    assert main(["paper", str(store_path), "--claims", str(CLAIMS), "--to", str(to)]) == 2
    assert "--overwrite" in capsys.readouterr().err


BASE_CLAIM = {"id": "c", "section": "V", "quote": "q", "systems": ["openvins"], "quantity": "x", "paper": "y",
              "rule": {"kind": "stable", "protocol": "oat", "parameters": ["k1"]}}


@pytest.mark.parametrize("edit, field", [
    ({"rule": {"kind": "guess", "protocol": "oat"}}, "claims[0].rule.kind"),
    ({"rule": {"kind": "threshold", "protocol": "oat", "parameter": "b_a", "side": "up", "failing": 0.8}},
     "claims[0].rule.side"),
    ({"rule": {"kind": "cell", "protocol": "occ", "statistic": "max", "low": 0.2, "high": 0.1}}, "claims[0].rule.low"),
    ({"rule": {"kind": "order", "protocol": "oat", "statistic": "failed_fraction", "groups": [["a"], ["a"]]}},
     "claims[0].rule.groups[1]"),
    ({"rule": {"kind": "stable", "protocol": "oat", "parameters": ["k1"], "code": "os:system"}},
     "claims[0].rule.code"),
    ({"systems": []}, "claims[0].systems"),
    ({"figure": "fig9"}, "claims[0].figure"),
])
def test_a_bad_claims_file_is_one_error_naming_the_field(edit, field):
    with pytest.raises(ScenarioError) as exc:
        parse_claims({"claims": [dict(BASE_CLAIM, **edit)]}, file=Path("claims.yaml"))
    assert exc.value.field == field and exc.value.file == "claims.yaml"


def test_a_bad_claims_file_exits_2_before_reading_the_folder(tmp_path, capsys):
    bad = tmp_path / "claims.yaml"
    bad.write_text(yaml.safe_dump({"claims": [dict(BASE_CLAIM, id="c"), dict(BASE_CLAIM, id="c")]}))
    assert main(["paper", str(tmp_path / "nowhere"), "--claims", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "claims[1].id" in err and "used twice" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow  # the whole report of the store: ~60 s at load 14
def test_the_report_of_a_paper_sweep_has_the_claims_section(store_path, tmp_path):
    to = tmp_path / "report"
    assert main(["report", str(store_path), "--to", str(to)]) == 0
    page = (to / "index.html").read_text()
    assert "The paper's claims beside our measurement" in page
    assert "24 claims: 10 reproduced" in page and "openvins-occlusion-peak" in page


def test_an_order_needs_its_margin(store_path):
    """orbslam3's mean relative RMSE over f and c_p is 1.31 x nominal, openvins's 1.0: below
    it by 24 %, so a 10 % margin holds and a 30 % margin does not."""
    rule = {"kind": "order", "protocol": "oat", "parameters": ["f", "c_p"], "statistic": "mean_relative_rmse",
            "groups": [["openvins"], ["orbslam3"]]}
    claims = parse_claims({"claims": [dict(BASE_CLAIM, id=f"m{m}", rule=dict(rule, margin=m)) for m in (0.1, 0.3)]})
    with ResultStore(store_path) as st:
        got = {r.claim.id: r for r in evaluate(claims, st.rows(), st.plan())}
    assert got["m0.1"].verdict == REPRODUCED
    assert got["m0.3"].verdict == DIFFERS and "by 30%" in got["m0.3"].why


def test_an_onset_at_the_lowest_level_swept_is_not_measurable():
    """A failure at p = 30 % says the envelope starts at 30 % only if a lower rate was swept and held."""
    base = {"sequence": "s", "seed": 0, "label": "openvins", "parameter": None, "level": None}
    rows = [dict(base, run_id="b", protocol="baseline", status="ok", penalised_rmse=0.1, axes=None),
            dict(base, run_id="c30", protocol="occ", status="failed", reason="lost: x", penalised_rmse=1.0,
                 axes={"rate": 30, "dynamics": 5})]
    onset = dict(BASE_CLAIM, rule={"kind": "onset", "protocol": "occ", "axis": "rate", "value": 30})
    (r,) = evaluate(parse_claims({"claims": [onset]}), rows)
    assert r.verdict == NOT_MEASURABLE and "no rate below the paper's onset 30 was swept" in r.why
    rows.append(dict(base, run_id="c10", protocol="occ", status="ok", penalised_rmse=0.1,
                     axes={"rate": 10, "dynamics": 5}))
    (r,) = evaluate(parse_claims({"claims": [onset]}), rows)
    assert r.verdict == REPRODUCED


def test_each_verdict_names_the_runs_it_used_of_the_full_protocols(results):
    """The store runs the whole scenario but schurvins: a claim that names schurvins rests on
    a subset (and says so), one that does not rests on every run its rule reads."""
    ba = results["openvins-ba-threshold"]
    assert ba.basis == "openvins b_a: 11/11 runs" and not ba.partial  # 11 levels of the paper's table, seed 0
    assert results["openvins-occlusion-peak"].basis == "openvins occlusion at rate=30: 2/2 runs"
    bias = results["paradigm-inertial-bias"]
    assert bias.partial and "schurvins b_a, b_g: 0/14 runs" in bias.basis and "msckf b_a, b_g: 14/14 runs" in bias.basis
    assert results["schurvins-illumination"].basis == "" and not results["schurvins-illumination"].partial


def test_an_order_leaves_out_a_member_without_runs_of_its_parameters():
    """schurvins ran sigma_a but no b_a: the inertial-bias order is judged on the other
    members of its group and says schurvins was not judged, and why; a group left empty
    is not measurable."""
    def row(lb, rid, proto, par=None, lv=None, rmse=0.1, status="ok"):
        return {"sequence": "s", "seed": 0, "label": lb, "run_id": rid, "protocol": proto, "parameter": par,
                "level": lv, "status": status, "reason": None if status == "ok" else "lost: x",
                "penalised_rmse": rmse, "axes": None}

    rows = [row(lb, f"b-{lb}", "baseline") for lb in ("sliding_window", "schurvins", "msckf")]
    rows += [row("sliding_window", "sw", "oat", "b_a", 0.8, 0.12), row("msckf", "mk", "oat", "b_a", 0.8, 0.5),
             row("schurvins", "sv", "oat", "sigma_a", 0.8, 0.1)]
    rule = {"kind": "order", "protocol": "oat", "parameters": ["b_a"], "statistic": "mean_relative_rmse",
            "groups": [["sliding_window", "schurvins"], ["msckf"]]}
    (r,) = evaluate(parse_claims({"claims": [dict(BASE_CLAIM, rule=rule)]}), rows)
    assert r.verdict == REPRODUCED and "schurvins" not in r.measured
    assert "not judged: schurvins: no runs of b_a" in r.why
    rule["groups"] = [["schurvins"], ["msckf"]]
    (r,) = evaluate(parse_claims({"claims": [dict(BASE_CLAIM, rule=rule)]}), rows)
    assert r.verdict == NOT_MEASURABLE and "schurvins: no runs of b_a" in r.why


def test_an_order_compares_the_systems_on_the_points_all_of_them_ran():
    """Subsets that ran other levels for each system say nothing about their order: no
    point in common is not measurable; a partial overlap is judged on the common points,
    and says so."""
    def row(lb, rid, par, lv, status="ok", rmse=0.1):
        return {"sequence": "s", "seed": 0, "label": lb, "run_id": rid, "protocol": "oat", "parameter": par,
                "level": lv, "status": status, "reason": None if status == "ok" else "lost: x",
                "penalised_rmse": rmse, "axes": None}

    rule = {"kind": "order", "protocol": "oat", "parameters": ["f", "c_p"], "statistic": "failed_fraction",
            "groups": [["orbslam3"], ["openvins"]]}
    claim = parse_claims({"claims": [dict(BASE_CLAIM, rule=rule)]})
    disjoint = [row("orbslam3", "o1", "f", 1.05, "failed"), row("openvins", "v1", "c_p", 10)]
    (r,) = evaluate(claim, disjoint)
    assert r.verdict == NOT_MEASURABLE and "no point of the protocol in common" in r.why
    # openvins fails at f = 1.05 too, and ran c_p = 10 where orbslam3 did not: not below
    overlap = disjoint + [row("openvins", "v2", "f", 1.05, "failed")]
    (r,) = evaluate(claim, overlap)
    assert r.verdict == DIFFERS and "compared on the 1 points every system ran" in r.why
    assert r.measured == "failed fraction: orbslam3 1, openvins 1"
