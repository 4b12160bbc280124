"""On-disk, memory-mapped cache of fixed-shape frames, keyed by a content/parameter hash.

Decoding or rendering a frame is paid once: the first use writes it into a cache entry,
every later use (in this process or any other) reads it back through a memory map.

Layout, under the cache root (env var ``VIO_GYM_CACHE``, default ``~/.cache/vio_gym``)::

    <root>/.vio_gym_cache-<inode>        marker: vio_gym made this folder its cache (empty)
    <root>/<namespace>/<key>/meta.json   shape, dtype, count, the caller's metadata and the
                                         entry's files (inode and size of the two below,
                                         SHA-256 of each side-array file)
    <root>/<namespace>/<key>/data.bin    count * prod(shape) items, frame i at offset i
    <root>/<namespace>/<key>/filled.bin  one byte per frame: 1 once frame i is complete
    <root>/<namespace>/<key>/NAME.npz    side arrays (an index), written byte-for-byte
                                         the same for the same arrays

Ownership: vio_gym deletes only what it can prove it wrote. The root is a cache only if
vio_gym created it, found it empty, or it is the default ``~/.cache/vio_gym``; its
marker (an empty file) is named by the folder's inode, so a marker copied into another
folder proves nothing there. A folder that is none of these (``VIO_GYM_CACHE`` pointing at a folder of
the user's) is never used: opening an entry raises :class:`CacheFolderError` (an
``OSError``, so the sources fall back to decoding or rendering every time) and ``prune``
deletes nothing. Inside the root, an entry is evicted only if every file in its folder is
provably its own: ``data.bin`` and ``filled.bin`` with the inode and size ``meta.json``
recorded when they were made (a copy has other inodes), side arrays whose SHA-256 it
lists. An entry folder holding anything else is never evicted.

Size cap: the cache holds at most ``VIO_GYM_CACHE_MAX`` bytes of frames (``200M``,
``20G``, ``1.5GiB`` or a plain byte count; ``0`` or ``none``: no cap; default
:data:`DEFAULT_MAX`), counted as the disk the entries really use (their files are
sparse). Opening an entry marks it used; when an entry is opened and while frames are
stored, the least recently used *other* entries are evicted until the cache fits. An
entry renamed away before it is deleted, so a process opening it meanwhile makes a fresh
one, and a process still holding the old one's memory map keeps reading valid frames.
:meth:`FrameCache.get_or_compute` stops storing new frames of an entry that alone has
reached the cap (it computes them instead). ``vio-gym cache info|prune`` shows and
empties the cache (:func:`cache_entries`, :func:`prune_cache`).

Concurrency and atomicity: the entry's files are created complete (a sparse file of the
full size) under temporary names and renamed into place, so a reader never sees a short
file; racing creators agree on the first one renamed. A writer stores frame ``i`` into
``data.bin`` first and only then sets ``filled[i]``, so a reader that sees the flag sees
the whole frame.

A full disk is an ``OSError`` (``ENOSPC``), never a ``SIGBUS``: frames and flags are
written with ``pwrite`` (a write to a sparse file that finds no free block fails), never
through a memory map (where the same failure is a ``SIGBUS`` that kills the process);
``filled.bin`` is written out whole when the entry is made, and the maps are read-only
and read only frames already stored. :meth:`FrameCache.get_or_compute` then stops
storing and hands out the computed frame (with a warning). Two processes filling the same frame write the same bytes (frames are
deterministic functions of the key), which is harmless. A process killed mid-frame
leaves the flag unset, and the frame is simply produced again. Pages are not fsync'ed
per frame (the page cache is shared by all processes); after a machine crash, delete
the cache folder.

Example:
    >>> import numpy as np
    >>> from vio_gym.data.frame_cache import FrameCache, cache_key
    >>> cache = FrameCache("doc", cache_key({"example": 1}), shape=(2, 4), dtype=np.uint8, count=3)
    >>> cache.has(0)
    False
    >>> cache.put(0, np.ones((2, 4), np.uint8))
    >>> int(cache.get(0).sum()), cache.has(0)
    (8, True)
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import secrets
import stat
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError, VioGymError

ENV_VAR = "VIO_GYM_CACHE"
#: The marker file of a cache root vio_gym made (or found empty, or the default one).
ROOT_MARKER = ".vio_gym_cache"
_ENTRY_FILES = ("data.bin", "filled.bin")
_ARRAY_NAME = re.compile(r"[A-Za-z0-9_-]+")
_FULL_DISK = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
MAX_ENV_VAR = "VIO_GYM_CACHE_MAX"
#: The cap when ``VIO_GYM_CACHE_MAX`` is not set (bytes): 20 GiB.
DEFAULT_MAX = 20 * 1024**3
#: Bytes of new frames an entry stores between two checks of the cap.
_CHECK_EVERY = 64 * 1024**2
_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+)\s*([kKmMgGtT]?)(i?[bB])?\s*$")


def parse_size(text: str | int | float, field: str = MAX_ENV_VAR) -> int | None:
    """Bytes of ``"200M"``, ``"1.5GiB"``, ``"500MB"`` or ``"1048576"`` (K, M, G, T are
    powers of 1024); None for ``0``, ``none`` or ``unlimited`` (no cap)."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
        if not value >= 0 or value == float("inf"):
            raise VioGymError(f"a size must be a finite number of bytes >= 0, got {text!r}", field=field)
        return None if value == 0 else int(value)
    if isinstance(text, str) and text.strip().lower() in ("none", "unlimited", "off"):
        return None
    m = _SIZE.match(str(text))
    if m is None:
        raise VioGymError(f"a size is a number with an optional K, M, G or T (200M, 2G), got {text!r}",
                          field=field)
    value = float(m.group(1)) * 1024 ** " KMGT".index((m.group(2) or " ").upper())
    return None if value == 0 else int(value)


