"""Figures a reader cannot misread, checked on the figures' own data: units on every axis,
the nominal level marked, failures as markers at their level (never a value on the
curve), never-initialised runs with a marker of their own, log-scale heatmap panels with
every number printed, the worst run including failures, no mathtext from data; and the
narrow ``vio-gym results`` table."""

from __future__ import annotations

import math

import matplotlib.colors as mcolors
import numpy as np
import pytest

from vio_gym.report import analysis
from vio_gym.report.figures import (
    heatmap_figure,
    heatmap_figure_of,
    sensitivity_figure,
    sensitivity_grid,
)
from vio_gym.report.labels import level_axis


def row(level, seed, rmse, status="ok", parameter="R_IC", label="msckf", **kw):
    return {"run_id": f"{label}{parameter}{level}{seed}", "label": label, "sequence": "synthetic/tunnel",
            "protocol": kw.pop("protocol", "oat"), "parameter": parameter, "level": level, "seed": seed,
            "status": status, "penalised_rmse": rmse, "ate_rmse": rmse, "coverage": 1.0, **kw}


def rows_with_failures():
    rows = []
    for seed in (0, 1, 2):
        rows.append(row(0.0, seed, 0.02))
        rows.append(row(0.8, seed, 0.05))
        # +2 deg: lost after tracking (a penalised value); -2 deg: never initialised; +1.2: crashed, no value
        rows.append(row(2.0, seed, 0.9, status="failed", reason="lost: no valid pose", frames_ok=120))
        rows.append(row(-2.0, seed, 0.17, status="failed", reason="init_timeout: no valid pose within 10 s",
                        frames_ok=0))
        rows.append(row(1.2, seed, None, status="failed", reason="crashed: killed by SIGSEGV"))
    return rows


R_IC = level_axis("R_IC", [(lv, [{"name": "ExtrinsicRotationError", "angle": lv}]) for lv in (-2.0, 0.8)])


def strip_x(ax, gid):
    return sorted({float(x) for c in ax.collections if c.get_gid() == gid for x, _ in c.get_offsets()})


def test_sensitivity_panel_has_units_nominal_and_failure_markers_at_their_levels():
    cs = analysis.curves(rows_with_failures(), "oat", "penalised_rmse")
    fig = sensitivity_figure(cs, metric="penalised_rmse", axes={"R_IC": R_IC}, nominals={"R_IC": 0.0},
                             layout=["R_IC"])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "camera-IMU rotation error Δθ_RIC [°]"
    assert ax.get_ylabel().startswith("ATE RMSE with drift penalty [m]")
    (nominal,) = [ln for ln in ax.lines if ln.get_gid() == "nominal"]
    assert list(nominal.get_xdata()) == [0.0, 0.0]
    assert strip_x(ax, "failed") == [1.2, 2.0]  # lost, and crashed with no value
    assert strip_x(ax, "never-initialised") == [-2.0]
    # the curve: a level whose runs have no value has no point (never drawn at some max)
    (mean,) = [ln for ln in ax.lines if ln.get_gid() == "mean"]
    y = dict(zip(mean.get_xdata(), mean.get_ydata()))
    assert math.isnan(y[1.2]) and y[0.8] == pytest.approx(0.05)
    # the penalised value of failed runs enters the mean, drawn hollow
    (hollow,) = [ln for ln in ax.lines if ln.get_gid() == "mean-with-failures"]
    assert sorted(hollow.get_xdata()) == [-2.0, 2.0]
    # a never-initialised run does not plot below those that tracked
    assert y[-2.0] > y[0.8] > y[0.0]


def test_plain_ate_leaves_failed_runs_out_of_the_mean():
    cs = analysis.curves(rows_with_failures(), "oat", "ate_rmse")
    (c,) = cs["R_IC"]
    i = c.levels.index(2.0)
    assert math.isnan(c.mean[i]) and c.n_failed[i] == 3 and c.n_never[c.levels.index(-2.0)] == 3


def test_text_from_data_is_never_mathtext(tmp_path):
    cs = analysis.curves([dict(r, parameter="$\\frac{a$") for r in rows_with_failures()], "oat", "penalised_rmse")
    info = {"$\\frac{a$": {"label": "odd $x^2$ name $", "unit": "$"}}
    path = sensitivity_grid(cs, tmp_path / "s.png", metric="penalised_rmse", parameters=info)
    assert path.stat().st_size > 1000  # rendered: an unbalanced $ would have raised in mathtext
    fig = sensitivity_figure(cs, metric="penalised_rmse", parameters=info)
    assert fig.axes[0].get_title() == "odd $x^2$ name $"


