"""The result store: one folder per sweep, one self-describing record per run.

Layout of a results folder::

    OUT/
      store.json                  what this folder is (format, scenario name)
      scenario.yaml               the scenario as last run (its source, verbatim)
      plan.json                   the runs of the last sweep (with the runs of earlier subsets of
                                  the same scenario): ids and specs
      index.sqlite                one row per finished run (the table of results)
      runs/<run_id>/record.json   the run: spec, status, reason, metrics, diagnostics,
                                  perturbation spec, versions, times, and its files
                                  with their sizes and SHA-256 (the resume marker)
      runs/<run_id>/<token>.trajectory.tum     the estimate (T_W_B), TUM
      runs/<run_id>/<token>.ground_truth.tum   ground truth at the estimate's times
      corrupt/                    records that could not be read, set aside by repair

Every file is written atomically, trajectories before the record that names them, so
a process killed at any moment leaves either no record or a whole one. The record
files are the truth; the SQLite index is derived from them. A record carries the SHA-256
of its own content (``record_sha256``: metrics, status, spec, the files it names), and
every field readers use is checked (:func:`validate_record`); the files it names must be
plain files of its run folder (no ``..``, no absolute path, no symbolic link).
:meth:`repair` checks what it trusts before a sweep: a record whose files are missing or
damaged (size, hash), or that cannot be read or trusted (malformed, edited, naming a
file outside its folder), is moved to ``corrupt/`` with its files (the run is
re-queued), the index is rebuilt from the records where it lacks them, disagrees with
them or cannot be read, and only files vio_gym writes (by their names) are ever deleted;
a symbolic link anywhere under ``runs/`` is refused, never followed. Readers
(``results``, ``report``, ``card``, ``compare``) index the records that check out in
memory and leave any other out with one warning; :meth:`verify` checks everything and
changes nothing (``vio-gym repair OUT --verify``). One writer at a time: :meth:`ResultStore.lock`
takes an exclusive lock on ``OUT/.lock``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import sqlite3
import stat
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError, TrajectoryError, warn_data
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

#: Columns of the index after ``run_id``, in order.
_INDEX_COLUMNS = BASE_COLUMNS[1:-2] + ("failure_time", "duration", "finished", "metrics", "record")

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


#: Field of a record holding the SHA-256 of the rest of it (see :func:`record_digest`).
RECORD_DIGEST = "record_sha256"
#: Keys of ``files`` a record may name (one file each, in its own run folder).
FILE_KEYS = ("trajectory", "ground_truth")
#: Metrics reports, cards and comparisons read as numbers: a record must hold a finite
#: number or null there.
NUMERIC_METRICS = frozenset({
    "ate_rmse", "ate_rot_rmse", "ate_pct_path", "final_ate_rmse", "final_ate_rot_rmse",
    "final_ate_pct_path", "penalised_rmse", "coverage", "path_length", "frames", "frames_ok",
    "frames_dropped", "failure_time", "silent_divergence_time", "mission_start", "mission_end",
})
#: Metrics read as flags: a boolean or null.
FLAG_METRICS = frozenset({"failed", "silent_divergence", "gt_interpolated"})
_INT64 = (-(2**63), 2**63 - 1)


def record_digest(doc: dict[str, Any]) -> str:
    """SHA-256 of a record without its :data:`RECORD_DIGEST` field, over the canonical
    JSON the store writes (sorted keys): any edit of a metric, status, spec or file entry
    changes it. It detects edits and accidents, not a forger (who can recompute it)."""
    body = {k: v for k, v in doc.items() if k != RECORD_DIGEST}
    text = json.dumps(body, sort_keys=True, allow_nan=True, default=str)  # as _json, NaN let through to be refused
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_scalar(v: Any) -> bool:
    return v is None or isinstance(v, (str, bool)) or _is_number(v)


def _check_json(value: Any, field: str, path: Path) -> None:
    """``value`` is JSON the index can store: no NaN or infinity (else StoreError naming
    the field that holds it)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise StoreError(f"holds {value} (a record stores a non-finite number as null)", file=path, field=field)
    if isinstance(value, dict):
        for k, v in value.items():
            _check_json(v, f"{field}.{k}", path)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_json(v, f"{field}[{i}]", path)


