"""``vio-gym sensitivity`` and the report's global section: the μ*–σ plot and the
Sobol' bars as PNG, tables with units and CIs, the OAT ranking of the same estimator
beside (same folder or ``--oat``), and one-line errors with exit code 2.

The folder holds an ``oat`` and a ``morris`` protocol of the analytic estimator
a·z1² + b·z1·z2 + c·z3 (z = levels mapped to [-1, 1]): one at a time around nominal
(z = 0) the interaction b·z1·z2 is invisible -- sigma_a's OAT swing is zero -- while
Morris gives sigma_a a large μ* with σ/μ* > 0.5."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from sensitivity_helpers import PARAMETERS, analytic_scenario, sweep

from vio_gym.cli import main
from vio_gym.report import write_report
from vio_gym.sweep import ResultStore, load_scenario, run_sweep


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sensitivity_report")
    oat = {"kind": "oat", "parameters": {"f": {"levels": [0.9, 1.0, 1.1]}, "sigma_a": {"levels": [-2.0, 0.0, 2.0]},
                                         "sigma_g": {"levels": [-2.0, 0.0, 2.0]}}}
    both = sweep(tmp, "both", analytic_scenario("both", {"oat": oat, "screen": {
        "kind": "morris", "trajectories": 8, "seed": 4, "parameters": PARAMETERS}}, baseline=True))
    sobol = sweep(tmp, "sobol", analytic_scenario("sobol", {"quant": {
        "kind": "sobol", "N": 8, "seed": 0, "parameters": PARAMETERS}}, baseline=True))
    assert both[1].errors == sobol[1].errors == 0
    return both[2], sobol[2]


def test_the_report_shows_the_mu_star_sigma_plot_with_units_cis_and_the_oat_ranking(folders, tmp_path):
    both, _ = folders
    with ResultStore(both) as store:
        index = write_report(store, tmp_path / "report")
    page = index.read_text()
    assert "Global sensitivity: protocol <code>screen</code> (Morris, r = 8 trajectories, p = 4 grid levels)" in page
    assert "μ*" in page and "σ/μ*" in page and "95% CI" in page
    assert "m of final_ate_rmse per parameter range" in page  # the unit of the indices
    assert "[-2, 2] x: 10^x × nominal" in page  # each parameter's range in its table's unit
    assert "OAT swing (m)" in page and "Spearman" in page
    import matplotlib.image as mpimg

    img = mpimg.imread(tmp_path / "report" / "morris_screen.png")
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 400
    csv_text = (tmp_path / "report" / "global_screen.csv").read_text().splitlines()
    assert csv_text[0].startswith("protocol,method,sequence,label,response,unit,parameter")
    assert len(csv_text) == 1 + 3  # one row per parameter (nothing failed: no failure response)


def test_the_report_shows_sobol_bars(folders, tmp_path):
    _, sobol = folders
    with ResultStore(sobol) as store:
        index = write_report(store, tmp_path / "report")
    page = index.read_text()
    assert "Sobol&#x27;, N = 8 base samples" in page or "Sobol', N = 8 base samples" in page
    assert "fraction of Var(final_ate_rmse)" in page and "ST − S1" in page
    assert (tmp_path / "report" / "sobol_quant.png").stat().st_size > 10_000


def test_cli_ranks_parameters_and_sees_the_interaction_oat_misses(folders, tmp_path, capsys):
    both, _ = folders
    code = main(["sensitivity", str(both), "--json", str(tmp_path / "s.json"), "--to", str(tmp_path / "plots")])
    out = capsys.readouterr().out
    assert code == 0
    assert "morris 'screen' — analytic on synthetic/tunnel: final_ate_rmse (m)" in out
    assert "OAT ranking from this folder's oat protocol: 3 shared parameters" in out
    (doc,) = json.loads((tmp_path / "s.json").read_text())
    names = doc["names"]
    mu_star = dict(zip(names, doc["indices"]["mu_star"]))
    sigma = dict(zip(names, doc["indices"]["sigma"]))
    oat = {r["parameter"]: r for r in doc["oat"]["rows"]}
    # one at a time, z1 = 0 hides b z1 z2: sigma_a has no OAT effect at all...
    assert oat["sigma_a"]["oat_swing"] == pytest.approx(0.0, abs=1e-12)
    assert oat["f"]["oat_swing"] == pytest.approx(0.01, rel=1e-9)  # a z1^2 over z1 in {-1, 0, 1}
    assert oat["sigma_g"]["oat_swing"] == pytest.approx(0.01, rel=1e-9)  # c z3 over z3 in {-1, 1}
    # ...globally it matters, and mostly through its interaction
    assert mu_star["sigma_a"] > 0.3 * mu_star["f"] and sigma["sigma_a"] / mu_star["sigma_a"] > 0.5
    assert oat["sigma_a"]["oat_rank"] == 3 and oat["sigma_a"]["rank"] < 3
    assert (tmp_path / "plots" / "morris_screen.png").is_file()


def test_cli_ranks_against_the_oat_of_another_folder(folders, capsys):
    both, sobol = folders
    assert main(["sensitivity", str(sobol), "--oat", str(both)]) == 0
    out = capsys.readouterr().out
    assert "sobol 'quant'" in out and f"OAT ranking from {both} (both)" in out
    assert "S1" in out and "ST" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--metric", "rmse"], "unknown metric 'rmse'"),
        (["--protocol", "nope"], "no global protocol 'nope'"),
    ],
)
def test_cli_bad_options_are_one_line_and_exit_2(folders, capsys, argv, message):
    both, _ = folders
    assert main(["sensitivity", str(both), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vio-gym: error: ") and err.count("\n") == 1 and message in err


def test_cli_on_a_folder_without_a_global_protocol_says_so(tmp_path, capsys):
    path = tmp_path / "oat.yaml"
    path.write_text(yaml.safe_dump({
        "name": "oatonly", "sequences": [{"id": "synthetic/tunnel", "options": {"duration": 1.0}}],
        "estimators": ["gt_replay"], "baseline": False, "levels": "paper",
        "protocols": {"oat": {"kind": "oat", "parameters": {"f": {"levels": [0.95, 1.05]}}}}}))
    run_sweep(load_scenario(path), tmp_path / "oatonly", workers=2, progress=False)
    assert main(["sensitivity", str(tmp_path / "oatonly")]) == 2
    err = capsys.readouterr().err
    assert "no morris or sobol protocol in this folder's plan (its protocols: oat)" in err
    assert main(["sensitivity", str(tmp_path / "missing")]) == 2


def test_json_indices_are_finite_numbers_with_their_units(folders, tmp_path):
    _, sobol = folders
    assert main(["sensitivity", str(sobol), "--json", str(tmp_path / "s.json")]) == 0
    (doc,) = json.loads((tmp_path / "s.json").read_text())
    assert doc["method"] == "sobol" and doc["unit"] == "m" and doc["response"] == "final_ate_rmse"
    assert doc["ranges"] == [[0.9, 1.1], [-2.0, 2.0], [-2.0, 2.0]]
    assert doc["units"][1] == "x: 10^x × nominal"
    for k in ("S1", "S1_conf", "ST", "ST_conf"):
        assert np.all(np.isfinite(doc["indices"][k]))