def test_heatmap_is_log_scale_per_estimator_panels_with_every_number_printed():
    rows = []
    for label, scale in (("msckf", 1.0), ("sliding_window", 0.5)):
        for p in (10, 30, 60):
            for d in (0.1, 1, 10):
                v = 0.01 * scale * (1 + p / 10) if not (p == 60 and d == 10) else 11.78
                failed = label == "msckf" and p == 60
                rows.append(row(None, 0, v, status="failed" if failed else "ok", parameter=None, label=label,
                                protocol="occ", axes={"rate": p, "dynamics": d},
                                reason="lost: x" if failed else None, frames_ok=10))
    maps = analysis.heatmaps(rows, "occ", "penalised_rmse", [("rate", [10, 30, 60]), ("dynamics", [0.1, 1, 10])])
    rate = level_axis("rate", [(p, [{"name": "Occlusion", "rate": p / 100, "dynamics": 1}]) for p in (10, 30)])
    fig = heatmap_figure_of(maps, metric="penalised_rmse", axes={"rate": rate})
    panels = [ax for ax in fig.axes if ax.images]
    assert [ax.get_title() for ax in panels] == ["msckf", "sliding_window"]
    assert panels[0].get_ylabel() == "occlusion rate p [%]"
    for ax in panels:
        assert isinstance(ax.images[0].norm, mcolors.LogNorm)
        cells = [t.get_text() for t in ax.texts if t.get_gid() == "cell"]
        assert len(cells) == 9 and all(" m" in t for t in cells)  # every cell's number
    msckf = [t.get_text() for t in panels[0].texts if t.get_gid() == "cell"]
    assert "11.8 m\n✗ 1/1 failed" in msckf and "0.02 m" in msckf  # 0.02 stays readable beside 11.78
    assert sum(p.get_gid() == "failed-cell" for p in panels[0].patches) == 3
    assert panels[0].images[0].norm.vmin == pytest.approx(0.01) and panels[0].images[0].norm.vmax == pytest.approx(11.78)
    # the paper's layout: the same panels stacked, one above the other, on the same colour scale
    fig = heatmap_figure_of(maps, metric="penalised_rmse", axes={"rate": rate}, stacked=True)
    top, bottom = [ax for ax in fig.axes if ax.images]
    fig.canvas.draw()
    a, b = top.get_position(), bottom.get_position()
    assert (top.get_title(), bottom.get_title()) == ("msckf", "sliding_window")
    assert a.y0 > b.y1 and a.x0 == pytest.approx(b.x0, abs=0.02)
    assert top.images[0].norm.vmax == bottom.images[0].norm.vmax == pytest.approx(11.78)


def test_heatmap_figure_writes_a_png(tmp_path):
    rows = [row(None, 0, 0.1, parameter=None, protocol="occ", axes={"rate": 10, "dynamics": 1})]
    maps = analysis.heatmaps(rows, "occ", "penalised_rmse", [("rate", [10]), ("dynamics", [1])])
    assert heatmap_figure(maps, tmp_path / "h.png", metric="penalised_rmse").stat().st_size > 1000


def test_level_axes_read_units_off_the_runs():
    ba = level_axis("b_a", [(x, [{"name": "ImuBias", "sensor": "accel", "nominal": 0.1, "x": x}]) for x in (0.4, 0.8)])
    assert ba.kind == "log10" and ba.value_text(0.4) == "x = 0.4 (0.2512 m/s²)"
    f = level_axis("f", [(s, [{"name": "FocalLengthError", "scale": s}]) for s in (0.95, 1.05)])
    assert f.value_text(1.05) == "×1.05 (+5.0 %)" and f.physical(0.95) == pytest.approx((-5.0, "%"))
    p = level_axis("rate", [(r, [{"name": "Occlusion", "rate": r / 100}]) for r in (10, 30)])
    assert p.label == "occlusion rate p [%]" and p.level_of(0.3) == 30.0
    d = level_axis("dynamics", [(v, [{"name": "Occlusion", "rate": 0.1, "dynamics": v}]) for v in (0.1, 1)])
    assert d.label == "dynamic factor d = F_mask/F_dataset"


def test_results_are_narrow_by_default_and_columns_selectable(tmp_path, capsys):
    from vio_gym.report.table import format_narrow, select_columns

    rows = [dict(r, reason=(r.get("reason") or "") * 10, estimator="vio_gym.testing.scripted:ScriptedReplay",
                 axes=None, failure_time=1.5, duration=3.0, agent_time_total=0.1, frames=61)
            for r in rows_with_failures()]
    columns = list(rows[0])
    text = format_narrow(select_columns(columns, rows, None), rows)
    assert max(len(line) for line in text.splitlines()) <= 140
    assert text.splitlines()[0].split()[:5] == ["run_id", "status", "label", "protocol", "point"]
    assert "R_IC=2" in text
    assert select_columns(columns, rows, "seed, point") == ["seed", "point"]
    assert select_columns(columns, rows, "all") == columns
    from vio_gym.errors import VioGymError

    with pytest.raises(VioGymError, match="--columns.*'sead'.*did you mean 'seed'"):
        select_columns(columns, rows, "sead")


def test_worst_level_of_the_threshold_rows_uses_human_units():
    from vio_gym.report.page import threshold_display

    rows = rows_with_failures()
    rows += [row(None, s, 0.02, protocol="baseline", parameter=None) for s in (0, 1, 2)]
    # factor 3: +0.8 deg (2.5 x nominal) is tolerated; the default 2 x would fail it, as the card does
    (t,) = threshold_display(analysis.summary_rows(rows, "oat", "penalised_rmse", factor=3.0), {"R_IC": R_IC})
    assert (t["lo_fail"], t["lo_tol"], t["hi_tol"], t["hi_fail"]) == ("-2°", "0°", "+0.8°", "+1.2°")
    assert np.isfinite(float(t["rel"].split()[0]))