def _check_name(run_dir: Path, key: Any, name: Any, path: Path) -> Path:
    """The file ``name`` of a record's ``files.<key>``: a plain file name of a file that
    resolves inside the run folder (no ``..``, no absolute path, no symbolic link)."""
    field = f"files.{key}"
    if key not in FILE_KEYS:
        raise StoreError(f"unknown file key {key!r} (expected {' or '.join(FILE_KEYS)})", file=path, field=field)
    if not isinstance(name, str) or not name or name in (".", "..", "record.json") or "/" in name \
            or "\\" in name or "\0" in name or os.path.isabs(name):
        raise StoreError(f"names {name!r}, not a file of its run folder (no folders, '..' or absolute paths)",
                         file=path, field=field)
    target = os.path.join(run_dir, name)  # a bare name in a real run folder: inside it unless a link
    if os.path.islink(target):
        raise StoreError(f"names {name!r}, a symbolic link (to {os.readlink(target)}); a record's files are "
                         "plain files of its run folder", file=path, field=field)
    return Path(target)


def validate_record(doc: Any, path: Path) -> dict[str, Any]:
    """``doc`` (a parsed ``record.json`` at ``path``) if every field the store, reports,
    cards and comparisons read has its type, its files are named safely and its
    :data:`RECORD_DIGEST` (when it has one: older records do not) matches; else
    StoreError naming the file and the field."""
    if not isinstance(doc, dict):
        raise StoreError(f"record is a JSON {type(doc).__name__}, not an object", file=path)
    for key in ("run_id", "spec", "status"):
        if key not in doc:
            raise StoreError(f"record lacks {key}", file=path, field=key)
    want = doc.get(RECORD_DIGEST)
    body = {k: v for k, v in doc.items() if k != RECORD_DIGEST}
    try:
        text: str | None = _json(body)
    except ValueError:  # a NaN somewhere: found by field below
        text = None
    if want is not None and want != (record_digest(doc) if text is None else
                                     hashlib.sha256(text.encode("utf-8")).hexdigest()):
        raise StoreError("record does not match its own SHA-256: it was edited after the run wrote it",
                         file=path, field=RECORD_DIGEST)
    rid = doc["run_id"]
    if not isinstance(rid, str) or not _RUN_ID.fullmatch(rid):
        raise StoreError(f"is {rid!r}, not a run id (16 hex digits)", file=path, field="run_id")
    if rid != path.parent.name:
        raise StoreError(f"record is of run {rid!r}, not of its folder", file=path, field="run_id")
    if doc["status"] not in STATUSES:
        raise StoreError(f"record has no valid status ({doc['status']!r})", file=path, field="status")
    spec = doc["spec"]
    if not isinstance(spec, dict):
        raise StoreError("is not an object", file=path, field="spec")
    for key in ("sequence", "estimator"):
        if not isinstance(spec.get(key), str):
            raise StoreError(f"is {spec.get(key)!r}, not a string", file=path, field=f"spec.{key}")
    seed = spec.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not _INT64[0] <= seed <= _INT64[1]:
        raise StoreError(f"is {seed!r}, not an integer of 64 bits", file=path, field="spec.seed")
    tags = spec.get("tags", {})
    if not isinstance(tags, dict):
        raise StoreError("is not an object", file=path, field="spec.tags")
    for key in ("label", "protocol", "parameter"):
        if tags.get(key) is not None and not isinstance(tags[key], str):
            raise StoreError(f"is {tags[key]!r}, not a string", file=path, field=f"spec.tags.{key}")
    if not _is_scalar(tags.get("level")):
        raise StoreError(f"is {tags['level']!r}; a level is a number, a string, a boolean or null",
                         file=path, field="spec.tags.level")
    axes = tags.get("axes")
    if axes is not None and not (isinstance(axes, dict) and all(_is_scalar(v) for v in axes.values())):
        raise StoreError(f"is {axes!r}, not an object of levels (numbers, strings, booleans or null)",
                         file=path, field="spec.tags.axes")
    for key in ("sequence_options", "estimator_config", "failure_rule", "ground_truth"):
        if key in spec and not isinstance(spec[key], dict):
            raise StoreError("is not an object", file=path, field=f"spec.{key}")
    if not isinstance(spec.get("perturbations", []), list) or not all(
            isinstance(p, dict) for p in spec.get("perturbations", [])):
        raise StoreError("is not a list of objects", file=path, field="spec.perturbations")
    try:
        RunSpec.from_dict(spec)
    except (TypeError, ValueError, KeyError, AttributeError, RecursionError) as exc:
        raise StoreError(f"record's spec is malformed ({type(exc).__name__}: {exc})", file=path,
                         field="spec") from None
    if doc.get("reason") is not None and not isinstance(doc["reason"], str):
        raise StoreError(f"is {doc['reason']!r}, not a string", file=path, field="reason")
    for key in ("failure_time", "started", "finished", "duration"):
        v = doc.get(key)
        if v is not None and not _is_number(v):
            raise StoreError(f"is {v!r}, not a finite number", file=path, field=key)
    for key in ("metrics", "diagnostics", "versions"):
        if not isinstance(doc.get(key, {}), dict):
            raise StoreError("is not an object", file=path, field=key)
    if not isinstance(doc.get("perturbation_spec", []), list):
        raise StoreError("is not a list", file=path, field="perturbation_spec")
    if not isinstance(doc.get("events", []), list) or not all(isinstance(e, dict) for e in doc.get("events", [])):
        raise StoreError("is not a list of objects", file=path, field="events")
    if doc.get("timeline") is not None and not isinstance(doc["timeline"], dict):
        raise StoreError("is not an object", file=path, field="timeline")
    metrics = doc.get("metrics", {})
    for key, v in metrics.items():
        if key in NUMERIC_METRICS and v is not None and not _is_number(v):
            raise StoreError(f"is {v!r}, not a finite number or null", file=path, field=f"metrics.{key}")
        if key in FLAG_METRICS and v is not None and not isinstance(v, bool):
            raise StoreError(f"is {v!r}, not true, false or null", file=path, field=f"metrics.{key}")
    if text is None:
        for key in ("spec", "metrics", "diagnostics", "versions", "perturbation_spec"):
            _check_json(doc.get(key), key, path)
        raise StoreError("holds a non-finite number", file=path) from None
    files, sums = doc.get("files", {}), doc.get("checksums", {})
    if not isinstance(files, dict):
        raise StoreError("is not an object", file=path, field="files")
    if not isinstance(sums, dict) or not all(isinstance(v, dict) for v in sums.values()):
        raise StoreError("is not an object of objects", file=path, field="checksums")
    for key, name in files.items():
        _check_name(path.parent, key, name, path)
        if want is not None and name not in sums:
            raise StoreError(f"names {name!r}, which has no size and SHA-256 in checksums", file=path,
                             field=f"files.{key}")
    return doc


