"""The result store: one folder per sweep, one self-describing record per run.

Layout of a results folder::

    OUT/
      store.json                  what this folder is (format, scenario name)
      scenario.yaml               the scenario as last run (its source, verbatim)
      plan.json                   the runs of the last sweep: ids and specs
      index.sqlite                one row per finished run (the table of results)
      runs/<run_id>/record.json   the run: spec, status, reason, metrics, diagnostics,
                                  perturbation spec, versions, times, and its files
                                  with their sizes and SHA-256 (the resume marker)
      runs/<run_id>/<token>.trajectory.tum     the estimate (T_W_B), TUM
      runs/<run_id>/<token>.ground_truth.tum   ground truth at the estimate's times
      corrupt/                    records that could not be read, set aside by repair

Every file is written atomically, trajectories before the record that names them, so
a process killed at any moment leaves either no record or a whole one. The record
files are the truth; the SQLite index is derived from them. :meth:`repair` checks what
it trusts before a sweep: a record whose files are missing or damaged (size, hash) is
re-queued, an unreadable record is moved to ``corrupt/`` (the run is re-queued), the
index is rebuilt from the records when it lacks them or cannot be read, and only files
vio_gym writes (by their names) are ever deleted; a symbolic link anywhere under
``runs/`` is refused, never followed. One writer at a time: :meth:`ResultStore.lock`
takes an exclusive lock on ``OUT/.lock``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import secrets
import sqlite3
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError, TrajectoryError
from vio_gym.sweep.spec import STATUSES, RunRecord, RunSpec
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


#: Names of the files vio_gym writes in a run folder (anything else there is the user's).
_RUN_ID = re.compile(r"[0-9a-f]{16}")
_OUR_TRAJECTORY = re.compile(r"[0-9a-f]{8}\.(?:trajectory|ground_truth)\.tum")
#: Temporary files of interrupted atomic writes of those (and of the folder's own files).
_OUR_TEMPORARY = re.compile(
    r"\.(?:record\.json|store\.json|plan\.json|scenario\.yaml|[0-9a-f]{8}\.(?:trajectory|ground_truth)\.tum)"
    r"\.[A-Za-z0-9_]+\.tmp"
)
#: Reasons under which older versions recorded harness faults as ``failed``.
_LEGACY_HARNESS_FAULTS = re.compile(
    r"^(?:executor: |timeout: no result after |crashed: unreadable result|"
    r"crashed: killed by (?:SIGKILL|SIGTERM|SIGINT|SIGHUP|SIGQUIT|SIGPIPE|SIGALRM|SIGUSR1|SIGUSR2)\b)"
)


def file_digest(data: bytes) -> dict[str, Any]:
    """``{"bytes": n, "sha256": hex}`` of a file's content, as a record lists it."""
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _is_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