class CacheFolderError(StoreError, OSError):
    """The cache root is a folder vio_gym did not make for its cache (an ``OSError``:
    the sources fall back to working without a cache)."""


def default_cache_root() -> Path:
    return Path.home() / ".cache" / "vio_gym"


def _marker(root: Path) -> Path:
    return root / f"{ROOT_MARKER}-{root.stat().st_ino}"


def _marker_ok(root: Path) -> bool:
    try:
        return not root.is_symlink() and stat.S_ISREG(_marker(root).lstat().st_mode)
    except OSError:
        return False


def cache_root_owned(root: str | os.PathLike[str] | None = None) -> bool:
    """Whether ``root`` holds vio_gym's marker for this very folder (not a copied one)."""
    return _marker_ok(Path(root) if root is not None else cache_root())


def claim_cache_root(root: str | os.PathLike[str] | None = None) -> Path:
    """Make ``root`` vio_gym's cache folder (create and mark it) or check that it is one.

    A folder is marked if vio_gym creates it here, if it is empty, or if it is the default
    ``~/.cache/vio_gym`` (vio_gym's by name). Any other folder raises
    :class:`CacheFolderError` and nothing is written into it."""
    base = Path(root) if root is not None else cache_root()
    if _marker_ok(base):
        return base
    if base.is_symlink() or (base.exists() and not base.is_dir()):
        raise CacheFolderError("is not a folder; point VIO_GYM_CACHE at a new or empty folder", file=base)
    base.mkdir(parents=True, exist_ok=True)
    try:
        names = [n for n in os.listdir(base) if not n.startswith(ROOT_MARKER)]
    except OSError as exc:
        raise CacheFolderError(f"cannot list the cache folder ({exc.strerror})", file=base) from None
    if names and os.path.abspath(base) != os.path.abspath(default_cache_root()):
        raise CacheFolderError(
            f"is not a folder vio-gym made for its cache (no {ROOT_MARKER} of its own) and holds other files; "
            "vio-gym keeps its cache only in a folder it made or found empty: point VIO_GYM_CACHE at one",
            file=base)
    try:  # empty (it costs no disk); its name is the proof
        os.close(os.open(_marker(base), os.O_WRONLY | os.O_CREAT, 0o644))
    except OSError as exc:
        raise CacheFolderError(f"cannot mark the cache folder ({exc.strerror})", file=base) from None
    return base