def validate_plan(plan: Any, path: Path) -> dict[str, Any]:
    """``plan`` (a parsed ``plan.json`` at ``path``) if the fields reports, cards and
    comparisons read have their types: ``runs`` a list of ``{run_id, spec}``, the
    ``scenario`` summary's name, metric, failure factor, seeds and protocols (each with a
    name, a kind, parameters with their levels and axes); else StoreError naming the file
    and the field."""
    def fail(field: str, what: str) -> StoreError:
        return StoreError(what, file=path, field=field)

    if not isinstance(plan, dict):
        raise fail("", f"is a JSON {type(plan).__name__}, not an object")
    if plan and "runs" not in plan:
        raise fail("runs", "is missing (the runs of the last sweep)")
    runs = plan.get("runs", [])
    if not isinstance(runs, list):
        raise fail("runs", "is not a list")
    for i, r in enumerate(runs):
        if not (isinstance(r, dict) and isinstance(r.get("run_id"), str) and isinstance(r.get("spec"), dict)):
            raise fail(f"runs[{i}]", "is not an object with a run_id (a string) and a spec (an object)")
    summary = plan.get("scenario", {})
    if not isinstance(summary, dict):
        raise fail("scenario", "is not an object")
    for key, ok, what in (("name", lambda v: isinstance(v, str), "a string"),
                          ("metric", lambda v: isinstance(v, str), "a string"),
                          ("failure_factor", _is_number, "a finite number"),
                          ("timeout", _is_number, "a finite number"),
                          ("seeds", lambda v: isinstance(v, list) and all(
                              isinstance(s, int) and not isinstance(s, bool) for s in v), "a list of integers")):
        if summary.get(key) is not None and not ok(summary[key]):
            raise fail(f"scenario.{key}", f"is {summary[key]!r}, not {what}")
    protocols = summary.get("protocols", [])
    if not isinstance(protocols, list):
        raise fail("scenario.protocols", "is not a list")
    for i, proto in enumerate(protocols):
        where = f"scenario.protocols[{i}]"
        if not (isinstance(proto, dict) and isinstance(proto.get("name"), str) and isinstance(proto.get("kind"), str)):
            raise fail(where, "is not an object with a name and a kind (strings)")
        params = proto.get("parameters", [])
        if not isinstance(params, list):
            raise fail(f"{where}.parameters", "is not a list")
        for j, par in enumerate(params):
            pw = f"{where}.parameters[{j}]"
            if not (isinstance(par, dict) and isinstance(par.get("name"), str)):
                raise fail(pw, "is not an object with a name (a string)")
            levels = par.get("levels", [])
            if not isinstance(levels, list) or not all(_is_scalar(v) for v in levels):
                raise fail(f"{pw}.levels", "is not a list of levels (numbers, strings, booleans or null)")
            if not _is_scalar(par.get("nominal")):
                raise fail(f"{pw}.nominal", f"is {par['nominal']!r}, not a level")
            for key in ("unit", "label"):
                if par.get(key) is not None and not isinstance(par[key], str):
                    raise fail(f"{pw}.{key}", f"is {par[key]!r}, not a string")
        axes = proto.get("axes", [])
        if not isinstance(axes, list) or not all(
                isinstance(a, list) and len(a) == 2 and isinstance(a[0], str) and isinstance(a[1], list)
                and all(_is_scalar(v) for v in a[1]) for a in axes):
            raise fail(f"{where}.axes", "is not a list of [axis name, levels]")
        if proto.get("design") is not None and not isinstance(proto["design"], dict):
            raise fail(f"{where}.design", "is not an object")
    return plan


