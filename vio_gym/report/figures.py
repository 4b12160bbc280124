"""The paper's figures, drawn with matplotlib's Agg backend into PNG files.

- :func:`sensitivity_grid`: RMSE vs level, one line per estimator, mean +- std over
  seeds shaded, failed runs marked (the paper's 3x3 grid b_a, b_g, R_IC / sigma_a,
  sigma_g, t_IC / f, c_p, k1);
- :func:`heatmap_figure`: occlusion x dynamics RMSE heatmaps, one per estimator;
- :func:`gallery`: the worst run of each parameter, xy plane plus a distance-z inset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vio_gym.atomic import atomic_write  # noqa: E402
from vio_gym.report.analysis import PAPER_GRID, PAPER_LABELS, Curve, Heatmap  # noqa: E402

_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _save(fig, path: Path) -> Path:
    def write(fh):
        fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")

    atomic_write(path, write)
    plt.close(fig)
    return path


def color_of(label: str, labels: Sequence[str]) -> str:
    return _COLORS[sorted(labels).index(label) % len(_COLORS)] if label in labels else "k"


def _grid_layout(parameters: Sequence[str]) -> list[str | None]:
    """Panel order: the paper's 3x3 when any of its parameters is present."""
    if any(p in PAPER_GRID for p in parameters):
        return list(PAPER_GRID)
    return list(parameters)


def _x_of(levels: Sequence[Any]) -> tuple[np.ndarray, list[str] | None]:
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in levels):
        return np.asarray(levels, dtype=float), None
    return np.arange(len(levels), dtype=float), [str(v) for v in levels]