def cache_max() -> int | None:
    """The cap in bytes (``$VIO_GYM_CACHE_MAX``, default :data:`DEFAULT_MAX`); None: no cap."""
    env = os.environ.get(MAX_ENV_VAR)
    return DEFAULT_MAX if env is None or not env.strip() else parse_size(env)


@dataclass(frozen=True)
class CacheEntry:
    """One entry on disk: its folder, the bytes it uses and reserves, frames filled, last use."""

    path: Path
    namespace: str
    key: str
    used_bytes: int
    reserved_bytes: int
    count: int
    filled: int
    last_used: float
    meta: dict
    #: whether every file of the entry is provably vio_gym's (only such an entry is evicted);
    #: None unless listed with ``details``
    owned: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"path": str(self.path), "namespace": self.namespace, "key": self.key, "used_bytes": self.used_bytes,
                "reserved_bytes": self.reserved_bytes, "count": self.count, "filled": self.filled,
                "last_used": self.last_used, "meta": self.meta, "owned": self.owned}


def _disk_bytes(folder: Path) -> int:
    total = 0
    try:
        for e in os.scandir(folder):
            if e.is_file(follow_symlinks=False):
                total += e.stat(follow_symlinks=False).st_blocks * 512
    except OSError:
        pass
    return total


def cache_entries(root: str | os.PathLike[str] | None = None, *, details: bool = False) -> list[CacheEntry]:
    """The cache's entries (``<root>/<namespace>/<key>/meta.json``), least recently used
    first. With ``details``, frames filled, metadata and whether the entry is provably
    vio_gym's are read too (slower)."""
    base = Path(root) if root is not None else cache_root()
    out = []
    owned_root = _marker_ok(base)
    try:
        namespaces = [e for e in os.scandir(base) if e.is_dir(follow_symlinks=False)]
    except OSError:
        return []
    for ns in namespaces:
        try:
            keys = [e for e in os.scandir(ns.path) if e.is_dir(follow_symlinks=False) and not e.name.startswith(".")]
        except OSError:
            continue
        for k in keys:
            folder = Path(k.path)
            meta_path = folder / "meta.json"
            try:
                last = meta_path.stat().st_mtime
            except OSError:
                continue  # not an entry (or one being made): not ours to count
            reserved = 0
            for name in ("data.bin", "filled.bin"):
                try:
                    reserved += (folder / name).stat().st_size
                except OSError:
                    pass
            count = filled = 0
            meta: dict = {}
            if details:
                try:
                    doc = json.loads(meta_path.read_text(encoding="utf-8"))
                    count, meta = int(doc.get("count", 0)), dict(doc.get("meta") or {})
                    filled = int(np.count_nonzero(np.fromfile(folder / "filled.bin", dtype=np.uint8)))
                except (OSError, ValueError):
                    pass
            owned = (owned_root and entry_files(folder) is not None) if details else None
            out.append(CacheEntry(folder, ns.name, k.name, _disk_bytes(folder), reserved, count, filled, last, meta,
                                  owned))
    return sorted(out, key=lambda e: e.last_used)


def _sha_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def entry_files(folder: str | os.PathLike[str]) -> list[str] | None:
    """The files of the entry in ``folder`` if every file there is provably vio_gym's own
    (``meta.json`` naming ``data.bin`` and ``filled.bin`` by their inode and size, and
    each side-array file by its SHA-256); None if anything in it is not."""
    folder = Path(folder)
    try:
        doc = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
        files = doc["files"]
        arrays = doc.get("arrays") or {}
        names = sorted(os.listdir(folder))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(files, dict) or sorted(files) != list(_ENTRY_FILES):
        return None
    for name in names:
        p = folder / name
        try:
            st = p.lstat()
        except OSError:
            return None
        if not stat.S_ISREG(st.st_mode):
            return None
        if name in _ENTRY_FILES:
            rec = files[name]
            if not isinstance(rec, dict) or rec.get("inode") != st.st_ino or rec.get("size") != st.st_size:
                return None
        elif name != "meta.json":
            if not isinstance(arrays, dict) or arrays.get(name) is None or _sha_of(p) != arrays[name]:
                return None
    if not all(n in names for n in ("meta.json", *_ENTRY_FILES)):
        return None
    return names


