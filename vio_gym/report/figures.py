"""The paper's figures, drawn with matplotlib's Agg backend into PNG files, so that a
reader cannot be misled by them. Every figure shows only what was swept (one panel per
swept parameter, :func:`grid_shape`: 1 x n up to three, 2 x 2, 2 x 3, 3 x 3) under
constrained layout, and marks failure where the card says failed (the one criterion of
:mod:`vio_gym.metrics.tolerance`):

- :func:`sensitivity_figure` / :func:`sensitivity_grid`: the metric vs level, one line
  per estimator, mean +- std over seeds shaded, in the paper's order (b_a, b_g, R_IC /
  sigma_a, sigma_g, t_IC / f, c_p, k1). Axes carry the quantity and its unit, the
  nominal level is a dotted line, and every run the card does not tolerate is a marker
  in a failure strip at the top of its panel, at its level -- never a value on the
  curve: failed, never initialised, silently diverged, tracked above the bound. A level
  whose mean includes a failed run (the drift-penalised RMSE is defined for them) is
  drawn hollow.
- :func:`heatmap_figure`: occlusion x dynamics heatmaps, one panel per estimator, on a
  shared log colour scale, every cell's number printed with its failures, a red frame on
  every cell the card calls failed (a 1 x 1 grid too).
- :func:`gallery`: the worst run of each parameter (failed runs first, then those the
  card does not tolerate), xy plane over the position error against time on axes scaled
  to it (millimetres stay visible), the failure point and time and the card's bound marked.

All text is drawn with mathtext parsing off (``text.parse_math``): a ``$`` in a name
from a scenario is a character, never TeX.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402
from matplotlib.transforms import ScaledTranslation  # noqa: E402

from vio_gym.atomic import atomic_write  # noqa: E402
from vio_gym.report.analysis import (  # noqa: E402
    FAILURE_AWARE_METRICS,
    PAPER_GRID,
    PAPER_LABELS,
    Curve,
    Heatmap,
    failure_mode,
    outcome,
)
from vio_gym.report.labels import LevelAxis, format_number, metric_label  # noqa: E402

_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]
#: Every figure is built and saved under these settings (no TeX from data).
_RC = {"text.parse_math": False, "axes.formatter.use_mathtext": False}
#: Markers of the failure strip.
FAILED_MARKER = "x"
NEVER_MARKER = "s"
SILENT_MARKER = "v"
#: A run that tracked (status ok) but whose penalised RMSE is above the card's bound.
OVER_MARKER = "d"


def _save(fig: Figure, path: Path) -> Path:
    def write(fh):
        with plt.rc_context(_RC):
            fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")

    atomic_write(path, write)
    plt.close(fig)
    return path


def color_of(label: str, labels: Sequence[str]) -> str:
    return _COLORS[sorted(labels).index(label) % len(_COLORS)] if label in labels else "k"


def _grid_layout(parameters: Sequence[str]) -> list[str]:
    """Panel order: the swept parameters only, the paper's in its 3x3 grid's order
    (b_a, b_g, R_IC / sigma_a, sigma_g, t_IC / f, c_p, k1), then the others as given."""
    present = list(dict.fromkeys(parameters))
    return [p for p in PAPER_GRID if p in present] + [p for p in present if p not in PAPER_GRID]


def grid_shape(n: int) -> tuple[int, int]:
    """Rows and columns of ``n`` panels: 1 x n up to three, 2 x 2 for four, then three
    columns (2 x 3 for five or six, 3 x 3 for seven to nine)."""
    if n <= 3:
        return 1, max(1, n)
    if n == 4:
        return 2, 2
    return math.ceil(n / 3), 3


def _x_of(levels: Sequence[Any]) -> tuple[np.ndarray, list[str] | None]:
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in levels):
        return np.asarray(levels, dtype=float), None
    return np.arange(len(levels), dtype=float), [str(v) for v in levels]


def _plain(v: float, _pos: Any = None) -> str:
    """Tick labels of log axes as plain numbers (0.01, 0.1, 1, 10)."""
    return f"{v:g}"


def _axis_of(par: str, axes: Mapping[str, LevelAxis] | None, info: Mapping[str, Any]) -> LevelAxis:
    if axes and par in axes:
        return axes[par]
    return LevelAxis(key=par, name=info.get("label") or PAPER_LABELS.get(par, par), unit=str(info.get("unit") or ""))


def _panels(fig_height: float, order: Sequence[str], present: Any, width: float = 4.4) -> tuple[Figure, list]:
    """One panel per name of ``order`` that ``present`` holds (a parameter that was not
    swept gets none), laid out by :func:`grid_shape` under constrained layout:
    ``(figure, [(ax, name)])``."""
    names = [p for p in order if p in present]
    nrows, ncols = grid_shape(len(names))
    fig, grid = plt.subplots(nrows, ncols, figsize=(width * ncols, fig_height * nrows + 1.2), squeeze=False,
                             layout="constrained")
    out = []
    for k, ax in enumerate(grid.flat):
        if k >= len(names):
            ax.remove()
            continue
        out.append((ax, names[k]))
    return fig, out


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` broken into lines that fit ``width_in`` inches at ``fontsize`` points
    (an average glyph is about 0.55 em wide)."""
    import textwrap

    chars = max(20, int(width_in * 72.0 / (0.55 * fontsize)))
    return "\n".join(textwrap.fill(line, chars) for line in text.split("\n"))


