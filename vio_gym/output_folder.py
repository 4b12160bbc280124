"""What vio_gym may delete or overwrite: only files it can prove it wrote.

The proof is a manifest (:data:`MANIFEST`) in the output folder listing every file
vio_gym wrote there, relative to the folder, with its size and SHA-256. A file counts as
vio_gym's (:func:`survey`) only if it is listed *and* its content still matches its
hash; a file that is not listed (the user's addition) or that changed since (the user's
edit) is the user's, and vio_gym never deletes or replaces it. A manifest copied into
another folder proves nothing there: its hashes match only copies of vio_gym's own
files, and everything else in that folder stays.

- ``--force`` (``vio-gym synth``) replaces a folder only if it holds nothing but
  vio_gym's own unchanged files (:func:`check_replaceable`), and never the current
  folder, one of its parents, the home folder or the file-system root.
- Output options that write into a folder (``report --to``, ``card --out``,
  ``run --save``) replace an existing file only if it is vio_gym's, or with
  ``--overwrite`` (:class:`OwnedOutput`); the files written are added to the manifest.
- A missing parent folder of an output is created only inside the current folder
  (:func:`check_parent`); elsewhere the user creates it.

:func:`remove_owned` is the one deletion: it deletes the listed files whose content
matches, leaves every other file, and removes a folder only when it is empty afterwards.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vio_gym.errors import VioGymError

#: The manifest's file name (the name of the marker of versions before manifests, whose
#: content -- a command name without files -- proves nothing now).
MANIFEST = ".vio_gym_output"
#: Kept for callers of the old name.
MARKER = MANIFEST
_CHUNK = 1 << 20


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's content."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, dict[str, Any]] | None:
    """The files the manifest of ``folder`` lists (relative POSIX path -> ``{"sha256",
    "size"}``), or None if there is no readable manifest with a file list."""
    path = Path(folder) / MANIFEST
    try:
        if path.is_symlink() or not path.is_file():
            return None
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, dict):
        return None
    out = {}
    for rel, rec in files.items():
        if (isinstance(rel, str) and isinstance(rec, dict) and isinstance(rec.get("sha256"), str)
                and isinstance(rec.get("size"), int) and _safe_rel(rel)):
            out[rel] = {"sha256": rec["sha256"], "size": rec["size"]}
    return out


def _safe_rel(rel: str) -> bool:
    parts = rel.split("/")
    return bool(rel) and not rel.startswith("/") and all(p not in ("", ".", "..") for p in parts) \
        and rel != MANIFEST


def _walk_files(folder: Path) -> Iterable[tuple[str, os.DirEntry]]:
    """Every non-folder entry under ``folder`` (symbolic links not followed), by relative path."""
    stack = [(folder, "")]
    while stack:
        here, prefix = stack.pop()
        with os.scandir(here) as it:
            for e in it:
                rel = f"{prefix}{e.name}"
                if e.is_dir(follow_symlinks=False):
                    stack.append((Path(e.path), rel + "/"))
                elif rel != MANIFEST:
                    yield rel, e


def write_manifest(folder: str | os.PathLike[str], command: str,
                   files: Iterable[str] | dict[str, dict[str, Any]] | None = None) -> Path:
    """Write the manifest of ``folder``: ``files`` (relative paths, hashed now, or already
    hashed records) merged into the files it listed before; ``files=None``: every regular
    file under ``folder``, hashed now (for a folder vio_gym has just written whole)."""
    from vio_gym import __version__
    from vio_gym.atomic import atomic_write

    folder = Path(folder)
    listed = read_manifest(folder) or {}
    if files is None:
        records = {rel: _record(Path(e.path)) for rel, e in _walk_files(folder)
                   if e.is_file(follow_symlinks=False)}
        listed = {}
    elif isinstance(files, dict):
        records = dict(files)
    else:
        records = {rel: _record(folder / rel) for rel in files}
    listed.update(records)
    doc = {"written_by": f"vio-gym {command}", "version": __version__,
           "note": "files vio-gym wrote here with their SHA-256: it deletes or replaces only these, unchanged",
           "files": dict(sorted(listed.items()))}
    return atomic_write(folder / MANIFEST, json.dumps(doc, indent=1) + "\n")


def _record(path: Path) -> dict[str, Any]:
    return {"sha256": file_sha256(path), "size": path.stat().st_size}


def _matches(path: Path, rec: dict[str, Any]) -> bool:
    try:
        st = path.lstat()
        import stat as _stat

        if not _stat.S_ISREG(st.st_mode) or st.st_size != rec["size"]:
            return False
        return file_sha256(path) == rec["sha256"]
    except OSError:
        return False


@dataclass
class Survey:
    """What a folder holds, by whose it is."""

    folder: Path
    manifest: bool = False
    owned: list[str] = field(default_factory=list)     # listed, content matches: vio_gym's
    changed: list[str] = field(default_factory=list)   # listed, content differs: the user's now
    foreign: list[str] = field(default_factory=list)   # not listed (or not a regular file): the user's

    @property
    def users(self) -> list[str]:
        """Every file that is not provably vio_gym's."""
        return sorted(self.changed + self.foreign)