def remove_entry(folder: str | os.PathLike[str]) -> bool:
    """Delete one entry if all its files are provably vio_gym's (:func:`entry_files`);
    renamed away first (atomic), so no process opens it half-deleted. False if it is not
    (nothing is deleted then) or it is gone."""
    folder = Path(folder)
    if entry_files(folder) is None:
        return False
    gone = folder.with_name(f".evicted-{folder.name}-{secrets.token_hex(4)}")
    try:
        os.rename(folder, gone)
    except OSError:
        return False
    names = entry_files(gone)
    if names is None:  # changed between the check and the rename: put it back untouched
        try:
            os.rename(gone, folder)
        except OSError:
            pass
        return False
    for name in names:
        try:
            os.unlink(gone / name)
        except FileNotFoundError:
            pass
    try:
        os.rmdir(gone)
    except OSError:  # something appeared meanwhile: it stays, under the entry's name if free
        try:
            os.rename(gone, folder)
        except OSError:
            pass
    return True


def prune_cache(max_bytes: int | None = 0, root: str | os.PathLike[str] | None = None,
                keep: str | os.PathLike[str] | None = None) -> list[CacheEntry]:
    """Evict least recently used entries until the cache uses at most ``max_bytes``
    (0: empty it; None: nothing to do); ``keep`` is never evicted, nor an entry that is
    not provably vio_gym's, nor anything in a root that is not its cache folder
    (:func:`cache_root_owned`). Returns the evicted."""
    if max_bytes is None or not cache_root_owned(root):
        return []
    entries = cache_entries(root)
    total = sum(e.used_bytes for e in entries)
    keep_path = None if keep is None else Path(keep)
    evicted = []
    for e in entries:
        if total <= max_bytes:
            break
        if keep_path is not None and e.path == keep_path:
            continue
        if remove_entry(e.path):  # False for an entry that is not provably vio_gym's: kept
            total -= e.used_bytes
            evicted.append(e)
    return evicted


def cache_root() -> Path:
    """The cache root: ``$VIO_GYM_CACHE`` or ``~/.cache/vio_gym``."""
    env = os.environ.get(ENV_VAR)
    return Path(env).expanduser() if env else default_cache_root()


def _npz_bytes(arrays: dict[str, Any]) -> bytes:
    """``np.savez``'s format with fixed zip time stamps: the same arrays, the same bytes."""
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, value in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)
    return buf.getvalue()


def _write_zeros(fd: int, size: int) -> None:
    block = bytes(min(size, 1 << 20))
    done = 0
    while done < size:
        done += os.write(fd, block[: size - done])


