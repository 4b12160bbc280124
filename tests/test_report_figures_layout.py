"""Issue 27, item 6: figures that show only what was swept, errors visible, failure frames
wherever the card says failed, nothing clipped -- checked on the figures' own data (axes,
limits, artists' gids and window extents), never on pixels."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest

from vio_gym.metrics.tolerance import Criterion, judge_runs
from vio_gym.report import analysis
from vio_gym.report.analysis import PAPER_GRID
from vio_gym.report.figures import (
    gallery_figure,
    grid_shape,
    heatmap_figure_of,
    sensitivity_figure,
)
from vio_gym.trajectory import Trajectory


def row(level, seed, rmse, status="ok", parameter="R_IC", label="msckf", **kw):
    run_id = kw.pop("run_id", f"{label}-{parameter}-{level}-{seed}-{kw.get('axes')}")
    return {"run_id": run_id, "label": label, "sequence": "synthetic/tunnel", "protocol": kw.pop("protocol", "oat"),
            "parameter": parameter, "level": level, "seed": seed, "status": status, "penalised_rmse": rmse,
            "ate_rmse": rmse, "coverage": 1.0, "frames_ok": 100, **kw}


def oat_rows(parameters, levels=(-1.0, 0.0, 1.0)):
    rows = [row(None, 0, 0.01, protocol="baseline", parameter=None)]
    for p in parameters:
        rows += [row(lv, 0, 0.01 * (1 + abs(lv)), parameter=p) for lv in levels]
    return rows


def panel_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]


def texts_inside(fig) -> list[str]:
    """What of ``fig`` reaches outside the figure once drawn (panels with their titles,
    tick and axis labels, colorbars; legends; the title): nothing may be clipped."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    box = fig.bbox
    parts = [(ax.get_title() or ax.get_ylabel() or "axes", ax.get_tightbbox(r)) for ax in fig.axes
             if ax.get_visible()]
    parts += [("legend", lg.get_window_extent(r)) for lg in fig.legends]
    parts += [(t.get_text(), t.get_window_extent(r)) for t in fig.texts if t.get_visible() and t.get_text()]
    return [name for name, e in parts
            if e.x0 < box.x0 - 1 or e.x1 > box.x1 + 1 or e.y0 < box.y0 - 1 or e.y1 > box.y1 + 1]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.mark.parametrize("n", range(1, 10))
def test_the_oat_grid_has_one_panel_per_swept_parameter_only(n):
    swept = list(PAPER_GRID[:n])[::-1]  # any order in; the paper's order out
    cs = analysis.curves(oat_rows(swept), "oat", "penalised_rmse")
    fig = sensitivity_figure(cs, metric="penalised_rmse", nominals={p: 0.0 for p in swept})
    panels = panel_axes(fig)
    assert len(panels) == n
    assert not any("not in this sweep" in t.get_text() for ax in fig.axes for t in ax.texts)
    rows, cols = grid_shape(n)
    assert rows * cols >= n > (rows - 1) * cols
    # panels in the paper's order, on a grid of that shape
    starts = [ax.get_subplotspec().rowspan.start * cols + ax.get_subplotspec().colspan.start for ax in panels]
    assert starts == list(range(n))
    assert texts_inside(fig) == []


def test_a_sweep_without_paper_parameters_keeps_its_own_order():
    cs = analysis.curves(oat_rows(["zeta", "alpha"]), "oat", "penalised_rmse")
    fig = sensitivity_figure(cs, metric="penalised_rmse", layout=["zeta", "alpha"])
    assert [ax.get_title() for ax in panel_axes(fig)] == ["zeta", "alpha"]