def _is_full(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


@dataclass
class RepairReport:
    """What :meth:`ResultStore.repair` found and did.

    Attributes:
        requeued: ``(run_id, why, where)`` of runs whose record was set aside because a
            file it names is missing or damaged (``where``: the record's new place in
            ``corrupt/``, its files beside it): they run again.
        set_aside: ``(record path, where it went, why)`` of records that could not be read
            or trusted (malformed, edited after it was written, naming a file outside its
            run folder); the run is re-queued.
        reclassified: run ids an older version recorded as ``failed`` for a harness fault
            (killed from outside, harness timeout, executor): now ``error``.
        temporary, orphans: temporary and unreferenced files of vio_gym's removed.
        indexed, unindexed: index rows added or refreshed, rows without a record dropped.
        disagreed: run ids whose index row said something else than their record (the
            row is rewritten from the record, the truth).
        index_rebuilt: the index could not be read and was rebuilt from the records
            (the unreadable file is kept beside it).
    """

    requeued: list[tuple[str, str, str]] = field(default_factory=list)
    set_aside: list[tuple[str, str, str]] = field(default_factory=list)
    reclassified: list[str] = field(default_factory=list)
    temporary: int = 0
    orphans: int = 0
    indexed: int = 0
    unindexed: int = 0
    disagreed: list[str] = field(default_factory=list)
    index_rebuilt: str | None = None

    def messages(self) -> list[str]:
        """One line per thing a user should know about (re-queued, set aside, rebuilt)."""
        out = [f"runs/{rid}: {why}; moved to {dst}, run re-queued" for rid, why, dst in self.requeued]
        out += [f"{src}: {why}; moved to {dst}, run re-queued" for src, dst, why in self.set_aside]
        if self.reclassified:
            out.append(f"{len(self.reclassified)} runs recorded as failed by a harness fault "
                       "(killed, harness timeout, executor) are now errors and run again")
        if self.disagreed:
            out.append(f"index.sqlite: {len(self.disagreed)} rows disagreed with their records "
                       f"(runs/{self.disagreed[0]}{' and others' if len(self.disagreed) > 1 else ''}); "
                       "rewritten from the records")
        if self.index_rebuilt:
            out.append(f"index.sqlite could not be read; rebuilt from the records (old file: {self.index_rebuilt})")
        return out

    @property
    def changed(self) -> bool:
        """Whether repair found anything to fix (and fixed it)."""
        return bool(self.requeued or self.set_aside or self.reclassified or self.temporary or self.orphans
                    or self.indexed or self.unindexed or self.disagreed or self.index_rebuilt)


@dataclass
class VerifyReport:
    """What :meth:`ResultStore.verify` found (it changes nothing).

    Attributes:
        checked: run folders holding a record.
        verified: records whose content, files (sizes and SHA-256) and index row agree.
        problems: one line per problem, naming the file (and the field).
        unsealed: records written by an older version, without a SHA-256 of their own
            (their files are checked, their metrics cannot be).
    """

    checked: int = 0
    verified: int = 0
    problems: list[str] = field(default_factory=list)
    unsealed: int = 0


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
        read; a reader builds it in memory from the records that check out (the folder
        is not written, and an edited record is seen as it is, not as the file says)."""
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
            columns = tuple(r[1] for r in db.execute("PRAGMA table_info(runs)"))
            if columns != ("run_id",) + _INDEX_COLUMNS:  # another program's table: set aside, rebuilt
                raise sqlite3.DatabaseError(f"table runs has columns {columns}")
        except sqlite3.DatabaseError:
            db.close()
            raise
        return db

    def _reader_index(self, path: Path) -> sqlite3.Connection:
        """An index in memory from the records that check out (content, file names,
        sizes), whatever ``index.sqlite`` says: a reader sees what the records say, and a
        record it cannot trust is left out with one warning naming the file and field
        (``vio-gym repair`` sets it aside). Nothing is written."""
        db = self._open_index(":memory:")
        docs = []
        with contextlib.suppress(OSError):
            for e in os.scandir(self.runs_dir):
                if _RUN_ID.fullmatch(e.name) and e.is_symlink():
                    warn_data(f"is a symbolic link (to {os.readlink(e.path)}); left out, never followed",
                              file=e.path)
        for rid in sorted(self._record_dirs()):
            rec = self.runs_dir / rid / "record.json"
            kind, doc, err = self._inspect(rec.parent, full_hash=False, parse_unsealed=False)
            if kind == "ok":
                docs.append(doc)
            elif err is not None:
                warn_data(f"{err.message}; left out (`vio-gym repair {self.root}` sets it aside and "
                          "re-queues its run)", file=err.file, field=err.field)
        for doc in sorted(docs, key=lambda d: (d.get("finished") or 0.0, d["run_id"])):
            self._index(doc, self.runs_dir / doc["run_id"] / "record.json", db=db)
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

        A folder belongs to one scenario name: another raises StoreError. A subset of the
        scenario run after another subset of it adds its runs to the plan
        (:func:`vio_gym.sweep.subset.merge_plans`).
        """
        meta = self.check_owner(scenario_name)
        if meta.get("scenario") is None:
            atomic_write(self.root / "store.json", _json({"format": FORMAT, "scenario": scenario_name}))
        if scenario_text is not None:
            atomic_write(self.root / "scenario.yaml", scenario_text)
        from vio_gym.sweep.subset import merge_plans

        runs = [{"run_id": s.run_id, "spec": s.to_dict()} for s in specs]
        try:
            previous = self.plan()
        except StoreError:  # an unreadable plan is replaced, as before
            previous = {}
        atomic_write(self.root / "plan.json", _json(merge_plans(previous, summary, runs)))
        self._connect()

    def plan(self) -> dict[str, Any]:
        """The plan of the last sweep (``scenario`` summary and ``runs``), or {}; one that
        cannot be read or does not check out (:func:`validate_plan`) raises StoreError."""
        path = self.root / "plan.json"
        try:
            plan = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError, RecursionError) as exc:
            raise StoreError(f"cannot read ({type(exc).__name__ if isinstance(exc, RecursionError) else exc})",
                             file=path) from None
        return validate_plan(plan, path)

    # -- records ----------------------------------------------------------------------
    def write(self, record: RunRecord) -> Path:
        """Write a finished run: trajectories, then the record (naming them with their
        sizes and hashes, and sealed by :func:`record_digest`), then its index row. A
        record the store could not read back (a seed beyond 64 bits, a non-finite value
        deep in a field) raises StoreError before anything is written; a full disk raises
        StoreError; nothing is left half-written (a trajectory without its record is
        removed by :meth:`repair`)."""
        run_dir = self.runs_dir / record.run_id
        for p in (self.runs_dir, run_dir):
            if p.is_symlink():
                raise StoreError("is a symbolic link; a results folder holds only its own folders", file=p)
        token = secrets.token_hex(4)
        trajs = {key: traj for key, traj in (("trajectory", record.trajectory), ("ground_truth", record.ground_truth))
                 if traj is not None and len(traj.t) > 0}
        files = {key: f"{token}.{key}.tum" for key in trajs}
        doc = {**record.to_json_dict(), "files": files}
        try:
            doc = json.loads(_json(doc))
        except ValueError as exc:
            raise StoreError(f"the run's record cannot be stored ({exc}); nothing was written",
                             file=run_dir / "record.json") from None
        validate_record(doc, run_dir / "record.json")  # what could not be read back is never written
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            digests: dict[str, dict[str, Any]] = {}
            for key, traj in trajs.items():
                name = files[key]
                data = traj.to_tum_text().encode("utf-8")
                atomic_write(run_dir / name, data)
                digests[name] = {**file_digest(data), "mtime_ns": (run_dir / name).stat().st_mtime_ns}
            doc["checksums"] = digests
            doc[RECORD_DIGEST] = record_digest(doc)
            path = atomic_write(run_dir / "record.json", _json(doc))
        except OSError as exc:
            if _is_full(exc):
                raise StoreError("disk full: the run's record was not written (nothing half-written; "
                                 "free space and run the sweep again to resume)", file=run_dir) from None
            raise
        self._index(doc, path)
        self._remove_orphans(run_dir, files.values())
        return path

    def _row(self, doc: dict[str, Any], path: Path) -> tuple:
        """The index row of a (validated) record."""
        spec = doc["spec"]
        tags = spec.get("tags", {})
        level = tags.get("level")
        return (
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
            spec.get("seed", 0),
            doc.get("failure_time"),
            doc.get("duration"),
            doc.get("finished", 0.0),
            _json(doc.get("metrics", {})),
            str(path.relative_to(self.root)),
        )

    def _index(self, doc: dict[str, Any], path: Path, *, db: sqlite3.Connection | None = None) -> None:
        row = self._row(doc, path)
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

    def _check_links(self) -> None:
        for p in (self.root / "runs", self.root / "corrupt"):
            if p.is_symlink():
                raise StoreError(f"is a symbolic link (to {os.readlink(p)}); a results folder holds "
                                 "only its own folders: remove the link", file=p)

    def _run_entries(self) -> list[os.DirEntry]:
        """The run folders under ``runs/`` (by vio_gym's names), sorted; a symbolic link
        among them raises StoreError: it is never followed."""
        entries = sorted(os.scandir(self.runs_dir), key=lambda e: e.name) if self.runs_dir.is_dir() else []
        out = []
        for e in entries:
            if not _RUN_ID.fullmatch(e.name):
                continue  # not a run folder of ours: leave it alone
            if e.is_symlink():
                raise StoreError(
                    f"is a symbolic link (to {os.readlink(e.path)}); repair never follows links out "
                    "of the results folder: remove the link", file=e.path)
            if e.is_dir(follow_symlinks=False):
                out.append(e)
        return out

    def repair(self, *, verify: bool = False) -> RepairReport:
        """Make the folder consistent and trustworthy before a sweep writes to it.

        - temporary files of interrupted atomic writes (vio_gym's names only) are deleted;
        - a symbolic link under ``runs/`` raises StoreError: it is never followed;
        - a record that cannot be read or trusted (malformed, a field of the wrong type,
          edited after it was written -- its SHA-256 -- or naming a file outside its run
          folder) is moved to ``corrupt/`` with the trajectory files beside it: the run is
          re-queued;
        - a record whose files are missing, of another size or (when their time stamp
          changed, or with ``verify``) of another SHA-256 is moved to ``corrupt/`` with
          its files: the run is re-queued. Nothing a record names is deleted;
        - trajectory files no record names (a run killed before its record), and run
          folders left empty, are deleted; a user's own files in a run folder stay;
        - the index is rebuilt from the records where it lacks them, disagrees with them
          (any column: an edited metric) or cannot be read, and rows without a record are
          dropped.
        """
        report = RepairReport()
        if not self.root.exists():
            return report
        self._check_links()
        for e in os.scandir(self.root):
            if _OUR_TEMPORARY.fullmatch(e.name) and not e.is_symlink() and e.is_file(follow_symlinks=False):
                os.unlink(e.path)
                report.temporary += 1
        db = self._connect()
        report.index_rebuilt = self._rebuilt
        indexed = {row[0]: tuple(row) for row in db.execute("SELECT * FROM runs")}
        on_disk: set[str] = set()
        for e in self._run_entries():
            run_dir = Path(e.path)
            kind, doc, err = self._inspect(run_dir, full_hash=verify)
            if kind in ("refused", "damaged"):
                assert err is not None
                rec = run_dir / "record.json"
                dest = self._quarantine(run_dir, doc if kind == "damaged" else None)
                if kind == "damaged":
                    report.requeued.append((run_dir.name, err.message, str(dest)))
                else:
                    why = f"{err.field}: {err.message}" if err.field else err.message
                    report.set_aside.append((str(rec), str(dest), why))
                kind = "none"
            if kind == "none":
                tmp, orphans = self._remove_orphans(run_dir, ())
                report.temporary += tmp
                report.orphans += orphans
                with contextlib.suppress(OSError):
                    run_dir.rmdir()  # only when empty: a user's file keeps it
                continue
            assert doc is not None
            if doc["status"] == "failed" and _LEGACY_HARNESS_FAULTS.match(str(doc.get("reason") or "")):
                doc = {**doc, "status": "error", "reason": f"{doc['reason']} (a harness fault, recorded "
                       "as failed by an older version)"}
                if RECORD_DIGEST in doc:
                    doc[RECORD_DIGEST] = record_digest(doc)
                atomic_write(run_dir / "record.json", _json(doc))
                report.reclassified.append(doc["run_id"])
                indexed.pop(doc["run_id"], None)
            on_disk.add(doc["run_id"])
            tmp, orphans = self._remove_orphans(run_dir, doc.get("files", {}).values())
            report.temporary += tmp
            report.orphans += orphans
            have = indexed.get(doc["run_id"])
            if have != self._row(doc, run_dir / "record.json"):
                if have is not None:
                    report.disagreed.append(doc["run_id"])
                self._index(doc, run_dir / "record.json")
                report.indexed += 1
        stale = set(indexed) - on_disk
        if stale:
            with db:
                db.executemany("DELETE FROM runs WHERE run_id = ?", [(r,) for r in stale])
            report.unindexed = len(stale)
        return report

    def verify(self) -> VerifyReport:
        """Check every record as :meth:`repair` would with ``verify`` (content and its
        SHA-256, file names, sizes and SHA-256 of its files) and that ``index.sqlite``
        agrees with the records; change nothing. Each problem is one line."""
        out = VerifyReport()
        self._check_links()
        problems = out.problems
        for e in os.scandir(self.root):
            if _OUR_TEMPORARY.fullmatch(e.name) and not e.is_symlink() and e.is_file(follow_symlinks=False):
                problems.append(f"{e.path}: temporary file of an interrupted write (repair removes it)")
        docs: dict[str, dict[str, Any]] = {}
        for e in self._run_entries():
            run_dir = Path(e.path)
            kind, doc, err = self._inspect(run_dir, full_hash=True)
            if kind == "none":
                if any(_OUR_TRAJECTORY.fullmatch(n) or _OUR_TEMPORARY.fullmatch(n) for n in os.listdir(run_dir)):
                    problems.append(f"{run_dir}: files of a run without a record (a run killed before its "
                                    "record; repair removes them)")
                continue
            out.checked += 1
            if err is not None:
                action = "its run is re-queued" if kind == "damaged" else "repair sets it aside and re-queues its run"
                problems.append(f"{err}; {action}")
                continue
            assert doc is not None
            if RECORD_DIGEST not in doc:
                out.unsealed += 1
            keep = set(doc.get("files", {}).values()) | {"record.json"}
            stray = [n for n in sorted(os.listdir(run_dir)) if n not in keep and (
                _OUR_TRAJECTORY.fullmatch(n) or _OUR_TEMPORARY.fullmatch(n))]
            if stray:
                problems.append(f"{run_dir}: {len(stray)} files of vio_gym's that its record does not name "
                                f"({stray[0]}{', ...' if len(stray) > 1 else ''}); repair removes them")
            docs[doc["run_id"]] = doc
        try:
            self.plan()
        except StoreError as exc:
            problems.append(f"{exc}; the next sweep of its scenario writes it again")
        index = self.root / "index.sqlite"
        rows: dict[str, tuple] | None = None
        if not index.is_file():
            problems.append(f"{index}: missing (repair rebuilds it from the records)")
        else:
            try:
                db = sqlite3.connect(f"file:{index}?mode=ro", uri=True, timeout=30.0)
                try:
                    rows = {row[0]: tuple(row) for row in db.execute("SELECT * FROM runs")}
                finally:
                    db.close()
            except sqlite3.DatabaseError as exc:
                problems.append(f"{index}: cannot be read ({exc}); repair rebuilds it from the records")
        bad_rows = set()
        if rows is not None:
            names = ("run_id",) + _INDEX_COLUMNS
            for rid, doc in docs.items():
                want = self._row(doc, self.runs_dir / rid / "record.json")
                have = rows.get(rid)
                if have is None:
                    problems.append(f"{index}: no row for runs/{rid} (repair adds it)")
                    bad_rows.add(rid)
                elif have != want:
                    diff = [n for n, a, b in zip(names, have, want) if a != b]
                    if "metrics" in diff:
                        old, new = json.loads(have[names.index("metrics")]), doc.get("metrics", {})
                        diff = [f"metrics.{k}" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)] + [
                            n for n in diff if n != "metrics"]
                    problems.append(f"{index}: row of runs/{rid} disagrees with its record ({', '.join(diff[:4])}"
                                    f"{', ...' if len(diff) > 4 else ''}); repair rewrites it from the record")
                    bad_rows.add(rid)
            for rid in sorted(set(rows) - set(docs)):
                problems.append(f"{index}: row of runs/{rid} has no record that checks out (repair drops it)")
        out.verified = len(docs) - len(bad_rows if rows is not None else docs)
        return out

    def _inspect(self, run_dir: Path, *, full_hash: bool,
                 parse_unsealed: bool = True) -> tuple[str, dict[str, Any] | None, StoreError | None]:
        """``(kind, record, why)`` of a run folder. ``kind``: ``none`` (no record),
        ``ok``, ``refused`` (the record cannot be read or trusted; ``record`` None) or
        ``damaged`` (a file it names is missing or another than it wrote). Touches nothing."""
        rec = run_dir / "record.json"
        try:
            mode = os.lstat(rec).st_mode
        except FileNotFoundError:
            return "none", None, None
        try:
            if not stat.S_ISREG(mode):
                raise StoreError("record is not a regular file", file=rec)
            doc = validate_record(self._read_doc(rec), rec)
        except StoreError as exc:
            return "refused", None, exc
        damage = self._damaged_file(run_dir, doc, full_hash, parse_unsealed)
        if damage is not None:
            return "damaged", doc, damage
        return "ok", doc, None

    def _quarantine(self, run_dir: Path, doc: dict[str, Any] | None) -> Path:
        """Move the run folder's record, and the trajectory files of vio_gym's names it
        names (or, when it cannot be read, all of them there), into ``corrupt/`` side by
        side; returns the record's new path. Nothing is deleted, no other file moved."""
        prefix = f"{run_dir.name}.{time.strftime('%Y%m%dT%H%M%S')}.{secrets.token_hex(2)}."
        corrupt = self.root / "corrupt"
        corrupt.mkdir(exist_ok=True)
        names = doc.get("files", {}).values() if doc is not None else os.listdir(run_dir)
        for name in [n for n in names if _OUR_TRAJECTORY.fullmatch(n)]:  # never a user's file
            p = run_dir / name
            if p.is_file() and not p.is_symlink():
                os.replace(p, corrupt / (prefix + name))
        dest = corrupt / (prefix + "record.json")
        os.replace(run_dir / "record.json", dest)
        return dest

    @staticmethod
    def _damaged_file(run_dir: Path, doc: dict[str, Any], verify: bool, parse_unsealed: bool = True) -> StoreError | None:
        """Why a file the (validated) record names cannot be trusted, or None. A file an
        older record lists without size and hash is parsed unless ``parse_unsealed`` is
        False (readers, which only need it to exist: the report parses what it draws)."""
        rec = run_dir / "record.json"
        files = doc.get("files") or {}
        sums = doc.get("checksums") or {}
        for key, name in files.items():
            p = run_dir / name
            where = {"file": p, "field": f"files.{key}"}
            try:
                st = p.stat()
            except FileNotFoundError:
                return StoreError(f"{key} file {name} is missing", file=rec, field=f"files.{key}")
            if not stat.S_ISREG(st.st_mode):
                return StoreError(f"{key} file {name} is not a regular file", file=rec, field=f"files.{key}")
            want = sums.get(name)
            if want is None:  # an older record: no sizes or hashes; at least it must parse
                if not parse_unsealed:
                    continue
                try:
                    Trajectory.from_tum(p)
                except TrajectoryError as exc:
                    return StoreError(f"{key} file {name} is unreadable ({exc.message})", **where)
                continue
            if st.st_size != want.get("bytes"):
                return StoreError(f"{key} file {name} has {st.st_size} bytes, its record says {want.get('bytes')}",
                                  **where)
            if verify or st.st_mtime_ns != want.get("mtime_ns"):
                digest = hashlib.sha256(p.read_bytes()).hexdigest()
                if digest != want.get("sha256"):
                    return StoreError(f"{key} file {name} does not match its SHA-256 in the record", **where)
        return None

    @staticmethod
    def _read_doc(path: Path) -> dict[str, Any]:
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError) as exc:
            raise StoreError(f"record is unreadable ({type(exc).__name__ if isinstance(exc, RecursionError) else exc})",
                             file=path) from None
        if not isinstance(doc, dict) or "run_id" not in doc or "spec" not in doc:
            raise StoreError("record lacks run_id or spec", file=path)
        return doc

    def statuses(self) -> dict[str, str]:
        """``{run_id: status}`` of every finished run."""
        return dict(self._connect().execute("SELECT run_id, status FROM runs"))

    def load(self, run_id: str, *, trajectories: bool = True) -> RunRecord:
        """The record of a finished run (with its trajectories unless told otherwise).

        A record that does not check out (see :func:`validate_record`), or a trajectory
        of another size or SHA-256 than its record says, raises StoreError naming the
        file and the field."""
        rec = self.runs_dir / run_id / "record.json"
        if not _RUN_ID.fullmatch(str(run_id)) or not rec.exists():
            raise StoreError(f"no finished run {run_id!r}", file=self.root)
        doc = validate_record(self._read_doc(rec), rec)
        trajs: dict[str, Trajectory | None] = {"trajectory": None, "ground_truth": None}
        if trajectories:
            sums = doc.get("checksums") or {}
            for key, name in doc.get("files", {}).items():
                p = _check_name(rec.parent, key, name, rec)
                want = sums.get(name)
                try:
                    if want is not None:
                        if file_digest(p.read_bytes()) != {k: want.get(k) for k in ("bytes", "sha256")}:
                            raise StoreError("does not match the size and SHA-256 its record gives it", file=p,
                                             field=f"files.{key}")
                    trajs[key] = Trajectory.from_tum(p)
                except FileNotFoundError:
                    raise StoreError("is missing", file=p, field=f"files.{key}") from None
                except TrajectoryError as exc:
                    raise StoreError(f"trajectory unreadable ({exc})", file=p) from None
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
                planned = {r["run_id"]: i for i, r in enumerate(plan.get("runs", []))}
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
