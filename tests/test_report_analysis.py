"""From results rows to the paper's numbers: level curves (mean +- std over seeds),
failure thresholds with brackets, relative RMSE against the unperturbed run, heatmaps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vio_gym.report import analysis
from vio_gym.report.figures import heatmap_figure, sensitivity_grid


def row(label, level, seed, rmse, status="ok", parameter="R_IC", protocol="oat", coverage=1.0, **kw):
    return {"run_id": f"{label}{parameter}{level}{seed}", "label": label, "sequence": "synthetic/tunnel",
            "protocol": protocol, "parameter": parameter, "level": level, "seed": seed,
            "status": status, "penalised_rmse": rmse, "ate_rmse": rmse, "coverage": coverage,
            "axes": kw.get("axes")}


def paper_like_rows():
    """A V-shaped R_IC curve (paper Fig. 4c): fine near 0, failing at +-2.0 deg."""
    rows = []
    for seed in (0, 1, 2):
        rows.append(row("msckf", None, seed, 0.10, protocol="baseline", parameter=None))
        for lv, rmse in ((-2.0, 5.0), (-1.2, 0.3), (0.0, 0.10), (1.2, 0.3 + 0.1 * seed), (2.0, 4.0)):
            status = "failed" if abs(lv) == 2.0 and (lv < 0 or seed == 2) else "ok"
            rows.append(row("msckf", lv, seed, rmse, status=status, coverage=0.5 if status == "failed" else 1.0))
    return rows


def test_curve_is_mean_and_std_over_seeds_with_failures_counted():
    (c,) = analysis.curves(paper_like_rows(), "oat", "penalised_rmse")["R_IC"]
    assert c.levels == [-2.0, -1.2, 0.0, 1.2, 2.0]
    i = c.levels.index(1.2)
    assert c.mean[i] == pytest.approx(0.4) and c.std[i] == pytest.approx(np.std([0.3, 0.4, 0.5]))
    assert c.n == [3] * 5 and c.n_failed == [3, 0, 0, 0, 1]


def test_threshold_is_the_first_failing_level_each_side_with_its_bracket():
    # a bound of 100 x nominal: only the failure rule's failures count here (the default,
    # 2 x, is the card's criterion: test_card_criterion.py)
    (t,) = analysis.summary_rows(paper_like_rows(), "oat", "penalised_rmse", factor=100.0)
    assert (t.label, t.parameter, t.nominal) == ("msckf", "R_IC", 0.0)
    assert (t.lower, t.upper) == (-2.0, 2.0)
    assert t.lower_bracket == (-1.2, -2.0) and t.upper_bracket == (1.2, 2.0)
    assert (t.n_runs, t.n_failed) == (15, 4)
    assert t.coverage_min == 0.5 and t.coverage_mean == pytest.approx((11 + 4 * 0.5) / 15)
    assert t.rel_rmse_max == pytest.approx(50.0) and t.rel_rmse_max_level == -2.0  # 5.0 / 0.10


def test_relative_rmse_factor_counts_as_failure_when_asked():
    (t,) = analysis.summary_rows(paper_like_rows(), "oat", "penalised_rmse", factor=2.5)
    # 1.2 deg: relative RMSE 3-5 > 2.5, so the thresholds move in to +-1.2
    assert (t.lower, t.upper) == (-1.2, 1.2) and t.upper_bracket == (0.0, 1.2)


def test_relative_rmse_divides_by_the_same_seed_baseline():
    rows = paper_like_rows()
    rel = dict(zip((r["run_id"] for r in rows), analysis.relative(rows, "penalised_rmse")))
    assert rel["msckfR_IC1.22"] == pytest.approx(5.0)
    assert rel["msckfNoneNone0"] == pytest.approx(1.0)


def test_heatmap_places_cells_by_axis_values():
    rows = [row("orb", None, 0, 0.04 + p / 1000 + d / 100, protocol="occ", parameter=None,
                axes={"rate": p, "dynamics": d}, status="failed" if p == 90 and d == 20 else "ok")
            for p in (3.35, 30, 90) for d in (0.05, 1, 20)]
    (hm,) = analysis.heatmaps(rows, "occ", "penalised_rmse", [("rate", [3.35, 30, 90]), ("dynamics", [0.05, 1, 20])])
    assert hm.mean.shape == (3, 3)
    assert hm.mean[1, 2] == pytest.approx(0.04 + 0.03 + 0.2)
    assert hm.failed[2, 2] == 1 and hm.failed.sum() == 1


def test_worst_run_per_parameter_is_the_largest_rmse():
    worst = analysis.worst_runs(paper_like_rows(), "oat", "penalised_rmse")
    assert worst[("msckf", "R_IC")]["level"] == -2.0


def test_figures_render_to_png(tmp_path):
    import matplotlib.image

    cs = analysis.curves(paper_like_rows(), "oat", "penalised_rmse")
    p = sensitivity_grid(cs, tmp_path / "grid.png", metric="penalised_rmse")
    rows = [row("orb", None, 0, 0.1 * p_, protocol="occ", parameter=None, axes={"rate": p_, "dynamics": 1})
            for p_ in (10, 50)]
    h = heatmap_figure(analysis.heatmaps(rows, "occ", "penalised_rmse", [("rate", [10, 50]), ("dynamics", [1])]),
                       tmp_path / "hm.png", metric="penalised_rmse")
    for f in (p, h):
        img = matplotlib.image.imread(f)
        assert img.shape[0] > 200 and not math.isnan(float(img.mean()))


def test_threshold_table_formats_brackets_for_the_page_and_csv():
    from vio_gym.report.page import threshold_table

    (t,) = threshold_table(analysis.summary_rows(paper_like_rows(), "oat", "penalised_rmse", factor=100.0))
    assert (t["threshold_low"], t["bracket_low"]) == (-2.0, "[-1.2, -2]")
    assert (t["threshold_high"], t["bracket_high"]) == (2.0, "[1.2, 2]")
    rows = [r for r in paper_like_rows() if r["level"] != 2.0 and r["level"] != -2.0]
    (t,) = threshold_table(analysis.summary_rows(rows, "oat", "penalised_rmse", factor=100.0))
    assert t["threshold_high"] is None and t["bracket_high"] == "none up to 1.2"


def test_gallery_worst_run_is_a_failed_run_before_any_that_tracked():
    # the outside review's case: b_a level 0.8 was shown as worst while 2.0 had failed
    rows = [row("msckf", 2.0, 0, 0.7, status="failed", parameter="b_a") | {"frames_ok": 0},
            row("msckf", 0.8, 0, 0.95, parameter="b_a") | {"frames_ok": 300},
            row("msckf", 0.0, 0, 0.01, parameter="b_a") | {"frames_ok": 300}]
    assert analysis.worst_runs(rows, "oat", "penalised_rmse")[("msckf", "b_a")]["level"] == 2.0
    # a crash with no value at all is the worst of the failed runs; harness errors never appear
    rows += [row("msckf", 1.2, 0, None, status="failed", parameter="b_a") | {"reason": "crashed: killed by SIGSEGV"},
             row("msckf", 1.6, 0, 99.0, status="error", parameter="b_a")]
    assert analysis.worst_runs(rows, "oat", "penalised_rmse")[("msckf", "b_a")]["level"] == 1.2