def test_a_run_above_the_cards_bound_has_a_marker_where_the_card_says_failed():
    # nominal 0.01 m; +1 deg tracks at 0.05 m: 5 x nominal, above the 2 x bound (status ok)
    rows = [row(None, 0, 0.01, protocol="baseline", parameter=None), row(0.0, 0, 0.01), row(-1.0, 0, 0.015),
            row(1.0, 0, 0.05)]
    cs = analysis.curves(rows, "oat", "penalised_rmse")
    ax = panel_axes(sensitivity_figure(cs, metric="penalised_rmse", layout=["R_IC"]))[0]
    over = sorted(float(x) for c in ax.collections if c.get_gid() == "over-bound" for x, _ in c.get_offsets())
    judged = judge_runs([r for r in rows if r["protocol"] == "oat"], Criterion(), reference=rows)
    assert over == sorted(float(v.level) for v in judged.values() if not v.passed) == [1.0]
    # a looser criterion (the scenario's failure_factor 10): no marker
    cs10 = analysis.curves(rows, "oat", "penalised_rmse", factor=10.0)
    fig = sensitivity_figure(cs10, metric="penalised_rmse", layout=["R_IC"])
    assert not [c for c in panel_axes(fig)[0].collections if c.get_gid() == "over-bound"]
    assert "≤ 10 ×" in fig.get_suptitle()  # the figure states the criterion it marked with


def grid_rows(cells):
    rows = [row(None, 0, 0.01, protocol="baseline", parameter=None)]
    for (p, d), (v, status) in cells.items():
        rows.append(row(None, 0, v, status=status, parameter=None, protocol="occ", axes={"rate": p, "dynamics": d},
                        reason="lost: no pose" if status == "failed" else None))
    return rows


@pytest.mark.parametrize("value,status,framed", [
    (0.015, "ok", False),   # 1.5 x nominal: tolerated
    (0.05, "ok", True),     # tracked, 5 x nominal: the card calls the cell failed
    (0.012, "failed", True),  # lost
])
def test_a_1x1_occlusion_heatmap_is_framed_exactly_when_the_card_says_failed(value, status, framed):
    rows = grid_rows({(30, 1): (value, status)})
    (hm,) = analysis.heatmaps(rows, "occ", "penalised_rmse", [("rate", [30]), ("dynamics", [1])])
    fig = heatmap_figure_of([hm], metric="penalised_rmse")
    ax = next(a for a in fig.axes if a.images)
    (verdict,) = [v for v in judge_runs([r for r in rows if r["protocol"] == "occ"], Criterion(),
                                        reference=rows).values()]
    assert verdict.passed is not framed
    assert sum(p.get_gid() == "failed-cell" for p in ax.patches) == int(framed)
    (cell,) = [t.get_text() for t in ax.texts if t.get_gid() == "cell"]
    assert ("✗" in cell) is framed
    assert texts_inside(fig) == []


def test_a_wide_heatmap_and_its_colorbar_are_not_clipped():
    cells = {(p, d): (0.01 * (1 + p / 10 + d), "failed" if p == 60 else "ok")
             for p in (10, 30, 60, 90) for d in (0.1, 1, 5, 10, 20)}
    rows = grid_rows(cells) + [dict(r, label="other", run_id=r["run_id"] + "o") for r in grid_rows(cells)]
    maps = analysis.heatmaps(rows, "occ", "penalised_rmse",
                             [("rate", [10, 30, 60, 90]), ("dynamics", [0.1, 1, 5, 10, 20])])
    fig = heatmap_figure_of(maps, metric="penalised_rmse", title="a rather long title of a scenario " * 3)
    assert texts_inside(fig) == []


def trajectories(err: float, n: int = 200, t0: float = 0.0):
    """A 10 m straight-and-curved truth and an estimate ``err`` m off it (sinusoidally)."""
    t = t0 + np.linspace(0.0, 10.0, n)
    T_gt = np.repeat(np.eye(4)[None], n, axis=0)
    T_gt[:, 0, 3] = np.linspace(0.0, 10.0, n)
    T_gt[:, 1, 3] = np.sin(np.linspace(0.0, 3.0, n))
    T_est = T_gt.copy()
    T_est[:, 2, 3] += err * np.sin(np.linspace(0.0, 20.0, n))
    return Trajectory(t, T_est), Trajectory(t, T_gt)