def _use_log(values: Sequence[float]) -> bool:
    v = np.asarray([x for x in values if math.isfinite(x) and x > 0], dtype=float)
    return v.size >= 2 and float(v.max()) > 10.0 * float(v.min())


def sensitivity_figure(
    curves: dict[str, list[Curve]],
    *,
    metric: str,
    parameters: Mapping[str, Mapping[str, Any]] | None = None,
    axes: Mapping[str, LevelAxis] | None = None,
    nominals: Mapping[str, float | None] | None = None,
    title: str = "",
    layout: Sequence[str] | None = None,
    criterion: Any = None,
) -> Figure:
    """The metric vs level per parameter (one panel each, only the swept parameters,
    :func:`grid_shape`), one line per estimator label.

    Args:
        curves: ``{parameter: [Curve, ...]}`` (:func:`vio_gym.report.analysis.curves`).
        metric: the metric plotted (its human label and unit go on the y axes).
        parameters: the scenario's parameter entries (``label``, ``unit``), a fallback
            for parameters without an entry in ``axes``.
        axes: how to read each parameter's levels (:func:`vio_gym.report.labels.level_axis`).
        nominals: the nominal level of each parameter (a dotted line).
        layout: panel order (default: :func:`_grid_layout`, the paper's order).
        criterion: the card's :class:`~vio_gym.metrics.tolerance.Criterion` the curves'
            ``n_over`` were counted with (:func:`vio_gym.report.analysis.curves`), stated
            in the title; None: not stated.

    Artists carry ``gid`` s a test can find: ``nominal`` (the line), ``failed``,
    ``never-initialised`` and ``over-bound`` (the strip's markers, x = level), ``mean``
    (the lines).
    """
    parameters = parameters or {}
    nominals = nominals or {}
    panels = list(layout) if layout is not None else _grid_layout(list(curves))
    labels = sorted({c.label for cs in curves.values() for c in cs})
    if criterion is None:
        criterion = next((c.criterion for cs in curves.values() for c in cs if c.criterion is not None), None)
    with plt.rc_context(_RC):
        fig, shown = _panels(3.5, panels, curves)
        for ax, par in shown:
            lax = _axis_of(par, axes, parameters.get(par, {}))
            ax.set_title(_wrap(lax.title, 4.2, 10), fontsize=10)
            _sensitivity_panel(ax, curves[par], labels, lax, nominals.get(par), metric)
        handles = [plt.Line2D([], [], color=color_of(lb, labels), marker="o", ms=4, label=lb) for lb in labels]
        handles += [
            plt.Line2D([], [], color="0.3", marker="o", mfc="white", ls="", label="mean includes failed runs"),
            plt.Line2D([], [], color="0.2", marker=FAILED_MARKER, ls="", label="failed run (n/seeds)"),
            plt.Line2D([], [], color="0.2", marker=NEVER_MARKER, mfc="none", ls="", label="never initialised"),
            plt.Line2D([], [], color="0.2", marker=SILENT_MARKER, mfc="none", ls="",
                       label="reported OK, silently diverged"),
            plt.Line2D([], [], color="0.2", marker=OVER_MARKER, mfc="none", ls="",
                       label="tracked, above the card's bound"),
            plt.Line2D([], [], color="0.35", ls=":", label="nominal level"),
        ]
        ncols = grid_shape(len(shown))[1]
        fig.legend(handles=handles, loc="outside lower center", ncol=max(2, min(len(handles), 2 * ncols)),
                   fontsize=8, frameon=False)
        how = ("failed runs enter the mean with their drift penalty"
               if metric in FAILURE_AWARE_METRICS else "failed runs are left out of the mean")
        head = f"{title}\n" if title else ""
        crit = (f"\nmarkers at the top: runs the card does not tolerate (tolerated: {criterion.describe()})"
                if criterion is not None else "")
        fig.suptitle(_wrap(f"{head}{metric_label(metric)}: mean ± std over seeds; {how}{crit}", 4.4 * ncols, 10),
                     fontsize=10)
    return fig


