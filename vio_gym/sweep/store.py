"""The result store: one folder per sweep, one self-describing record per run.

Layout of a results folder::

    OUT/
      store.json                  what this folder is (format, scenario name)
      scenario.yaml               the scenario as last run (its source, verbatim)
      plan.json                   the runs of the last sweep: ids and specs
      index.sqlite                one row per finished run (the table of results)
      runs/<run_id>/record.json   the run: spec, status, reason, metrics, diagnostics,
                                  perturbation spec, versions, times (the resume marker)
      runs/<run_id>/<token>.trajectory.tum     the estimate (T_W_B), TUM
      runs/<run_id>/<token>.ground_truth.tum   ground truth at the estimate's times

Every file is written atomically, trajectories before the record that names them, so
a process killed at any moment leaves either no record or a whole one. The record
files are the truth; the SQLite index is derived from them and :meth:`repair` rebuilds
what a kill left out of it, and deletes temporary and orphaned files. One writer at a
time: :meth:`ResultStore.lock` takes an exclusive lock on ``OUT/.lock``.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import secrets
import shutil
import sqlite3
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError, TrajectoryError
from vio_gym.sweep.spec import RunRecord, RunSpec
from vio_gym.trajectory import Trajectory

FORMAT = "vio_gym-results/1"

#: Columns of the results table, in order (metrics follow as their own columns).
BASE_COLUMNS = (
    "run_id",
    "status",
    "reason",
    "sequence",
    "estimator",
    "label",
    "protocol",
    "parameter",
    "level",
    "axes",
    "seed",
    "failure_time",
    "duration",
)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    reason TEXT,
    sequence TEXT NOT NULL,
    estimator TEXT NOT NULL,
    label TEXT NOT NULL,
    protocol TEXT,
    parameter TEXT,
    level TEXT,
    axes TEXT,
    seed INTEGER NOT NULL,
    failure_time REAL,
    duration REAL,
    finished REAL NOT NULL,
    metrics TEXT NOT NULL,
    record TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_status ON runs(status);
"""


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=False, default=str)


