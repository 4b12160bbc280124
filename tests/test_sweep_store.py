"""The result store: atomic self-describing records, a SQLite index derived from them,
and a repair that undoes whatever a kill left behind."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from vio_gym.errors import StoreError
from vio_gym.sweep.spec import RunRecord, RunSpec
from vio_gym.sweep.store import ResultStore
from vio_gym.trajectory import Trajectory


def spec(seed: int = 0, level: float = 1.0) -> RunSpec:
    return RunSpec(
        sequence="synthetic/tunnel",
        sequence_options={"duration": 3.0},
        estimator="gt_replay",
        perturbations=[{"name": "FocalLengthError", "scale": level}],
        seed=seed,
        tags={"protocol": "oat", "parameter": "f", "level": level, "label": "gt_replay"},
    )


def line(n: int = 20, offset: float = 0.0) -> Trajectory:
    t = np.arange(n) * 0.05
    p = np.column_stack([t, np.zeros(n) + offset, np.zeros(n)])
    return Trajectory.from_pq(t, p, np.tile([0, 0, 0, 1.0], (n, 1)))


def record(s: RunSpec, status: str = "ok", rmse: float = 0.1) -> RunRecord:
    return RunRecord(spec=s, status=status, reason=None if status == "ok" else "lost: no pose",
                     metrics={"ate_rmse": rmse, "coverage": 1.0, "penalised_rmse": float("nan")},
                     started=100.0, finished=101.5, trajectory=line(), ground_truth=line(offset=0.01))


def test_written_record_reads_back_whole(tmp_path):
    store = ResultStore(tmp_path / "out", create=True)
    rec = record(spec())
    store.write(rec)
    back = ResultStore(tmp_path / "out", create=True).load(rec.run_id)
    assert back.spec == rec.spec and back.status == "ok" and back.duration == pytest.approx(1.5)
    assert back.metrics["ate_rmse"] == 0.1 and back.metrics["penalised_rmse"] is None  # NaN -> null
    np.testing.assert_allclose(back.trajectory.T, rec.trajectory.T, atol=1e-9)
    np.testing.assert_allclose(back.ground_truth.positions, rec.ground_truth.positions, atol=1e-9)
    doc = json.loads((tmp_path / "out" / "runs" / rec.run_id / "record.json").read_text())
    assert doc["spec"]["perturbations"] == [{"name": "FocalLengthError", "scale": 1.0}]


def test_rewriting_a_run_replaces_it_and_leaves_no_old_trajectory(tmp_path):
    store = ResultStore(tmp_path, create=True)
    s = spec()
    store.write(record(s, "failed"))
    store.write(record(s, "ok", rmse=0.2))
    assert store.statuses() == {s.run_id: "ok"}
    files = sorted(p.name for p in (tmp_path / "runs" / s.run_id).iterdir())
    assert len(files) == 3 and "record.json" in files  # one trajectory + one ground truth


def test_repair_removes_temporaries_orphans_and_rebuilds_the_index(tmp_path):
    store = ResultStore(tmp_path, create=True)
    a, b, c = spec(0), spec(1), spec(2)
    for s in (a, b):
        store.write(record(s))
    run_a = tmp_path / "runs" / a.run_id
    (run_a / ".record.json.x1y2.tmp").write_text('{"half')          # killed mid-write
    (run_a / "deadbeef.trajectory.tum").write_text("0 0 0 0 0 0 0 1\n")  # attempt never recorded
    (tmp_path / "runs" / c.run_id).mkdir()                            # run started, never finished
    (tmp_path / "runs" / c.run_id / "0badf00d.trajectory.tum").write_text("")
    db = sqlite3.connect(tmp_path / "index.sqlite")
    with db:
        db.execute("DELETE FROM runs WHERE run_id = ?", (b.run_id,))  # killed between record and index
        db.execute("INSERT INTO runs (run_id, status, sequence, estimator, label, seed, finished, metrics, record)"
                   " VALUES ('ghost', 'ok', 's', 'e', 'l', 0, 0, '{}', 'x')")
    db.close()
    fixed = ResultStore(tmp_path, create=True).repair()
    assert (fixed.temporary, fixed.orphans, fixed.indexed, fixed.unindexed) == (1, 2, 1, 1)
    store = ResultStore(tmp_path)
    assert set(store.statuses()) == {a.run_id, b.run_id}
    assert not list(tmp_path.rglob("*.tmp")) and not (tmp_path / "runs" / c.run_id).exists()
    assert sorted(p.name for p in run_a.iterdir()) == sorted(
        ["record.json", *json.loads((run_a / "record.json").read_text())["files"].values()])


def test_a_folder_belongs_to_one_scenario(tmp_path):
    store = ResultStore(tmp_path / "out", create=True)
    store.begin("smoke", None, {"name": "smoke"}, [spec()])
    store.begin("smoke", None, {"name": "smoke"}, [spec()])  # the same scenario again: fine
    with pytest.raises(StoreError, match="belongs to scenario 'smoke'"):
        store.begin("demo", None, {"name": "demo"}, [spec()])


def test_a_foreign_non_empty_folder_is_refused_and_readers_need_a_store(tmp_path):
    (tmp_path / "mine.txt").write_text("x")
    with pytest.raises(StoreError, match="not a vio-gym results folder"):
        ResultStore(tmp_path, create=True)
    with pytest.raises(StoreError, match="does not exist"):
        ResultStore(tmp_path / "nothing")


def test_one_writer_at_a_time(tmp_path):
    store = ResultStore(tmp_path, create=True)
    with store.lock():
        with pytest.raises(StoreError, match="another sweep"):
            with ResultStore(tmp_path, create=True).lock():
                pass
    with store.lock():  # released
        pass


def test_rows_follow_the_plan_and_flatten_metrics(tmp_path):
    store = ResultStore(tmp_path, create=True)
    s0, s1, s2 = spec(0, 0.9), spec(1, 1.1), spec(2, 1.0)
    for s in (s0, s1, s2):
        store.write(record(s, rmse=0.1 + s.seed))
    store.begin("x", None, {"name": "x"}, [s1, s0])  # s2 dropped by an edit of the scenario
    rows = store.rows()
    assert [r["run_id"] for r in rows] == [s1.run_id, s0.run_id]
    assert rows[0]["level"] == 1.1 and rows[0]["ate_rmse"] == pytest.approx(1.1)
    assert len(store.rows(planned_only=False)) == 3


def test_sweep_into_another_scenarios_folder_is_refused_before_touching_it(tmp_path):
    from vio_gym.sweep import parse_scenario, run_sweep

    store = ResultStore(tmp_path, create=True)
    store.begin("other", None, {"name": "other"}, [])
    store.close()
    before = sorted((p.name, p.stat().st_mtime_ns) for p in tmp_path.iterdir())
    s = parse_scenario({"name": "mine", "sequences": ["synthetic/tunnel"], "estimators": ["gt_replay"],
                        "protocols": {"l": {"kind": "list", "runs": [{"label": "x", "perturbations": []}]}}})
    with pytest.raises(StoreError, match="belongs to scenario 'other'"):
        run_sweep(s, tmp_path, progress=False)
    assert sorted((p.name, p.stat().st_mtime_ns) for p in tmp_path.iterdir()) == before
