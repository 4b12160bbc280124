"""Reports of sweeps: the paper's figures (PNG, matplotlib Agg) and tables (HTML, CSV).

``write_report(store)`` reads a results folder (:class:`vio_gym.sweep.ResultStore`) and
writes ``index.html`` with the sensitivity grid, occlusion x dynamics heatmaps,
trajectory galleries and the failure-threshold, coverage and relative-RMSE tables.
"""

from vio_gym.report.page import write_report

__all__ = ["write_report"]