def _sensitivity_panel(ax, cs: Sequence[Curve], labels: Sequence[str], lax: LevelAxis,
                       nominal: float | None, metric: str) -> None:
    finite: list[float] = []
    for c in cs:
        for m, s in zip(c.mean, c.std):
            if math.isfinite(m):
                finite += [m, m + s] if math.isfinite(s) else [m]
    log = _use_log(finite)
    xs_all: list[float] = []
    ticks: list[str] | None = None
    for c in cs:
        col = color_of(c.label, labels)
        x, ticks = _x_of(c.levels)
        xs_all.extend(x.tolist())
        mean = np.asarray(c.mean, dtype=float)
        std = np.nan_to_num(np.asarray(c.std, dtype=float))
        ax.plot(x, mean, "-", color=col, lw=1.5, label=c.label, gid="mean")
        lo = mean - std
        if log:
            lo = np.where(lo > 0, lo, mean)
        ax.fill_between(x, lo, mean + std, color=col, alpha=0.18, lw=0)
        clean = np.asarray([nf == 0 for nf in c.n_failed])
        ok = np.isfinite(mean)
        ax.plot(x[ok & clean], mean[ok & clean], "o", color=col, ms=4, ls="")
        ax.plot(x[ok & ~clean], mean[ok & ~clean], "o", color=col, mfc="white", ms=5, ls="", gid="mean-with-failures")
    ax.set_yscale("log" if log else "linear")
    if log:
        ax.yaxis.set_major_formatter(FuncFormatter(_plain))
        ax.yaxis.set_minor_formatter(NullFormatter())
    vals = [v for v in finite if math.isfinite(v) and (v > 0 or not log)]
    top = max(vals) if vals else 1.0
    bottom = min(vals) if vals else 0.0
    # room above the data for the failure strip (one row per estimator)
    rows = len(cs)
    frac = 0.72 - 0.05 * max(rows - 1, 0)
    if log:
        lo = bottom / 1.5
        ax.set_ylim(lo, lo * (top / lo) ** (1.0 / frac))
    else:
        lo = min(0.0, bottom)
        ax.set_ylim(lo, lo + (top - lo) / frac if top > lo else 1.0)
    strip = ax.get_xaxis_transform()
    for k, c in enumerate(cs):
        col = color_of(c.label, labels)
        x, _ = _x_of(c.levels)
        y = 0.95 - 0.075 * k
        zero = [0] * len(x)
        kinds = [  # (counts per level, marker, filled, gid): side by side where several meet at a level
            ([nf - nn for nf, nn in zip(c.n_failed, c.n_never)], FAILED_MARKER, True, "failed"),
            (c.n_never, NEVER_MARKER, False, "never-initialised"),
            (c.n_silent or zero, SILENT_MARKER, False, "silent-divergence"),
            (c.n_over or zero, OVER_MARKER, False, "over-bound"),
        ]
        slot = [0] * len(x)  # markers drawn so far at each level
        for counts, marker, filled, gid in kinds:
            by_shift: dict[int, list[float]] = {}
            for i, (xi, cnt) in enumerate(zip(x, counts)):
                if cnt > 0:
                    by_shift.setdefault(slot[i], []).append(float(xi))
                    slot[i] += 1
            for shift, xs in by_shift.items():
                tr = strip + ScaledTranslation(7.0 * shift / 72.0, 0.0, ax.figure.dpi_scale_trans)
                style = dict(color=col, s=34, linewidths=1.5) if filled else \
                    dict(facecolors="none", edgecolors=col, s=30, linewidths=1.3)
                ax.scatter(xs, [y] * len(xs), marker=marker, transform=tr, zorder=5, gid=gid, clip_on=False,
                           **style)
        for i, (xi, nf, no, n) in enumerate(zip(x, c.n_failed, c.n_over or zero, c.n)):
            if nf + no and n > 1:
                ax.annotate(f"{nf + no}/{n}", (xi, y), xycoords=strip, xytext=(7 * slot[i], 0),
                            textcoords="offset points", ha="left", va="center", fontsize=6, color=col)
    if nominal is not None and ticks is None:
        ax.axvline(float(nominal), ls=":", color="0.35", lw=1.0, gid="nominal", zorder=1)
        ax.text(float(nominal), 0.01, " nominal", transform=strip, rotation=90, ha="left", va="bottom",
                fontsize=6, color="0.35")
    if ticks is not None:
        ax.set_xticks(range(len(ticks)), ticks, rotation=45, fontsize=7)
    else:
        levels = sorted(set(xs_all))
        names = [format_number(v) for v in levels]
        xlabel = lax.label
        if lax.kind == "log10" and lax.base is not None:
            # the level x over the quantity it gives, so a reader needs no arithmetic
            names = [f"{n}\n{lax.physical(v)[0]:.2g}" for n, v in zip(names, levels)]
            xlabel = f"{lax.title}: level x (top), |{lax.symbol or lax.name}| = {format_number(lax.base)}·10^x " \
                     f"[{lax.base_unit}] (below)"
        ax.set_xticks(levels, names, rotation=45 if len(levels) > 6 else 0)
    ax.set_xlabel(xlabel if ticks is None else lax.label, fontsize=8)
    ax.set_ylabel(metric_label(metric) + (" (log)" if log else ""), fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def sensitivity_grid(
    curves: dict[str, list[Curve]],
    path: Path,
    *,
    metric: str,
    parameters: Mapping[str, Mapping[str, Any]] | None = None,
    axes: Mapping[str, LevelAxis] | None = None,
    nominals: Mapping[str, float | None] | None = None,
    title: str = "",
    layout: Sequence[str] | None = None,
    criterion: Any = None,
) -> Path:
    """:func:`sensitivity_figure`, written to ``path`` (PNG)."""
    return _save(sensitivity_figure(curves, metric=metric, parameters=parameters, axes=axes, nominals=nominals,
                                    title=title, layout=layout, criterion=criterion), path)


def heatmap_figure_of(
    maps: Sequence[Heatmap],
    *,
    metric: str,
    axes: Mapping[str, LevelAxis] | None = None,
    title: str = "",
    stacked: bool = False,
) -> Figure:
    """One panel per estimator (rows: the first axis, columns: the second) on one shared
    log colour scale, side by side (or ``stacked`` one above the other, as the paper's
    figure is); each cell prints its mean and its failed runs (``✗ k/n failed``;
    ``k/n never initialised``), grey where no run has a value. A red frame (gid
    ``failed-cell``) marks every cell with a run the card's criterion does not tolerate
    (``Heatmap.not_tolerated``: failed, diverged or above its bound), a 1 x 1 grid too.
    Cell texts carry the gid ``cell``; the image's norm is a
    :class:`matplotlib.colors.LogNorm`."""
    axes = axes or {}
    n = max(1, len(maps))
    finite = [float(v) for m in maps for v in m.mean.ravel() if math.isfinite(v) and v > 0]
    vmin = min(finite, default=0.01)
    vmax = max(finite, default=1.0)
    if not vmax > vmin:
        vmin, vmax = vmin / 2.0, vmax * 2.0
    norm = mcolors.LogNorm(vmin=vmin, vmax=vmax)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.82")
    with plt.rc_context(_RC):
        width = 4.8 if not maps else max(4.2, 0.95 * len(maps[0].col_levels) + 1.6)
        height = 3.6 if not maps else max(3.0, 0.62 * len(maps[0].row_levels) + 1.6)
        shape, size = ((n, 1), (width + 1.0, height * n + 0.6)) if stacked else ((1, n), (width * n + 1.0, height + 0.6))
        fig, grid = plt.subplots(*shape, figsize=size, squeeze=False, layout="constrained")
        im = None
        for ax, hm in zip(grid.flat, maps):
            ra = axes.get(hm.row_axis) or LevelAxis(hm.row_axis, hm.row_axis)
            ca = axes.get(hm.col_axis) or LevelAxis(hm.col_axis, hm.col_axis)
            data = np.where(np.isfinite(hm.mean) & (hm.mean > 0), hm.mean, np.nan)
            im = ax.imshow(np.ma.masked_invalid(data), origin="lower", aspect="auto", cmap=cmap, norm=norm)
            ax.set_xticks(range(len(hm.col_levels)), [ca.value_text(v) for v in hm.col_levels], fontsize=7)
            ax.set_yticks(range(len(hm.row_levels)), [ra.value_text(v) for v in hm.row_levels], fontsize=7)
            ax.set_xlabel(ca.label, fontsize=8)
            ax.set_ylabel(ra.label, fontsize=8)
            ax.set_title(hm.label, fontsize=10)
            never = hm.never if hm.never is not None else np.zeros_like(hm.failed)
            silent = hm.silent if hm.silent is not None else np.zeros_like(hm.failed)
            untol = hm.not_tolerated if hm.not_tolerated is not None else hm.failed
            for (i, j), v in np.ndenumerate(hm.mean):
                if hm.n[i, j] == 0:
                    ax.text(j, i, "no run", ha="center", va="center", fontsize=6, color="0.3", gid="cell")
                    continue
                lines = [f"{float(v):.3g} m" if math.isfinite(v) else "no value"]
                nf, nn = int(hm.failed[i, j]) - int(never[i, j]), int(never[i, j])
                if nf:
                    lines.append(f"✗ {nf}/{hm.n[i, j]} failed")
                if nn:
                    lines.append(f"{nn}/{hm.n[i, j]} never init.")
                ns = int(silent[i, j])
                if ns:
                    lines.append(f"⚠ {ns}/{hm.n[i, j]} diverged")
                nt = int(untol[i, j])
                if nt > int(hm.failed[i, j]) + ns:
                    lines.append(f"✗ {nt}/{hm.n[i, j]} not tolerated")
                ax.text(j, i, "\n".join(lines), ha="center", va="center", fontsize=6.5, gid="cell",
                        color=_text_color(cmap, norm, v), fontweight="bold" if nf or nn or ns or nt else "normal")
                if nf or nn or nt:  # every cell the card calls failed, by the card's criterion
                    ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="red", lw=2.0,
                                               gid="failed-cell", clip_on=False, zorder=3))
                if ns:  # diverged cells: a dashed orange frame (inside a red one if they failed)
                    ax.add_patch(plt.Rectangle((j - 0.42, i - 0.42), 0.84, 0.84, fill=False, ec="orange", lw=1.4,
                                               ls="--", gid="silent-cell"))
        if im is not None:
            cb = fig.colorbar(im, ax=list(grid.flat), fraction=0.04, pad=0.02)
            cb.set_label(metric_label(metric) + " (log scale)", fontsize=8)
            if vmax / vmin < 10.0:  # less than a decade: no power of ten to label
                cb.set_ticks(np.geomspace(vmin, vmax, 4))
            cb.ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _p: f"{v:.3g}"))
            cb.ax.yaxis.set_minor_formatter(NullFormatter())
            cb.ax.tick_params(labelsize=7)
        head = f"{title}\n" if title else ""
        how = ("failed runs enter the mean with their drift penalty" if metric in FAILURE_AWARE_METRICS
               else "failed runs are left out of the mean")
        crit = next((m.criterion for m in maps if m.criterion is not None), None)
        red = (f"a run the card does not tolerate (tolerated: {crit.describe()})" if crit is not None
               else "failed runs")
        fig.suptitle(_wrap(f"{head}mean over seeds per cell; red frame: {red}; dashed orange: diverged runs "
                           f"(declared or silent); {how}", size[0], 9), fontsize=9)
    return fig