class ResultStore:
    """A results folder (see the module docstring for its layout).

    Args:
        root: the folder.
        create: create the folder if it does not exist (a sweep does; readers do not).
    """

    def __init__(self, root: str | os.PathLike[str], *, create: bool = False) -> None:
        self.root = Path(root)
        meta = self.root / "store.json"
        if not meta.exists():
            if not create:
                what = "does not exist" if not self.root.exists() else "is not a vio-gym results folder (no store.json)"
                raise StoreError(what, file=self.root)
            if self.root.exists() and any(self.root.iterdir()):
                raise StoreError(
                    "folder exists, is not empty and is not a vio-gym results folder; "
                    "choose another --out",
                    file=self.root,
                )
            atomic_write(meta, _json({"format": FORMAT, "scenario": None}))
        self._create = create
        self._db: sqlite3.Connection | None = None

    # -- folder ---------------------------------------------------------------------
    @property
    def runs_dir(self) -> Path:
        return self.root / "runs"

    def _meta(self) -> dict[str, Any]:
        path = self.root / "store.json"
        try:
            meta = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise StoreError(f"cannot read ({exc})", file=path) from None
        if meta.get("format") != FORMAT:
            raise StoreError(f"unknown results format {meta.get('format')!r}", file=path, field="format")
        return meta

    def _connect(self) -> sqlite3.Connection:
        if self._db is None:
            path = self.root / "index.sqlite"
            if not path.exists() and not self._create:
                raise StoreError("results folder has no index.sqlite", file=self.root)
            self.root.mkdir(parents=True, exist_ok=True)
            try:
                self._db = sqlite3.connect(path, timeout=30.0)
                self._db.executescript(_SCHEMA)
            except sqlite3.DatabaseError as exc:
                raise StoreError(f"index is corrupt ({exc}); delete it and rerun to rebuild", file=path) from None
        return self._db

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the folder's writer lock (refuses a second sweep writing the same folder)."""
        self.root.mkdir(parents=True, exist_ok=True)
        fh = open(self.root / ".lock", "a+b")
        try:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise StoreError("another sweep is writing this results folder", file=self.root) from None
            yield
        finally:
            fh.close()

    def check_owner(self, scenario_name: str) -> dict[str, Any]:
        """Raise StoreError if this folder belongs to another scenario (touches nothing)."""
        meta = self._meta()
        if meta.get("scenario") not in (None, scenario_name):
            raise StoreError(
                f"results folder belongs to scenario {meta.get('scenario')!r}, not "
                f"{scenario_name!r}; choose another --out",
                file=self.root,
            )
        return meta

    def begin(self, scenario_name: str, scenario_text: str | None, summary: dict, specs: list[RunSpec]) -> None:
        """Record which scenario this folder belongs to and the runs of this sweep.

        A folder belongs to one scenario name: another raises StoreError.
        """
        meta = self.check_owner(scenario_name)
        if meta.get("scenario") is None:
            atomic_write(self.root / "store.json", _json({"format": FORMAT, "scenario": scenario_name}))
        if scenario_text is not None:
            atomic_write(self.root / "scenario.yaml", scenario_text)
        plan = {"scenario": summary, "runs": [{"run_id": s.run_id, "spec": s.to_dict()} for s in specs]}
        atomic_write(self.root / "plan.json", _json(plan))
        self._connect()

    def plan(self) -> dict[str, Any]:
        """The plan of the last sweep (``scenario`` summary and ``runs``), or {}."""
        path = self.root / "plan.json"
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise StoreError(f"cannot read ({exc})", file=path) from None

    # -- records ----------------------------------------------------------------------
    def write(self, record: RunRecord) -> Path:
        """Write a finished run: trajectories, then the record, then its index row."""
        run_dir = self.runs_dir / record.run_id
        run_dir.mkdir(parents=True, exist_ok=True)
        token = secrets.token_hex(4)
        files: dict[str, str] = {}
        for key, traj in (("trajectory", record.trajectory), ("ground_truth", record.ground_truth)):
            if traj is not None and len(traj.t) > 0:
                name = f"{token}.{key}.tum"
                traj.to_tum(run_dir / name)
                files[key] = name
        doc = record.to_json_dict()
        doc["files"] = files
        path = atomic_write(run_dir / "record.json", _json(doc))
        self._index(doc, path)
        self._remove_orphans(run_dir, files.values())
        return path

    def _index(self, doc: dict[str, Any], path: Path) -> None:
        spec = doc["spec"]
        tags = spec.get("tags", {})
        level = tags.get("level")
        row = (
            doc["run_id"],
            doc["status"],
            doc.get("reason"),
            spec["sequence"],
            spec["estimator"],
            tags.get("label", spec["estimator"]),
            tags.get("protocol"),
            tags.get("parameter"),
            None if level is None else _json(level),
            None if tags.get("axes") is None else _json(tags["axes"]),
            spec["seed"],
            doc.get("failure_time"),
            doc.get("duration"),
            doc.get("finished", 0.0),
            _json(doc.get("metrics", {})),
            str(path.relative_to(self.root)),
        )
        db = self._connect()
        with db:
            db.execute(f"INSERT OR REPLACE INTO runs VALUES ({','.join('?' * len(row))})", row)

    @staticmethod
    def _remove_orphans(run_dir: Path, keep: Iterable[str]) -> None:
        keep = set(keep) | {"record.json"}
        for p in run_dir.iterdir():
            if p.name not in keep:
                p.unlink(missing_ok=True)

    def repair(self) -> dict[str, int]:
        """Make the folder consistent after a kill; returns counts of what was fixed.

        Deletes temporary files of interrupted atomic writes, trajectory files no record
        names, run folders without a record and index rows without a record, and indexes
        records the index lacks (or holds in an older version).
        """
        fixed = {"temporary": 0, "orphans": 0, "indexed": 0, "unindexed": 0}
        if not self.root.exists():
            return fixed
        for tmp in self.root.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
            fixed["temporary"] += 1
        db = self._connect()
        indexed = {rid: fin for rid, fin in db.execute("SELECT run_id, finished FROM runs")}
        on_disk: set[str] = set()
        if self.runs_dir.exists():
            for run_dir in sorted(self.runs_dir.iterdir()):
                rec = run_dir / "record.json"
                if not rec.exists():
                    shutil.rmtree(run_dir, ignore_errors=True)
                    fixed["orphans"] += 1
                    continue
                doc = self._read_doc(rec)
                on_disk.add(doc["run_id"])
                names = set(doc.get("files", {}).values())
                n_before = sum(1 for _ in run_dir.iterdir())
                self._remove_orphans(run_dir, names)
                fixed["orphans"] += n_before - sum(1 for _ in run_dir.iterdir())
                if indexed.get(doc["run_id"]) != doc.get("finished", 0.0):
                    self._index(doc, rec)
                    fixed["indexed"] += 1
        stale = set(indexed) - on_disk
        if stale:
            with db:
                db.executemany("DELETE FROM runs WHERE run_id = ?", [(r,) for r in stale])
            fixed["unindexed"] = len(stale)
        return fixed

    @staticmethod
    def _read_doc(path: Path) -> dict[str, Any]:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise StoreError(f"record is unreadable ({exc})", file=path) from None
        if not isinstance(doc, dict) or "run_id" not in doc or "spec" not in doc:
            raise StoreError("record lacks run_id or spec", file=path)
        return doc

    def statuses(self) -> dict[str, str]:
        """``{run_id: status}`` of every finished run."""
        return dict(self._connect().execute("SELECT run_id, status FROM runs"))

    def load(self, run_id: str, *, trajectories: bool = True) -> RunRecord:
        """The record of a finished run (with its trajectories unless told otherwise)."""
        rec = self.runs_dir / run_id / "record.json"
        if not rec.exists():
            raise StoreError(f"no finished run {run_id!r}", file=self.root)
        doc = self._read_doc(rec)
        trajs: dict[str, Trajectory | None] = {"trajectory": None, "ground_truth": None}
        if trajectories:
            for key, name in doc.get("files", {}).items():
                try:
                    trajs[key] = Trajectory.from_tum(rec.parent / name)
                except TrajectoryError as exc:
                    raise StoreError(f"trajectory unreadable ({exc})", file=rec.parent / name) from None
        return RunRecord.from_json_dict(doc, trajs["trajectory"], trajs["ground_truth"])

    def records(self, run_ids: Iterable[str] | None = None, *, trajectories: bool = False) -> list[RunRecord]:
        """Records of the given runs (default: every finished run), in index order."""
        ids = self.run_ids() if run_ids is None else list(run_ids)
        have = set(self.statuses())
        return [self.load(r, trajectories=trajectories) for r in ids if r in have]

    def run_ids(self) -> list[str]:
        return [r for (r,) in self._connect().execute("SELECT run_id FROM runs ORDER BY rowid")]

    def rows(self, *, planned_only: bool = True) -> list[dict[str, Any]]:
        """The results table: one flat dict per finished run, metrics as columns.

        With ``planned_only`` only the runs of the last sweep's plan appear (runs a
        later edit of the scenario dropped stay on disk but out of the table).
        """
        planned = None
        if planned_only:
            plan = self.plan()
            if plan:
                planned = {r["run_id"]: i for i, r in enumerate(plan["runs"])}
        cur = self._connect().execute(
            "SELECT run_id, status, reason, sequence, estimator, label, protocol, parameter, "
            "level, axes, seed, failure_time, duration, metrics FROM runs"
        )
        out = []
        for row in cur:
            d = dict(zip(BASE_COLUMNS + ("metrics",), row))
            if planned is not None and d["run_id"] not in planned:
                continue
            d["level"] = None if d["level"] is None else json.loads(d["level"])
            d["axes"] = None if d["axes"] is None else json.loads(d["axes"])
            metrics = json.loads(d.pop("metrics"))
            for k, v in metrics.items():
                if isinstance(v, (int, float, str, bool)) or v is None:
                    d[k] = v
            out.append(d)
        if planned is not None:
            out.sort(key=lambda d: planned[d["run_id"]])
        return out