def cache_key(params: Any, length: int = 24) -> str:
    """A hex key of any JSON-serialisable value (canonical: sorted keys, no spaces)."""
    blob = json.dumps(params, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:length]


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer, np.floating)):
        return obj.item()
    if isinstance(obj, (Path, os.PathLike)):
        return os.fspath(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


class FrameCache:
    """A cache entry: ``count`` frames of one ``shape`` and ``dtype``.

    Args:
        namespace: a folder name grouping entries of one kind (``synthetic``, ``bag``).
        key: content/parameter hash of the sequence (see :func:`cache_key`).
        shape: shape of one frame, e.g. ``(2, 540, 720)`` for a stereo pair.
        dtype: element type.
        count: number of frames.
        meta: small JSON-serialisable description stored with the entry.
        root: cache root (default :func:`cache_root`).

    The entry is created on first use. Opening an existing entry with a different shape,
    dtype or count raises :class:`StoreError`; a root that is not vio_gym's cache folder
    raises :class:`CacheFolderError` (see :func:`claim_cache_root`).
    """

    def __init__(self, namespace: str, key: str, *, shape: tuple[int, ...], dtype: Any,
                 count: int, meta: dict[str, Any] | None = None,
                 root: str | os.PathLike[str] | None = None) -> None:
        if not key or any(c in key for c in "/\\") or key.startswith("."):
            raise StoreError(f"invalid cache key {key!r}", field="key")
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self.count = int(count)
        if self.count <= 0 or any(s <= 0 for s in self.shape):
            raise StoreError(f"invalid cache entry size count={count}, shape={shape}", field="shape")
        self.root = claim_cache_root(root)
        self.dir = self.root / namespace / key
        self._frame_bytes = int(np.prod(self.shape)) * self.dtype.itemsize
        self._create(meta or {})
        self.max_bytes = cache_max()
        self._since_check = 0
        self._full = False
        try:
            os.utime(self.dir / "meta.json")  # marks it used (the LRU order)
        except OSError:
            pass
        self._enforce_cap()
        # read-only maps: every write is a pwrite (a full disk is ENOSPC, not SIGBUS)
        self._data = np.memmap(self.dir / "data.bin", dtype=self.dtype, mode="r",
                               shape=(self.count,) + self.shape)
        self._filled = np.memmap(self.dir / "filled.bin", dtype=np.uint8, mode="r",
                                 shape=(self.count,))
        self._wfd: int | None = None
        self._ffd: int | None = None

    # -- creation --------------------------------------------------------------------
    def _meta(self, extra: dict[str, Any]) -> dict[str, Any]:
        doc = {"shape": list(self.shape), "dtype": self.dtype.str, "count": self.count, "meta": extra}
        files = {}
        for name in _ENTRY_FILES:
            st = (self.dir / name).stat()
            files[name] = {"inode": st.st_ino, "size": st.st_size}
        doc["files"] = files  # the proof that these very files are vio_gym's (what eviction checks)
        return doc

    def _create(self, meta: dict[str, Any]) -> None:
        meta_path = self.dir / "meta.json"
        if meta_path.exists():
            self._check(meta_path)
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        for name, size in (("data.bin", self._frame_bytes * self.count), ("filled.bin", self.count)):
            final = self.dir / name
            if final.exists():
                continue
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", dir=self.dir)
            try:
                try:
                    if name == "filled.bin":  # the flags written out: setting one never needs a block
                        _write_zeros(fd, size)
                    else:
                        os.ftruncate(fd, size)  # sparse: costs no disk until written (by pwrite)
                finally:
                    os.close(fd)
                try:
                    os.link(tmp, final)  # fails if another process won the race
                except FileExistsError:
                    pass
            finally:
                os.unlink(tmp)
        # meta.json last: its presence means the entry is complete
        if not meta_path.exists():
            atomic_write(meta_path, json.dumps(self._meta(meta), indent=1, default=_json_default))
        self._check(meta_path)

    def _check(self, meta_path: Path) -> None:
        try:
            got = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise StoreError(f"unreadable cache metadata ({exc})", file=meta_path) from None
        want = {"shape": list(self.shape), "dtype": self.dtype.str, "count": self.count}
        for k in ("shape", "dtype", "count"):
            if got.get(k) != want[k]:
                raise StoreError(
                    f"cache entry holds {k}={got.get(k)!r}, expected {want[k]!r}",
                    file=meta_path, field=k)
        self.meta = got.get("meta", {})
        for name, size in (("data.bin", self._frame_bytes * self.count), ("filled.bin", self.count)):
            p = self.dir / name
            if not p.exists() or p.stat().st_size != size:
                raise StoreError("cache entry is incomplete or truncated", file=p)

    # -- the cap ---------------------------------------------------------------------
    def _enforce_cap(self) -> None:
        """Evict other entries until the cache fits the cap; note whether this one alone
        has reached it (then :meth:`get_or_compute` stops storing)."""
        self._since_check = 0
        if self.max_bytes is None:
            return
        prune_cache(self.max_bytes, self.root, keep=self.dir)
        self._full = _disk_bytes(self.dir) + self._frame_bytes > self.max_bytes

    def _stored(self, nbytes: int) -> None:
        self._since_check += nbytes
        if self.max_bytes is not None and self._since_check >= min(_CHECK_EVERY, self.max_bytes // 8 or 1):
            self._enforce_cap()

    # -- frames ----------------------------------------------------------------------
    def has(self, i: int) -> bool:
        """Whether frame ``i`` is complete in the cache."""
        return bool(self._filled[self._index(i)])

    def get(self, i: int) -> np.ndarray:
        """Frame ``i`` as a read-only view of the memory map (KeyError if not cached)."""
        i = self._index(i)
        if not self._filled[i]:
            raise KeyError(i)
        view = self._data[i]
        out = np.ndarray(view.shape, dtype=view.dtype, buffer=view)  # plain ndarray, shared
        out.setflags(write=False)
        return out

    def put(self, i: int, frame: np.ndarray) -> None:
        """Store frame ``i`` (data first, then its completion flag)."""
        i = self._index(i)
        frame = np.asarray(frame)
        if frame.shape != self.shape:
            raise StoreError(f"frame shape {frame.shape} != cache shape {self.shape}", field="shape")
        self._write(np.ascontiguousarray(frame, dtype=self.dtype), i * self._frame_bytes)
        self._set_filled(i)
        self._stored(self._frame_bytes)

    def _write(self, buf: Any, offset: int) -> None:
        if self._wfd is None:
            # pwrite goes straight to the page cache the maps share; storing through a
            # writable memory map would page-fault on every 4 KiB of a sparse file instead,
            # and a full disk would be a SIGBUS there
            self._wfd = os.open(self.dir / "data.bin", os.O_WRONLY)
        view = memoryview(buf).cast("B")
        while len(view):
            n = os.pwrite(self._wfd, view, offset)
            view, offset = view[n:], offset + n

    def _set_filled(self, i: int) -> None:
        if self._ffd is None:
            self._ffd = os.open(self.dir / "filled.bin", os.O_WRONLY)
        os.pwrite(self._ffd, b"\x01", i)

    def put_parts(self, i: int, *parts: np.ndarray) -> None:
        """Store frame ``i`` from its parts along the first axis (e.g. the two images of a
        stereo pair), without stacking them into a temporary first."""
        i = self._index(i)
        if len(parts) != self.shape[0]:
            raise StoreError(f"{len(parts)} parts for a frame of {self.shape[0]}", field="shape")
        part_bytes = self._frame_bytes // self.shape[0]
        for k, part in enumerate(parts):
            if np.shape(part) != self.shape[1:]:
                raise StoreError(f"part shape {np.shape(part)} != {self.shape[1:]}", field="shape")
            self._write(np.ascontiguousarray(part, dtype=self.dtype), i * self._frame_bytes + k * part_bytes)
        self._set_filled(i)
        self._stored(self._frame_bytes)

    def save_arrays(self, name: str, **arrays: np.ndarray) -> None:
        """Store small side arrays (an index, timestamps) with the entry as ``NAME.npz``,
        atomically; its SHA-256 goes into ``meta.json`` (what proves it vio_gym's). The
        same arrays give the same bytes, so processes saving them at once agree."""
        if not _ARRAY_NAME.fullmatch(name):
            raise StoreError(f"invalid side-array name {name!r}", field="name")
        blob = _npz_bytes(arrays)
        fname = f"{name}.npz"
        atomic_write(self.dir / fname, blob)
        digest = hashlib.sha256(blob).hexdigest()
        meta_path = self.dir / "meta.json"
        doc = json.loads(meta_path.read_text(encoding="utf-8"))
        if (doc.get("arrays") or {}).get(fname) != digest:
            doc["arrays"] = {**(doc.get("arrays") or {}), fname: digest}
            atomic_write(meta_path, json.dumps(doc, indent=1, default=_json_default))

    def load_arrays(self, name: str) -> dict[str, np.ndarray] | None:
        """The side arrays saved under ``name``, or None if there are none (or unreadable)."""
        p = self.dir / f"{name}.npz"
        try:
            with np.load(p) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            return None

    def get_or_compute(self, i: int, compute: Callable[[int], np.ndarray]) -> np.ndarray:
        """Frame ``i`` from the cache, computing and storing it first if missing (once this
        entry alone fills the cache's cap, a missing frame is computed and not stored)."""
        if not self.has(i):
            frame = compute(i)
            if self.try_put(i, frame):
                return self.get(i)
            out = np.array(frame)
            out.setflags(write=False)
            return out
        return self.get(i)

    def try_put(self, i: int, *parts: np.ndarray) -> bool:
        """Store frame ``i`` (one array, or its parts as :meth:`put_parts` takes them) unless
        the disk is full: then warn once, store nothing more in this entry, and return
        False, so the caller goes on with the frame it computed. Other errors raise."""
        return self._unless_full(lambda: self.put(i, parts[0]) if len(parts) == 1 else self.put_parts(i, *parts))

    def try_put_prefix(self, i: int, data: bytes | bytearray | memoryview) -> bool:
        """Store the first ``len(data)`` bytes of frame ``i`` (a uint8 entry holding records
        of varying length up to a frame: the rest of the frame is never written, so it
        costs no disk in the sparse file; the record must say its own length), then its
        flag; as :meth:`try_put` on a full disk."""
        i = self._index(i)
        if self.dtype != np.uint8 or len(self.shape) != 1:
            raise StoreError("a prefix is stored only in an entry of flat uint8 frames", field="shape")
        if len(data) > self._frame_bytes:
            raise StoreError(f"a record of {len(data)} bytes does not fit a frame of {self._frame_bytes}",
                             field="shape")

        def store() -> None:
            self._write(data, i * self._frame_bytes)
            self._set_filled(i)
            self._stored(len(data))

        return self._unless_full(store)

    def _unless_full(self, store: Callable[[], None]) -> bool:
        """Run ``store`` unless this entry met a full disk before; on a full disk now, warn
        once and store nothing more (False). Other errors raise."""
        if self._full:
            return False
        try:
            store()
            return True
        except OSError as exc:
            if exc.errno not in _FULL_DISK:
                raise
            self._full = True  # a full disk: compute from now on, store nothing more
            warnings.warn(f"frame cache: {self.dir} is on a full disk ({exc.strerror}); frames are "
                          "computed without storing them", stacklevel=4)
            return False

    def missing(self) -> np.ndarray:
        """Indices of the frames not yet cached."""
        return np.flatnonzero(np.asarray(self._filled) == 0)

    @property
    def complete(self) -> bool:
        return bool(np.all(np.asarray(self._filled)))

    def array(self) -> np.ndarray:
        """The whole-sequence memory map (count, *shape), read-only; check :meth:`has`
        (or :attr:`complete`) before trusting a frame."""
        a = np.ndarray(self._data.shape, dtype=self.dtype, buffer=self._data)
        a.setflags(write=False)
        return a

    def _index(self, i: int) -> int:
        i = int(i)
        if not 0 <= i < self.count:
            raise IndexError(f"frame {i} out of range 0..{self.count - 1}")
        return i

    def close(self) -> None:
        """Drop the memory maps (views handed out stay valid until garbage-collected)."""
        for attr in ("_wfd", "_ffd"):
            if getattr(self, attr, None) is not None:
                os.close(getattr(self, attr))
                setattr(self, attr, None)
        self._data = None  # type: ignore[assignment]
        self._filled = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"FrameCache({str(self.dir)!r}, count={self.count}, shape={self.shape})"