def heatmap_figure(maps: Sequence[Heatmap], path: Path, *, metric: str,
                   axes: Mapping[str, LevelAxis] | None = None, title: str = "", stacked: bool = False) -> Path:
    """:func:`heatmap_figure_of`, written to ``path`` (PNG)."""
    return _save(heatmap_figure_of(maps, metric=metric, axes=axes, title=title, stacked=stacked), path)


def _text_color(cmap, norm, v: float) -> str:
    if not math.isfinite(v) or v <= 0:
        return "k"
    r, g, b, _ = cmap(norm(v))
    return "k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w"


def _aligned(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``est`` positions SE(3)-aligned to ``gt`` (same length); fewer than three poses,
    or poses that do not span a plane (a line, one point), are only shifted onto the
    ground truth's centroid: there is no rotation to find."""
    if len(est) == 0:
        return est
    from vio_gym.metrics import DegenerateAlignment, umeyama

    if len(est) >= 3:
        try:
            R, t, s = umeyama(est, gt)
            out = (s * (np.asarray(R) @ est.T)).T + np.asarray(t).reshape(1, 3)
            if np.all(np.isfinite(out)):
                return out
        except DegenerateAlignment:
            pass
    return est - est.mean(axis=0) + gt.mean(axis=0) if len(est) >= 3 else est


def gallery_figure(
    panels: Sequence[tuple[str, Any, dict]],
    *,
    metric: str,
    title: str = "",
    parameters: Mapping[str, Mapping[str, Any]] | None = None,
    axes: Mapping[str, LevelAxis] | None = None,
) -> Figure:
    """Trajectory gallery, one cell per swept parameter (:func:`grid_shape`): for each
    (parameter, record, row) the xy plane of ground truth and the SE(3)-aligned estimate
    (gid ``xy``) over the position error against time on axes scaled to the error
    (gid ``error``; mm when it stays below 0.1 m), so a millimetre error is as visible as
    a metre's, with its ATE RMSE (gid ``rmse``) and, when the row carries the card's
    verdict (:func:`vio_gym.report.analysis.worst_runs`), the card's bound (gid ``bound``).
    A failed run's title says so, and so does a run the card does not tolerate; a failure
    point (gid ``failure-point``) and failure time (gid ``failure-time``) are marked; a run
    without a pose says why there is nothing to draw."""
    parameters = parameters or {}
    by_par = {p: (rec, row) for p, rec, row in panels}
    names = _grid_layout(list(by_par))
    nrows, ncols = grid_shape(len(names))
    with plt.rc_context(_RC):
        fig = plt.figure(figsize=(4.4 * ncols, 4.6 * nrows + 1.0), layout="constrained")
        outer = fig.add_gridspec(nrows, ncols)
        for k, par in enumerate(names):
            sub = outer[k // ncols, k % ncols].subgridspec(2, 1, height_ratios=(1.7, 1.0))
            ax, err = fig.add_subplot(sub[0]), fig.add_subplot(sub[1])
            rec, row = by_par[par]
            _gallery_panel(ax, err, _axis_of(par, axes, parameters.get(par, {})), rec, row, metric)
        handles = [plt.Line2D([], [], color="k", label="ground truth"),
                   plt.Line2D([], [], color="tab:red", label="estimate (SE(3)-aligned); below: its position error"),
                   plt.Line2D([], [], color="red", marker="X", ls="", ms=7, label="failure point / time"),
                   plt.Line2D([], [], color="tab:red", ls=":", label="its ATE RMSE"),
                   plt.Line2D([], [], color="0.25", ls="--", label="the card's bound on the penalised RMSE")]
        fig.legend(handles=handles, loc="outside lower center", ncol=3 if ncols > 1 else 1, fontsize=8,
                   frameon=False)
        if title:
            fig.suptitle(_wrap(title, 4.4 * ncols, 11), fontsize=11)
    return fig


def _no_pose(ax, err, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="#b00", fontsize=8,
            gid="no-pose")
    for a in (ax, err):
        a.set_xticks([])
        a.set_yticks([])
    err.set_visible(False)


def _gallery_panel(ax, err, lax: LevelAxis, rec: Any, row: dict, metric: str) -> None:
    v = row.get(metric, row.get("ate_rmse"))
    vtxt = f"{metric_label(metric).split(' [')[0]} {v:.3g} m" if isinstance(v, (int, float)) and v is not None \
        and math.isfinite(v) else "no value"
    kind = outcome(row)
    if row.get("status") == "failed":
        when = row.get("failure_time")
        if kind == "never initialised":
            state = "FAILED: never initialised"  # the reason below says within how long
        else:
            at = f" at {when:.2f} s" if isinstance(when, (int, float)) else ""
            state = f"FAILED ({failure_mode(row)}{at})"
    else:
        state = "tracked to the end" + (" (silent divergence)" if row.get("silent_divergence") is True else "")
        if row.get("tolerated") is False:  # the card's verdict (analysis.worst_runs): it says failed
            state = f"NOT TOLERATED ({row.get('not_tolerated_why') or 'by the card'}); {state}"
    bad = row.get("status") == "failed" or row.get("tolerated") is False
    head = f"{lax.title}: {lax.value_text(row.get('level'))}, seed {row.get('seed')}"
    ax.set_title(_wrap(f"{head}\n{state}; {vtxt}", 4.2, 8), fontsize=8, color="#b00" if bad else "k")
    est, gt = rec.trajectory, rec.ground_truth
    if est is None or gt is None or len(gt.t) < 2:
        why = "never initialised" if kind == "never initialised" else "no pose to draw"
        reason = str(row.get("reason") or "")
        short = reason if len(reason) <= 160 else reason[:157] + "..."
        _no_pose(ax, err, f"{why}: no pose to draw\n" + _wrap(short, 3.6, 8))
        return
    # ground truth is stored at the estimate's times (those inside its span)
    common, i_est, i_gt = np.intersect1d(np.round(est.t, 6), np.round(gt.t, 6), return_indices=True)
    if len(common) == 0:
        _no_pose(ax, err, "no pose at a ground-truth time: nothing to draw")
        return
    gp = gt.T[i_gt, :3, 3]
    ep = _aligned(est.T[i_est, :3, 3], gp)
    ax.plot(gp[:, 0], gp[:, 1], "k-", lw=1.2, label="ground truth")
    ax.plot(ep[:, 0], ep[:, 1], "-", color="tab:red", lw=1.0, label="estimate")
    tf = row.get("failure_time")
    failed_at = row.get("status") == "failed" and isinstance(tf, (int, float)) and math.isfinite(tf)
    if failed_at:
        i = int(np.clip(np.searchsorted(common, tf, side="right") - 1, 0, len(common) - 1))
        ax.plot([ep[i, 0]], [ep[i, 1]], marker="X", color="red", ms=9, ls="", gid="failure-point", zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]", fontsize=7, labelpad=1)
    ax.set_ylabel("y [m]", fontsize=7, labelpad=1)
    ax.tick_params(labelsize=6)
    ax.grid(alpha=0.3)
    ax.set_gid("xy")
    # the error over time, on axes of its own size
    e = np.linalg.norm(ep - gp, axis=1)
    t0 = float(common[0]) if common[0] > 1e5 else 0.0  # a Unix clock (EuRoC): time since the first pose
    top = float(np.max(e)) if e.size and np.all(np.isfinite(e)) else 0.0
    mm = top < 0.1
    k = 1000.0 if mm else 1.0
    err.plot(common - t0, e * k, "-", color="tab:red", lw=1.0)
    bound = row.get("tolerance_bound")
    if isinstance(bound, (int, float)) and math.isfinite(bound) and bound > 0:
        # the card's bound on the (penalised) RMSE beside this run's ATE RMSE
        err.axhline(bound * k, color="0.25", ls="--", lw=0.9, gid="bound")
        top = max(top, float(bound))
    rmse = float(np.sqrt(np.mean(e ** 2))) if e.size else math.nan
    if math.isfinite(rmse):
        err.axhline(rmse * k, color="tab:red", ls=":", lw=0.9, gid="rmse")
    err.set_ylim(0.0, max(top * k * 1.15, 1e-3 * k))
    err.set_xlim(float(common[0] - t0), float(max(common[-1], tf if failed_at else common[-1]) - t0))
    if failed_at:
        err.axvline(float(tf) - t0, color="red", ls="--", lw=1.0, gid="failure-time")
    err.set_xlabel("time since the first pose [s]" if t0 else "time [s]", fontsize=7, labelpad=1)
    err.set_ylabel(f"position error [{'mm' if mm else 'm'}]", fontsize=7, labelpad=1)
    err.tick_params(labelsize=6)
    err.grid(alpha=0.3)
    err.set_gid("error")


def gallery(
    panels: Sequence[tuple[str, Any, dict]],
    path: Path,
    *,
    metric: str,
    title: str = "",
    parameters: Mapping[str, Mapping[str, Any]] | None = None,
    axes: Mapping[str, LevelAxis] | None = None,
) -> Path:
    """:func:`gallery_figure`, written to ``path`` (PNG)."""
    return _save(gallery_figure(panels, metric=metric, title=title, parameters=parameters, axes=axes), path)
