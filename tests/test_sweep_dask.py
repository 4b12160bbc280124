"""Dask: the smoke scenario on a real LocalCluster (scheduler and worker processes on
loopback) gives the same results table as the local process pool; Ray likewise when it
is installed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vio_gym.sweep import ResultStore, load_scenario, run_sweep

ROOT = Path(__file__).resolve().parents[1]
#: Columns that describe the outcome (not when or how long it ran).
OUTCOME = ("run_id", "status", "reason", "label", "protocol", "parameter", "level", "axes", "seed",
           "ate_rmse", "penalised_rmse", "coverage", "final_ate_rmse", "frames_ok")


def outcome_table(out: Path) -> list[tuple]:
    with ResultStore(out) as store:
        rows = store.rows()
    table = []
    for r in rows:
        cells = []
        for c in OUTCOME:
            v = r.get(c)
            cells.append(round(v, 9) if isinstance(v, float) and math.isfinite(v) else v)
        table.append(tuple(str(x) for x in cells))
    return sorted(table)


def warm_frame_cache(duration: float) -> None:
    """Render the tunnel's frames once here, so run processes read them from the cache."""
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()


@pytest.fixture(scope="module")
def process_table(tmp_path_factory) -> list[tuple]:
    warm_frame_cache(3.0)
    out = tmp_path_factory.mktemp("process") / "out"
    summary = run_sweep(load_scenario(ROOT / "scenarios" / "smoke.yaml"), out, workers=2, progress=False)
    assert summary.executed == summary.planned and summary.errors == 0
    return outcome_table(out)


@pytest.mark.slow
def test_dask_local_cluster_gives_the_process_pool_table(process_table, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)  # a dask-scratch-space would land here, never in the repo
    out = tmp_path / "out"
    summary = run_sweep(load_scenario(ROOT / "scenarios" / "smoke.yaml"), out, executor="dask",
                        workers=2, progress=False)
    assert summary.executed == summary.planned
    assert outcome_table(out) == process_table
    assert not (tmp_path / "dask-scratch-space").exists()


@pytest.mark.slow
def test_ray_gives_the_process_pool_table(process_table, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "out"
    run_sweep(load_scenario(ROOT / "scenarios" / "smoke.yaml"), out, executor="ray", workers=2,
              progress=False)
    assert outcome_table(out) == process_table