def sensitivity_grid(
    curves: dict[str, list[Curve]],
    path: Path,
    *,
    metric: str,
    parameters: dict[str, dict] | None = None,
    title: str = "",
    layout: Sequence[str] | None = None,
) -> Path:
    """RMSE vs level per parameter (one panel each), one line per estimator label."""
    parameters = parameters or {}
    panels = list(layout) if layout is not None else _grid_layout(list(curves))
    ncols = 3
    nrows = max(1, math.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
    labels = sorted({c.label for cs in curves.values() for c in cs})
    for k, ax in enumerate(axes.flat):
        if k >= len(panels):
            ax.set_visible(False)
            continue
        par = panels[k]
        info = parameters.get(par, {})
        ax.set_title(info.get("label") or PAPER_LABELS.get(par, par), fontsize=10)
        if par not in curves:
            ax.text(0.5, 0.5, "not in this sweep", ha="center", va="center", transform=ax.transAxes, color="0.5")
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        for c in curves[par]:
            col = color_of(c.label, labels)
            x, ticks = _x_of(c.levels)
            mean = np.asarray(c.mean, dtype=float)
            std = np.nan_to_num(np.asarray(c.std, dtype=float))
            ax.plot(x, mean, "-o", color=col, ms=3, lw=1.5, label=c.label)
            ax.fill_between(x, mean - std, mean + std, color=col, alpha=0.2, lw=0)
            fx = [xi for xi, fv in zip(x, c.failed_values) for _ in fv]
            fy = [v if math.isfinite(v) else np.nanmax(mean) for fv in c.failed_values for v in fv]
            if fx:
                ax.scatter(fx, fy, marker="x", color="red", s=30, zorder=5, linewidths=1.2)
            if ticks is not None:
                ax.set_xticks(x, ticks, rotation=45, fontsize=7)
        unit = info.get("unit")
        ax.set_xlabel(f"level [{unit}]" if unit else "level", fontsize=8)
        ax.set_ylabel(f"{metric} [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    handles = [plt.Line2D([], [], color=color_of(lb, labels), marker="o", ms=3, label=lb) for lb in labels]
    handles.append(plt.Line2D([], [], color="red", marker="x", ls="", label="failed run"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 6), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, -0.02))
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return _save(fig, path)


def heatmap_figure(maps: Sequence[Heatmap], path: Path, *, metric: str, title: str = "") -> Path:
    """One RMSE heatmap per estimator (rows: first axis, columns: second axis)."""
    n = max(1, len(maps))
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 3.4 * n), squeeze=False)
    finite = [m.mean[np.isfinite(m.mean)] for m in maps]
    vmax = max((float(f.max()) for f in finite if f.size), default=1.0)
    for ax, hm in zip(axes.flat, maps):
        im = ax.imshow(hm.mean, origin="lower", aspect="auto", cmap="viridis", vmin=0.0, vmax=vmax)
        ax.set_xticks(range(len(hm.col_levels)), [str(v) for v in hm.col_levels], fontsize=7)
        ax.set_yticks(range(len(hm.row_levels)), [str(v) for v in hm.row_levels], fontsize=7)
        ax.set_xlabel(hm.col_axis, fontsize=8)
        ax.set_ylabel(hm.row_axis, fontsize=8)
        ax.set_title(hm.label, fontsize=10)
        for (i, j), v in np.ndenumerate(hm.mean):
            if hm.n[i, j] == 0:
                continue
            txt = "nan" if not math.isfinite(v) else f"{v:.2f}"
            if hm.failed[i, j]:
                txt += f"\n{hm.failed[i, j]}/{hm.n[i, j]} fail"
            ax.text(j, i, txt, ha="center", va="center", fontsize=6,
                    color="w" if not math.isfinite(v) or v < 0.6 * vmax else "k")
        fig.colorbar(im, ax=ax, label=f"{metric} [m]")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _aligned(est: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``est`` positions SE(3)-aligned to ``gt`` (same length)."""
    if len(est) < 3:
        return est
    from vio_gym.metrics import umeyama

    R, t, s = umeyama(est, gt)
    return (s * (np.asarray(R) @ est.T)).T + np.asarray(t).reshape(1, 3)


def gallery(
    panels: Sequence[tuple[str, Any, dict]],
    path: Path,
    *,
    metric: str,
    title: str = "",
    parameters: dict[str, dict] | None = None,
) -> Path:
    """Trajectory gallery: for each (parameter, record, row) the xy plane of ground
    truth and the SE(3)-aligned estimate, with a distance-z inset."""
    parameters = parameters or {}
    by_par = {p: (rec, row) for p, rec, row in panels}
    order = _grid_layout(list(by_par))
    ncols = 3
    nrows = max(1, math.ceil(len(order) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.8 * nrows), squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(order):
            ax.set_visible(False)
            continue
        par = order[k]
        info = parameters.get(par, {})
        name = info.get("label") or PAPER_LABELS.get(par, par)
        if par not in by_par:
            ax.set_title(name, fontsize=9)
            ax.text(0.5, 0.5, "not in this sweep", ha="center", va="center", transform=ax.transAxes, color="0.5")
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        rec, row = by_par[par]
        v = row.get(metric, row.get("ate_rmse"))
        vtxt = f"{v:.3f} m" if isinstance(v, (int, float)) and v is not None else "n/a"
        ax.set_title(f"{name}: level {row.get('level')} seed {row.get('seed')}\n"
                     f"{metric} {vtxt}, {row.get('status')}", fontsize=8)
        est, gt = rec.trajectory, rec.ground_truth
        if est is None or gt is None or len(gt.t) < 2:
            ax.text(0.5, 0.5, "no pose tracked", ha="center", va="center", transform=ax.transAxes, color="0.5")
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        # ground truth is stored at the estimate's times (those inside its span)
        common, i_est, i_gt = np.intersect1d(np.round(est.t, 6), np.round(gt.t, 6), return_indices=True)
        gp = gt.T[i_gt, :3, 3]
        ep = _aligned(est.T[i_est, :3, 3], gp)
        ax.plot(gp[:, 0], gp[:, 1], "k-", lw=1.2, label="ground truth")
        ax.plot(ep[:, 0], ep[:, 1], "-", color="tab:red", lw=1.0, label="estimate")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]", fontsize=7)
        ax.set_ylabel("y [m]", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
        ins = ax.inset_axes((0.58, 0.05, 0.4, 0.3))
        dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gp, axis=0), axis=1))])
        ins.plot(dist, gp[:, 2], "k-", lw=0.8)
        ins.plot(dist, ep[:, 2], "-", color="tab:red", lw=0.7)
        ins.set_xlabel("distance [m]", fontsize=5, labelpad=1)
        ins.set_ylabel("z [m]", fontsize=5, labelpad=1)
        ins.tick_params(labelsize=5, pad=1)
    handles = [plt.Line2D([], [], color="k", label="ground truth"),
               plt.Line2D([], [], color="tab:red", label="estimate (SE(3)-aligned)")]
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8, frameon=False, bbox_to_anchor=(0.5, -0.01))
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return _save(fig, path)