def gallery_of(errors: dict[str, float], **row_kw):
    panels = []
    for par, e in errors.items():
        est, gt = trajectories(e)
        panels.append((par, SimpleNamespace(trajectory=est, ground_truth=gt),
                       row(1.0, 0, e, parameter=par, **row_kw)))
    return gallery_figure(panels, metric="penalised_rmse")


def error_axes(fig):
    return [ax for ax in fig.axes if ax.get_gid() == "error"]


@pytest.mark.parametrize("err", [0.002, 0.03, 0.8])
def test_the_gallerys_error_axes_scale_with_the_error(err):
    fig = gallery_of({"R_IC": err})
    (ax,) = error_axes(fig)
    (line,) = [ln for ln in ax.lines if ln.get_gid() is None]  # the error itself
    unit = 1000.0 if "[mm]" in ax.get_ylabel() else 1.0
    assert (unit == 1000.0) is (err < 0.1)
    peak = float(np.max(line.get_ydata())) / unit
    assert 0.8 * err < peak < 1.25 * err  # the aligned error: about the offset itself
    lo, hi = ax.get_ylim()
    assert lo == 0.0 and peak * unit < hi < 1.3 * peak * unit  # the error fills its axes


@pytest.mark.parametrize("n", [1, 2, 4, 5, 9])
def test_the_gallery_shows_only_the_swept_parameters(n):
    fig = gallery_of({p: 0.005 for p in PAPER_GRID[:n]})
    assert len([ax for ax in fig.axes if ax.get_gid() == "xy"]) == n == len(error_axes(fig))
    assert not any("not in this sweep" in t.get_text() for ax in fig.axes for t in ax.texts)
    assert texts_inside(fig) == []


def test_a_failed_gallery_run_marks_its_failure_point_and_time():
    fig = gallery_of({"f": 0.004}, status="failed", failure_time=6.5, reason="lost: no pose")
    (ax,) = error_axes(fig)
    (tline,) = [ln for ln in ax.lines if ln.get_gid() == "failure-time"]
    assert list(tline.get_xdata()) == [6.5, 6.5]
    xy = next(a for a in fig.axes if a.get_gid() == "xy")
    assert [ln for ln in xy.lines if ln.get_gid() == "failure-point"]
    assert xy.get_title(loc="center").count("FAILED") == 1


def test_the_gallerys_worst_run_carries_the_cards_verdict_and_bound():
    # nominal 0.002 m; +1 tracks at 0.03 m (15 x): the card fails it, the gallery says so
    rows = [row(None, 0, 0.002, protocol="baseline", parameter=None), row(0.0, 0, 0.002), row(1.0, 0, 0.03),
            row(-1.0, 0, 0.003)]
    worst = analysis.worst_runs(rows, "oat", "penalised_rmse")[("msckf", "R_IC")]
    (verdict,) = [v for v in judge_runs([r for r in rows if r["protocol"] == "oat"], Criterion(),
                                        reference=rows).values() if not v.passed]
    assert worst["level"] == verdict.level == 1.0 and worst["tolerated"] is False
    assert worst["tolerance_bound"] == pytest.approx(verdict.bound) == pytest.approx(0.004)
    est, gt = trajectories(0.03)
    fig = gallery_figure([("R_IC", SimpleNamespace(trajectory=est, ground_truth=gt), worst)],
                         metric="penalised_rmse")
    xy = next(a for a in fig.axes if a.get_gid() == "xy")
    assert "NOT TOLERATED (penalised RMSE 0.03 m > bound 0.004 m)" in xy.get_title()
    (ax,) = error_axes(fig)
    (bound,) = [ln for ln in ax.lines if ln.get_gid() == "bound"]
    assert list(bound.get_ydata()) == pytest.approx([4.0, 4.0])  # mm
    # a tolerated worst run: no such title
    ok = analysis.worst_runs(rows, "oat", "penalised_rmse", factor=20.0)[("msckf", "R_IC")]
    assert ok["tolerated"] is True
