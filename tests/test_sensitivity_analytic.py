"""Global sensitivity on a response with known indices, through the whole machinery:
a scenario file, each design point a run in its own process, the store, the metrics,
the analysis. The estimator (:class:`vio_gym.testing.analytic.AnalyticResponse`) reads
the perturbation levels off the believed calibration and answers with a trajectory
whose ATE RMSE is an analytic function of them, so the indices are known.

- Morris on a·z1² + b·z1·z2 + c·z3: μ* and σ of every parameter match their exact
  values (the expectation over Morris' grid, enumerated here) within their CIs, and the
  indices equal SALib's on the function itself (no run in between) to 1e-9;
- Sobol' on the Ishigami function: S1 and ST match the analytic values within their CIs;
- failures: the failure response is the failure indicator, failed runs count with
  their penalised RMSE, and a harness error never enters the indices.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from sensitivity_helpers import INPUTS, PARAMETERS, POLY, POLYNOMIAL, analytic_scenario, sweep

from vio_gym.sensitivity.analysis import FAILURE, analyse
from vio_gym.sweep import ResultStore, RunRecord, run_sweep
from vio_gym.testing.analytic import AnalyticResponse


def indices_of(out: Path, **kw):
    with ResultStore(out) as store:
        return analyse(store.plan()["scenario"], store.rows(), **kw), store.plan()["scenario"], store.rows()


def exact_morris(f, d: int, levels: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """μ* and σ (population) of the elementary effects of ``f`` on the unit cube over
    Morris' design: factor i steps from u_i to u_i + Δ (u_i in the lower levels), the
    others uniform over the p-level grid."""
    delta = levels / (2.0 * (levels - 1))
    grid = [k / (levels - 1) for k in range(levels)]
    lower = [g for g in grid if g + delta <= 1 + 1e-12]
    mu_star, sigma = np.zeros(d), np.zeros(d)
    for i in range(d):
        effects = []
        for others in itertools.product(grid, repeat=d - 1):
            for base in lower:
                u = list(others[:i]) + [base] + list(others[i:])
                v = list(u)
                v[i] = base + delta
                effects.append((f(v) - f(u)) / delta)
        e = np.asarray(effects)
        mu_star[i], sigma[i] = np.abs(e).mean(), e.std()
    return mu_star, sigma


@pytest.fixture(scope="module")
def morris_folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("morris_analytic")
    text = analytic_scenario("analytic", {"global": {"kind": "morris", "trajectories": 24, "seed": 3,
                                                     "confidence": 0.95, "parameters": PARAMETERS}})
    scenario, summary, out = sweep(tmp, "out", text)
    assert summary.errors == 0 and summary.failed == 0
    return scenario, out


def test_every_design_point_run_measures_the_analytic_response(morris_folder):
    scenario, out = morris_folder
    est = AnalyticResponse(function="polynomial", coefficients=POLY, inputs=INPUTS)
    with ResultStore(out) as store:
        rows = {r["run_id"]: r for r in store.rows()}
        design = store.plan()["scenario"]["protocols"][0]["design"]
    (entry,) = design["runs"]
    assert len(entry["run_ids"]) == 24 * 4
    for rid, x in zip(entry["run_ids"], design["X"]):
        assert rows[rid]["status"] == "ok"
        assert rows[rid]["final_ate_rmse"] == pytest.approx(est.evaluate(x), abs=1e-12)


def test_morris_indices_through_the_sweep_equal_salib_on_the_function_itself(morris_folder):
    from SALib.analyze import morris

    scenario, out = morris_folder
    (res,), summary, _ = indices_of(out)
    design = summary["protocols"][0]["design"]
    est = AnalyticResponse(function="polynomial", coefficients=POLY, inputs=INPUTS)
    X = np.asarray(design["X"])
    Y = np.array([est.evaluate(x) for x in X])
    direct = morris.analyze(scenario.protocols[0].design.problem(), X, Y, num_levels=4, num_resamples=1000, seed=3)
    for k in ("mu", "mu_star", "sigma", "mu_star_conf"):
        assert np.allclose(res.indices[k], np.asarray(direct[k], dtype=float), rtol=0, atol=1e-9), k
    assert res.used == res.planned == 24 and res.runs <= 96 and not res.excluded


def test_morris_mu_star_and_sigma_match_their_exact_values_within_the_cis(morris_folder):
    _, out = morris_folder
    (res,), _, _ = indices_of(out)
    a, b, c = POLY
    scale = 0.01

    def f(u):  # the response (m) on the unit cube
        z1, z2, z3 = (2 * x - 1 for x in u)
        return scale * (a * z1 * z1 + b * z1 * z2 + c * z3)

    mu_star, sigma = exact_morris(f, 3)
    # z3 acts linearly: every effect is c * 2 (its range) * scale, and it interacts with nothing
    assert mu_star[2] == pytest.approx(2 * c * scale) and sigma[2] == pytest.approx(0.0, abs=1e-15)
    got_mu, got_mc = np.asarray(res.indices["mu_star"]), np.asarray(res.indices["mu_star_conf"])
    got_sg, got_sc = np.asarray(res.indices["sigma"]), np.asarray(res.indices["sigma_conf"])
    assert np.all(np.abs(got_mu - mu_star) <= got_mc + 1e-12), (got_mu, mu_star, got_mc)
    assert np.all(np.abs(got_sg - sigma) <= got_sc + 1e-12), (got_sg, sigma, got_sc)
    # and the screening reads right: z1 acts non-linearly and with z2, z3 linearly
    ratio = res.interaction()
    assert ratio[2] < 0.1 and ratio[0] > 0.5 and ratio[1] > 0.5


@pytest.mark.slow
def test_sobol_indices_of_the_ishigami_function_match_within_the_cis(tmp_path):
    config = {"function": "ishigami", "inputs": INPUTS, "scale": 0.01}
    text = analytic_scenario("ishigami", {"global": {"kind": "sobol", "N": 128, "seed": 1, "confidence": 0.99,
                                                     "parameters": PARAMETERS}}, config)
    _, summary, out = sweep(tmp_path, "out", text)
    assert summary.planned == 128 * 5 and summary.errors == 0
    (res,), _, _ = indices_of(out)
    # Ishigami (a = 7, b = 0.1), uniform inputs on [-pi, pi]: analytic indices
    a, b = 7.0, 0.1
    v = a ** 2 / 8 + b * math.pi ** 4 / 5 + b ** 2 * math.pi ** 8 / 18 + 0.5
    v1 = 0.5 * (1 + b * math.pi ** 4 / 5) ** 2
    v2 = a ** 2 / 8
    v13 = b ** 2 * math.pi ** 8 * (1 / 18 - 1 / 50)
    s1 = np.array([v1 / v, v2 / v, 0.0])
    st = np.array([(v1 + v13) / v, v2 / v, v13 / v])
    assert s1 == pytest.approx([0.3139, 0.4424, 0.0], abs=1e-4) and st == pytest.approx([0.5576, 0.4424, 0.2437], abs=1e-4)
    got = {k: np.asarray(res.indices[k]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
    assert np.all(np.abs(got["S1"] - s1) <= got["S1_conf"]), (got["S1"], s1, got["S1_conf"])
    assert np.all(np.abs(got["ST"] - st) <= got["ST_conf"]), (got["ST"], st, got["ST_conf"])
    # the response is in metres: the variance is scale^2 times the function's
    assert res.variance == pytest.approx(0.01 ** 2 * v, rel=0.15)


@pytest.mark.slow
def test_sobol_indices_of_the_polynomial_match_their_analytic_values_within_the_cis(tmp_path):
    text = analytic_scenario("poly", {"global": {"kind": "sobol", "N": 32, "seed": 2, "confidence": 0.95,
                                                 "parameters": PARAMETERS}})
    _, summary, out = sweep(tmp_path, "out", text)
    assert summary.planned == 32 * 5
    (res,), _, _ = indices_of(out)
    a, b, c = POLY  # z_i uniform on [-1, 1]: Var z = 1/3, Var z^2 = 4/45, Var z1 z2 = 1/9
    v1, v12, v3 = 4 * a * a / 45, b * b / 9, c * c / 3
    v = v1 + v12 + v3
    s1, st = np.array([v1, 0.0, v3]) / v, np.array([v1 + v12, v12, v3]) / v
    got = {k: np.asarray(res.indices[k]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
    assert np.all(np.abs(got["S1"] - s1) <= got["S1_conf"]), (got["S1"], s1, got["S1_conf"])
    assert np.all(np.abs(got["ST"] - st) <= got["ST_conf"]), (got["ST"], st, got["ST_conf"])


def test_failures_count_with_their_penalty_and_as_a_failure_response(tmp_path):
    config = {**POLYNOMIAL, "fail_above": 1.6}
    text = analytic_scenario("failing", {"global": {"kind": "morris", "trajectories": 8, "seed": 5,
                                                    "parameters": PARAMETERS}}, config, metric="penalised_rmse")
    scenario, summary, out = sweep(tmp_path, "out", text)
    assert summary.failed > 0 and summary.errors == 0
    results, summ, rows = indices_of(out)
    by = {r.response: r for r in results}
    assert set(by) == {"penalised_rmse", FAILURE}
    design = summ["protocols"][0]["design"]
    rows = {r["run_id"]: r for r in rows}
    ids = design["runs"][0]["run_ids"]
    est = AnalyticResponse(function="polynomial", coefficients=POLY, inputs=INPUTS)
    failing = np.array([est.evaluate(x) > 0.016 for x in design["X"]])
    assert np.array_equal(failing, [rows[i]["status"] == "failed" for i in ids])
    # the metric response of a failed run is its penalised RMSE, as stored
    from SALib.analyze import morris

    problem = scenario.protocols[0].design.problem()
    X = np.asarray(design["X"])
    for response, Y in (("penalised_rmse", np.array([rows[i]["penalised_rmse"] for i in ids])),
                        (FAILURE, failing.astype(float))):
        direct = morris.analyze(problem, X, Y, num_levels=4, num_resamples=1000, seed=5)
        assert np.allclose(by[response].indices["mu_star"], np.asarray(direct["mu_star"], float), atol=1e-12)
    assert by[FAILURE].unit == "probability" and by[FAILURE].failed == summary.failed
    assert by["penalised_rmse"].unit == "m"


def test_a_harness_error_never_enters_the_indices_and_a_resume_reruns_it(tmp_path):
    text = analytic_scenario("hurt", {"global": {"kind": "morris", "trajectories": 4, "seed": 0,
                                                 "parameters": PARAMETERS}})
    scenario, _, out = sweep(tmp_path, "out", text)
    (full,), summ, _ = indices_of(out)
    ids = summ["protocols"][0]["design"]["runs"][0]["run_ids"]
    victim = ids[6]  # in the second trajectory
    with ResultStore(out, create=True) as store, store.lock():  # as the harness writes an error
        rec = store.load(victim, trajectories=False)
        store.write(RunRecord(spec=rec.spec, status="error", reason="killed: by SIGKILL from outside the run",
                              started=rec.started, finished=rec.finished))
    (hurt,), _, _ = indices_of(out)
    assert hurt.used == 3 and hurt.planned == 4 and dict(hurt.excluded) == {"error": 1}
    assert hurt.indices["mu_star"] != full.indices["mu_star"]
    # the indices of what is left are those of the three whole trajectories
    from SALib.analyze import morris

    est = AnalyticResponse(function="polynomial", coefficients=POLY, inputs=INPUTS)
    X = np.asarray(summ["protocols"][0]["design"]["X"])
    keep = np.r_[0:4, 8:16]
    direct = morris.analyze(scenario.protocols[0].design.problem(), X[keep], np.array([est.evaluate(x) for x in X[keep]]),
                            num_levels=4, num_resamples=1000, seed=0)
    assert np.allclose(hurt.indices["mu_star"], np.asarray(direct["mu_star"], float), atol=1e-12)
    resumed = run_sweep(scenario, out, workers=2, progress=False)
    assert resumed.executed == 1  # the error, nothing else
    (again,), _, _ = indices_of(out)
    assert again.indices == full.indices and again.used == 4


@pytest.mark.parametrize("module", ["vio_gym.sensitivity", "vio_gym.testing.analytic"])
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