def survey(folder: str | os.PathLike[str]) -> Survey:
    """Sort the files under ``folder`` into vio_gym's own (listed in its manifest, content
    unchanged) and the user's (changed since, or not listed)."""
    folder = Path(folder)
    listed = read_manifest(folder)
    out = Survey(folder, manifest=listed is not None)
    listed = listed or {}
    for rel, e in _walk_files(folder):
        rec = listed.get(rel)
        if rec is None:
            out.foreign.append(rel)
        elif _matches(Path(e.path), rec):
            out.owned.append(rel)
        else:
            out.changed.append(rel)
    return out


def is_owned(folder: str | os.PathLike[str], path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` (inside ``folder``) is listed in ``folder``'s manifest with its
    current content: a file vio_gym wrote and nobody changed since."""
    folder, path = Path(folder), Path(path)
    try:
        rel = Path(os.path.abspath(path)).relative_to(os.path.abspath(folder)).as_posix()
    except ValueError:
        return False
    rec = (read_manifest(folder) or {}).get(rel)
    return rec is not None and _matches(path, rec)


def remove_owned(folder: str | os.PathLike[str]) -> Survey:
    """Delete the files of ``folder`` that are vio_gym's (listed, content unchanged) and
    nothing else; then the manifest, the subfolders left empty and ``folder`` itself if it
    is empty. Returns the survey (what was deleted: ``owned``; what stays: ``users``)."""
    folder = Path(folder)
    found = survey(folder)
    for rel in found.owned:
        try:
            os.unlink(folder / rel)
        except FileNotFoundError:
            pass
    if found.users:
        # the user's files stay; the manifest keeps listing only what is still there
        write_manifest_records(folder, {})
    else:
        try:
            os.unlink(folder / MANIFEST)
        except FileNotFoundError:
            pass
    _remove_empty_folders(folder)
    return found


def write_manifest_records(folder: Path, keep: dict[str, dict[str, Any]]) -> None:
    """Rewrite the manifest of ``folder`` keeping only listed files that still match (and
    ``keep``); removes it if nothing is left."""
    listed = read_manifest(folder) or {}
    left = {rel: rec for rel, rec in listed.items() if _matches(folder / rel, rec)}
    left.update(keep)
    if left:
        from vio_gym.atomic import atomic_write

        doc = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
        doc["files"] = dict(sorted(left.items()))
        atomic_write(folder / MANIFEST, json.dumps(doc, indent=1) + "\n")
    else:
        try:
            os.unlink(folder / MANIFEST)
        except FileNotFoundError:
            pass


def _remove_empty_folders(folder: Path) -> None:
    """Remove the empty subfolders of ``folder`` (deepest first) and ``folder`` if empty."""
    for here, dirs, _files in os.walk(folder, topdown=False):
        for d in dirs:
            p = os.path.join(here, d)
            if not os.path.islink(p):
                try:
                    os.rmdir(p)
                except OSError:
                    pass  # not empty: something of the user's is in it
    try:
        os.rmdir(folder)
    except OSError:
        pass


def _protected(path: Path, flag: str, error: type[VioGymError]) -> None:
    real = path.resolve()
    cwd = Path.cwd().resolve()
    home = Path.home().resolve()
    if real in {cwd, *cwd.parents, home, Path(real.anchor)}:
        what = "the current folder" if real == cwd else ("the home folder" if real == home
                                                         else "a parent of the current folder")
        raise error(f"is {what}; {flag} never replaces it", file=path)


def check_replaceable(
    folder: str | os.PathLike[str],
    *,
    force: bool,
    error: type[VioGymError] = VioGymError,
    flag: str = "--force",
) -> bool:
    """Whether ``folder`` exists and may be replaced; raises ``error`` if it may not.

    Returns False if ``folder`` does not exist (nothing to replace), True if it exists,
    ``force`` is given, it is not the current folder, a parent of it, the home folder or
    the root, and every file in it is vio_gym's own, unchanged (listed in its manifest
    with the hash it has now). Nothing is deleted here.
    """
    path = Path(folder)
    if not path.exists() and not path.is_symlink():
        return False
    if not force:
        raise error(f"output folder exists (use {flag} to replace a folder vio-gym wrote)", file=path)
    if path.is_symlink() or not path.is_dir():
        raise error(f"is not a folder vio-gym wrote ({'a symbolic link' if path.is_symlink() else 'a file'}); "
                    f"{flag} replaces only those", file=path)
    _protected(path, flag, error)
    found = survey(path)
    if not found.manifest:
        raise error(f"was not written by vio-gym (no manifest {MANIFEST} of its files in it); {flag} replaces "
                    "only folders vio-gym wrote: remove it yourself or choose another --out", file=path)
    users = found.users
    if users:
        what = "changed since vio-gym wrote it" if not found.foreign else "not written by vio-gym"
        raise error(f"holds {len(users)} file(s) {what} ({', '.join(users[:3])}{', ...' if len(users) > 3 else ''}); "
                    f"{flag} replaces only a folder of vio-gym's own unchanged files: move them away or "
                    "choose another --out", file=path)
    return True


def replace_folder(new: str | os.PathLike[str], out: str | os.PathLike[str], *,
                   error: type[VioGymError] = VioGymError, flag: str = "--force") -> None:
    """Put the finished folder ``new`` in the place of ``out``: ``out``'s own files are
    deleted first (:func:`remove_owned`), and if anything of the user's appeared in it
    meanwhile, ``out`` keeps it and ``new`` is left where it is (``error`` raised)."""
    new, out = Path(new), Path(out)
    if out.exists() or out.is_symlink():
        check_replaceable(out, force=True, error=error, flag=flag)
        found = remove_owned(out)
        if out.exists():
            raise error(f"holds files vio-gym did not write ({', '.join(found.users[:3])}), added meanwhile: "
                        "they stay, and the new output was not put in its place", file=out)
    new.rename(out)


def check_parent(path: str | os.PathLike[str], *, option: str,
                 error: type[VioGymError] = VioGymError) -> Path:
    """``path`` if its parent folder exists or may be made: a missing parent is created
    only inside the current folder; elsewhere ``error`` asks the user to create it."""
    p = Path(path)
    parent = Path(os.path.abspath(p)).parent
    if parent.is_dir():
        return p
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise error(f"is not a folder, so {option} cannot be written under it", file=probe)
    cwd = Path(os.path.abspath(os.getcwd()))
    if parent == cwd or cwd in parent.parents:
        return p
    raise error(f"folder does not exist; vio-gym creates missing folders only inside the current folder: "
                f"create it first or choose another {option}", file=parent)


class OwnedOutput:
    """Guard the writes into an output folder: a file that exists there is replaced only
    if it is vio_gym's own (listed in the manifest, unchanged) or with ``overwrite``; the
    files written are added to the manifest when the block ends.

    Every write through :func:`vio_gym.atomic.atomic_write` into ``folder`` (or below it)
    while the block runs is checked before it replaces anything and recorded after.
    :meth:`check` checks named files up front, before any work.

    Example:
        >>> with OwnedOutput("out", command="run", option="--save") as out:  # doctest: +SKIP
        ...     out.check("result.json")
        ...     atomic_write("out/result.json", "{}")
    """

    def __init__(self, folder: str | os.PathLike[str], *, command: str, option: str,
                 overwrite: bool = False, error: type[VioGymError] = VioGymError) -> None:
        self.folder = Path(folder)
        self.command = command
        self.option = option
        self.overwrite = overwrite
        self.error = error
        self._written: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._real = os.path.realpath(self.folder)

    def _rel(self, path: str | os.PathLike[str]) -> str | None:
        real = os.path.realpath(path)
        if not real.startswith(self._real + os.sep):
            return None
        return Path(real).relative_to(self._real).as_posix()

    def covers(self, path: str | os.PathLike[str]) -> bool:
        return self._rel(path) is not None

    def check(self, path: str | os.PathLike[str]) -> None:
        """Raise unless ``path`` (relative to the folder, or absolute) may be written (call
        it before a long computation; the writes in the block are checked anyway)."""
        p = Path(path)
        if not p.is_absolute() and self._rel(p) is None:
            p = self.folder / p
        if not (p.exists() or p.is_symlink()) or self.overwrite:
            return
        rel = self._rel(p)
        if rel is not None and rel in self._written:
            return
        if p.is_symlink() or not p.is_file():
            raise self.error(f"exists and is not a file vio-gym wrote; {self.option} does not replace it "
                             "(choose another folder)", file=p)
        if rel is not None and rel != MANIFEST and is_owned(self._real, p):
            return
        raise self.error(f"exists and was not written by vio-gym (or changed since); {self.option} replaces only "
                         "vio-gym's own files: add --overwrite to replace it, or choose another folder", file=p)

    def check_folder(self) -> None:
        """Raise unless the folder is one (or may be made: only inside the current folder
        if its parent is missing); nothing is created."""
        if self.folder.is_symlink() and not self.folder.is_dir():
            raise self.error("is a broken symbolic link; choose another " + self.option, file=self.folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise self.error("exists and is not a folder; choose another " + self.option, file=self.folder)
        check_parent(self.folder, option=self.option, error=self.error)

    def record(self, path: str | os.PathLike[str], sha256: str, size: int) -> None:
        rel = self._rel(path)
        if rel is not None and rel != MANIFEST:
            with self._lock:
                self._written[rel] = {"sha256": sha256, "size": size}

    def __enter__(self) -> OwnedOutput:
        from vio_gym.atomic import add_write_watcher

        self.check_folder()
        if os.path.exists(os.path.join(self._real, MANIFEST)) and not self.overwrite \
                and read_manifest(self._real) is None:
            raise self.error(f"{MANIFEST} exists and is not a manifest vio-gym wrote; {self.option} leaves the "
                             "folder alone (add --overwrite, or choose another folder)", file=self.folder)
        add_write_watcher(self)
        return self

    def __exit__(self, *exc: object) -> None:
        from vio_gym.atomic import remove_write_watcher

        remove_write_watcher(self)
        if self._written:
            write_manifest(self._real, self.command, self._written)


def check_output_options(args: Any, *names: str, error: type[VioGymError] = VioGymError) -> None:
    """:func:`check_parent` for each output option ``args.<name>`` that is given (named
    ``--name`` in the message): a command fails before any work, and makes no missing
    folder outside the current folder."""
    for name in names:
        value = getattr(args, name, None)
        if value:
            check_parent(value, option="--" + name.replace("_", "-"), error=error)



class _OutputFiles(contextlib.ExitStack):
    """The guards of :func:`guard_output_files`, entered together."""

    def __init__(self, guards: list[OwnedOutput]) -> None:
        super().__init__()
        self.guards = guards

    def __enter__(self) -> _OutputFiles:
        super().__enter__()
        for guard in self.guards:
            self.enter_context(guard)
        return self


def guard_output_files(args: Any, *names: str, command: str,
                       error: type[VioGymError] = VioGymError) -> _OutputFiles:
    """Check the single-file output options ``args.<name>`` (``--name``) before any work:
    a missing parent folder only inside the current folder (:func:`check_parent`), and an
    existing file replaced only if it is vio_gym's own (listed unchanged in its folder's
    manifest) or with ``args.overwrite``. Returns the guards, not yet entered: write the
    files inside ``with`` it, and each is recorded in its folder's manifest (so the next
    run of the same command may replace it)."""
    check_output_options(args, *names, error=error)
    guards: dict[str, OwnedOutput] = {}
    overwrite = bool(getattr(args, "overwrite", False))
    for name in names:
        value = getattr(args, name, None)
        if not value:
            continue
        parent = Path(value).parent
        guard = guards.get(os.path.realpath(parent))
        if guard is None:
            guard = guards[os.path.realpath(parent)] = OwnedOutput(
                parent, command=command, option="--" + name.replace("_", "-"), overwrite=overwrite, error=error)
        guard.check(Path(value).name)
    return _OutputFiles(list(guards.values()))