@dataclass
class RepairReport:
    """What :meth:`ResultStore.repair` found and did.

    Attributes:
        requeued: ``(run_id, why)`` of runs whose record was dropped (its files missing
            or damaged): they run again.
        set_aside: ``(record path, where it went, why)`` of unreadable records.
        reclassified: run ids an older version recorded as ``failed`` for a harness fault
            (killed from outside, harness timeout, executor): now ``error``.
        temporary, orphans: temporary and unreferenced files of vio_gym's removed.
        indexed, unindexed: index rows added or refreshed, rows without a record dropped.
        index_rebuilt: the index could not be read and was rebuilt from the records
            (the unreadable file is kept beside it).
    """

    requeued: list[tuple[str, str]] = field(default_factory=list)
    set_aside: list[tuple[str, str, str]] = field(default_factory=list)
    reclassified: list[str] = field(default_factory=list)
    temporary: int = 0
    orphans: int = 0
    indexed: int = 0
    unindexed: int = 0
    index_rebuilt: str | None = None

    def messages(self) -> list[str]:
        """One line per thing a user should know about (re-queued, set aside, rebuilt)."""
        out = [f"runs/{rid}: {why}; run re-queued" for rid, why in self.requeued]
        out += [f"{src}: {why}; moved to {dst}, run re-queued" for src, dst, why in self.set_aside]
        if self.reclassified:
            out.append(f"{len(self.reclassified)} runs recorded as failed by a harness fault "
                       "(killed, harness timeout, executor) are now errors and run again")
        if self.index_rebuilt:
            out.append(f"index.sqlite could not be read; rebuilt from the records (old file: {self.index_rebuilt})")
        return out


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
        self._rebuilt: str | None = None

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
        """The index. A writer (``create``) opens the file, rebuilding it when it cannot be
        read; a reader whose index is missing, unreadable or lacks records builds it in
        memory from the records (the folder is not written)."""
        if self._db is None:
            path = self.root / "index.sqlite"
            if not self._create:
                self._db = self._reader_index(path)
                return self._db
            self.root.mkdir(parents=True, exist_ok=True)
            try:
                self._db = self._open_index(path)
            except sqlite3.DatabaseError:
                aside = path.with_name(f"index.sqlite.corrupt-{time.strftime('%Y%m%dT%H%M%S')}")
                os.replace(path, aside)
                self._rebuilt = str(aside.name)
                self._db = self._open_index(path)
        return self._db

    @staticmethod
    def _open_index(path: Path | str) -> sqlite3.Connection:
        db = sqlite3.connect(path, timeout=30.0)
        try:
            db.executescript(_SCHEMA)
            db.execute("SELECT count(*) FROM runs").fetchone()
        except sqlite3.DatabaseError:
            db.close()
            raise
        return db

    def _reader_index(self, path: Path) -> sqlite3.Connection:
        records = self._record_dirs()
        try:
            if not path.is_file():
                raise sqlite3.DatabaseError("no index")
            db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=30.0)
            try:
                have = {r for (r,) in db.execute("SELECT run_id FROM runs")}
            except sqlite3.DatabaseError:
                db.close()
                raise
            if set(records) <= have:
                return db
            db.close()
        except sqlite3.DatabaseError:
            pass
        db = self._open_index(":memory:")
        for rid in sorted(records):
            try:
                doc = self._read_doc(self.runs_dir / rid / "record.json")
            except StoreError:
                continue  # a sweep's repair sets it aside; a reader only skips it
            self._index(doc, self.runs_dir / rid / "record.json", db=db)
        return db

    def _record_dirs(self) -> list[str]:
        """Run ids of the real (not symlinked) run folders that hold a record."""
        try:
            entries = list(os.scandir(self.runs_dir))
        except OSError:
            return []
        out = []
        for e in entries:
            if _RUN_ID.fullmatch(e.name) and e.is_dir(follow_symlinks=False) and os.path.isfile(
                    os.path.join(e.path, "record.json")):
                out.append(e.name)
        return out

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

    @staticmethod
    def check_target(root: str | os.PathLike[str], scenario_name: str) -> None:
        """Raise StoreError if a sweep of ``scenario_name`` may not write to ``root``: a
        file, a folder that is not empty and not a results folder, or another scenario's
        results folder. Reads only; writes nothing."""
        root = Path(root)
        if not root.exists():
            if root.is_symlink():
                raise StoreError("is a dangling symbolic link", file=root)
            return
        if not root.is_dir():
            raise StoreError("exists and is not a folder; choose another --out", file=root)
        if not (root / "store.json").exists():
            if any(root.iterdir()):
                raise StoreError("folder exists, is not empty and is not a vio-gym results folder; "
                                 "choose another --out", file=root)
            return
        ResultStore(root).check_owner(scenario_name)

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
        """Write a finished run: trajectories, then the record (naming them with their
        sizes and hashes), then its index row. A full disk raises StoreError; nothing is
        left half-written (a trajectory without its record is removed by :meth:`repair`)."""
        run_dir = self.runs_dir / record.run_id
        for p in (self.runs_dir, run_dir):
            if p.is_symlink():
                raise StoreError("is a symbolic link; a results folder holds only its own folders", file=p)
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            token = secrets.token_hex(4)
            files: dict[str, str] = {}
            digests: dict[str, dict[str, Any]] = {}
            for key, traj in (("trajectory", record.trajectory), ("ground_truth", record.ground_truth)):
                if traj is not None and len(traj.t) > 0:
                    name = f"{token}.{key}.tum"
                    data = traj.to_tum_text().encode("utf-8")
                    atomic_write(run_dir / name, data)
                    files[key] = name
                    digests[name] = {**file_digest(data), "mtime_ns": (run_dir / name).stat().st_mtime_ns}
            doc = record.to_json_dict()
            doc["files"] = files
            doc["checksums"] = digests
            path = atomic_write(run_dir / "record.json", _json(doc))
        except OSError as exc:
            if _is_full(exc):
                raise StoreError("disk full: the run's record was not written (nothing half-written; "
                                 "free space and run the sweep again to resume)", file=run_dir) from None
            raise
        self._index(doc, path)
        self._remove_orphans(run_dir, files.values())
        return path

    def _index(self, doc: dict[str, Any], path: Path, *, db: sqlite3.Connection | None = None) -> None:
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
        db = db or self._connect()
        try:
            with db:
                db.execute(f"INSERT OR REPLACE INTO runs VALUES ({','.join('?' * len(row))})", row)
        except sqlite3.OperationalError as exc:
            full = "full" in str(exc)
            raise StoreError(
                ("disk full: " if full else "") + f"cannot update the index ({exc}); the record is "
                "written and the next sweep indexes it", file=self.root / "index.sqlite") from None

    @staticmethod
    def _remove_orphans(run_dir: Path, keep: Iterable[str]) -> tuple[int, int]:
        """Delete the files vio_gym wrote in ``run_dir`` that ``keep`` does not name (and
        the temporary ones); never a user's file, never a symbolic link. Returns the
        counts (temporary, orphans)."""
        keep = set(keep) | {"record.json"}
        counts = [0, 0]
        for e in os.scandir(run_dir):
            if e.name in keep or e.is_symlink() or not e.is_file(follow_symlinks=False):
                continue
            temporary = _OUR_TEMPORARY.fullmatch(e.name) is not None
            if temporary or _OUR_TRAJECTORY.fullmatch(e.name):
                os.unlink(e.path)
                counts[0 if temporary else 1] += 1
        return counts[0], counts[1]

    def repair(self, *, verify: bool = False) -> RepairReport:
        """Make the folder consistent and trustworthy before a sweep writes to it.

        - temporary files of interrupted atomic writes (vio_gym's names only) are deleted;
        - a symbolic link under ``runs/`` raises StoreError: it is never followed;
        - an unreadable record is moved to ``corrupt/`` (the run is then re-queued);
        - a record whose files are missing, of another size or (when their time stamp
          changed, or with ``verify``) of another SHA-256 is dropped: the run is re-queued;
        - trajectory files no record names, and run folders left empty, are deleted;
          a user's own files in a run folder stay;
        - the index is rebuilt from the records where it lacks them (or cannot be read),
          and rows without a record are dropped.
        """
        report = RepairReport()
        if not self.root.exists():
            return report
        for p in (self.root / "runs", self.root / "corrupt"):
            if p.is_symlink():
                raise StoreError(f"is a symbolic link (to {os.readlink(p)}); a results folder holds "
                                 "only its own folders: remove the link", file=p)
        for e in os.scandir(self.root):
            if _OUR_TEMPORARY.fullmatch(e.name) and not e.is_symlink() and e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                report.temporary += 1
        db = self._connect()
        report.index_rebuilt = self._rebuilt
        indexed = {rid: fin for rid, fin in db.execute("SELECT run_id, finished FROM runs")}
        on_disk: set[str] = set()
        entries = sorted(os.scandir(self.runs_dir), key=lambda e: e.name) if self.runs_dir.is_dir() else []
        for e in entries:
            if not _RUN_ID.fullmatch(e.name):
                continue  # not a run folder of ours: leave it alone
            if e.is_symlink():
                raise StoreError(
                    f"is a symbolic link (to {os.readlink(e.path)}); repair never follows links out "
                    "of the results folder: remove the link", file=e.path)
            if not e.is_dir(follow_symlinks=False):
                continue
            run_dir = Path(e.path)
            doc = self._check_record(run_dir, report, verify)
            if doc is None:
                tmp, orphans = self._remove_orphans(run_dir, ())
                report.temporary += tmp
                report.orphans += orphans
                with contextlib.suppress(OSError):
                    run_dir.rmdir()  # only when empty: a user's file keeps it
                continue
            if doc["status"] == "failed" and _LEGACY_HARNESS_FAULTS.match(str(doc.get("reason") or "")):
                doc = {**doc, "status": "error", "reason": f"{doc['reason']} (a harness fault, recorded "
                       "as failed by an older version)"}
                atomic_write(run_dir / "record.json", _json(doc))
                report.reclassified.append(doc["run_id"])
                indexed.pop(doc["run_id"], None)
            on_disk.add(doc["run_id"])
            tmp, orphans = self._remove_orphans(run_dir, doc.get("files", {}).values())
            report.temporary += tmp
            report.orphans += orphans
            if indexed.get(doc["run_id"]) != doc.get("finished", 0.0):
                self._index(doc, run_dir / "record.json")
                report.indexed += 1
        stale = set(indexed) - on_disk
        if stale:
            with db:
                db.executemany("DELETE FROM runs WHERE run_id = ?", [(r,) for r in stale])
            report.unindexed = len(stale)
        return report

    def _check_record(self, run_dir: Path, report: RepairReport, verify: bool) -> dict[str, Any] | None:
        """The run folder's record if it is whole and its files check out, else None
        (after setting an unreadable record aside or dropping one with damaged files)."""
        rec = run_dir / "record.json"
        if not rec.exists() and not rec.is_symlink():
            return None
        try:
            if rec.is_symlink() or not rec.is_file():
                raise StoreError("record is not a regular file", file=rec)
            doc = self._read_doc(rec)
            if doc["run_id"] != run_dir.name:
                raise StoreError(f"record is of run {doc['run_id']!r}, not of its folder", file=rec)
            if doc.get("status") not in STATUSES:
                raise StoreError(f"record has no valid status ({doc.get('status')!r})", file=rec)
            RunSpec.from_dict(doc["spec"])
        except (StoreError, TypeError, ValueError, KeyError, AttributeError) as exc:
            why = exc.message if isinstance(exc, StoreError) else f"record is malformed ({type(exc).__name__}: {exc})"
            dest = self.root / "corrupt" / f"{run_dir.name}.{time.strftime('%Y%m%dT%H%M%S')}.{secrets.token_hex(2)}.record.json"
            dest.parent.mkdir(exist_ok=True)
            os.replace(rec, dest)
            report.set_aside.append((str(rec), str(dest), why))
            return None
        damage = self._damaged_file(run_dir, doc, verify)
        if damage is not None:
            rec.unlink()
            report.requeued.append((doc["run_id"], damage))
            return None
        return doc

    @staticmethod
    def _damaged_file(run_dir: Path, doc: dict[str, Any], verify: bool) -> str | None:
        """Why a file the record names cannot be trusted, or None."""
        files = doc.get("files") or {}
        sums = doc.get("checksums") or {}
        for key, name in files.items():
            p = run_dir / str(name)
            if not isinstance(name, str) or "/" in name or p.is_symlink():
                return f"{key} file {name!r} is not a plain file of the run folder"
            try:
                st = p.stat()
            except FileNotFoundError:
                return f"{key} file {name} is missing"
            want = sums.get(name)
            if want is None:  # an older record: no sizes or hashes; at least it must parse
                try:
                    Trajectory.from_tum(p)
                except TrajectoryError as exc:
                    return f"{key} file {name} is unreadable ({exc.message})"
                continue
            if st.st_size != want.get("bytes"):
                return f"{key} file {name} has {st.st_size} bytes, its record says {want.get('bytes')}"
            if verify or st.st_mtime_ns != want.get("mtime_ns"):
                digest = hashlib.sha256(p.read_bytes()).hexdigest()
                if digest != want.get("sha256"):
                    return f"{key} file {name} does not match its SHA-256 in the record"
        return None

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
