"""On-disk, memory-mapped cache of fixed-shape frames, keyed by a content/parameter hash.

Decoding or rendering a frame is paid once: the first use writes it into a cache entry,
every later use (in this process or any other) reads it back through a memory map.

Layout, under the cache root (env var ``VIO_GYM_CACHE``, default ``~/.cache/vio_gym``)::

    <root>/<namespace>/<key>/meta.json   shape, dtype, count and the caller's metadata
    <root>/<namespace>/<key>/data.bin    count * prod(shape) items, frame i at offset i
    <root>/<namespace>/<key>/filled.bin  one byte per frame: 1 once frame i is complete

Concurrency and atomicity: the entry's files are created complete (a sparse file of the
full size) under temporary names and renamed into place, so a reader never sees a short
file; racing creators agree on the first one renamed. A writer stores frame ``i`` into
``data.bin`` first and only then sets ``filled[i]``, so a reader that sees the flag sees
the whole frame. Two processes filling the same frame write the same bytes (frames are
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

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.atomic import atomic_write
from vio_gym.errors import StoreError

ENV_VAR = "VIO_GYM_CACHE"


def cache_root() -> Path:
    """The cache root: ``$VIO_GYM_CACHE`` or ``~/.cache/vio_gym``."""
    env = os.environ.get(ENV_VAR)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "vio_gym"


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
    dtype or count raises :class:`StoreError`.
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
        self.dir = Path(root if root is not None else cache_root()) / namespace / key
        self._frame_bytes = int(np.prod(self.shape)) * self.dtype.itemsize
        self._create(meta or {})
        self._data = np.memmap(self.dir / "data.bin", dtype=self.dtype, mode="r+",
                               shape=(self.count,) + self.shape)
        self._filled = np.memmap(self.dir / "filled.bin", dtype=np.uint8, mode="r+",
                                 shape=(self.count,))

    # -- creation --------------------------------------------------------------------
    def _meta(self, extra: dict[str, Any]) -> dict[str, Any]:
        return {"shape": list(self.shape), "dtype": self.dtype.str, "count": self.count,
                "meta": extra}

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
                os.ftruncate(fd, size)  # sparse: costs no disk until written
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
        want = self._meta({})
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
        self._data[i] = frame
        self._filled[i] = 1

    def put_parts(self, i: int, *parts: np.ndarray) -> None:
        """Store frame ``i`` from its parts along the first axis (e.g. the two images of a
        stereo pair), without stacking them into a temporary first."""
        i = self._index(i)
        if len(parts) != self.shape[0]:
            raise StoreError(f"{len(parts)} parts for a frame of {self.shape[0]}", field="shape")
        part_bytes = self._frame_bytes // self.shape[0]
        if getattr(self, "_wfd", None) is None:
            # pwrite goes straight to the page cache the maps share; storing through a
            # fresh memory map would page-fault on every 4 KiB of a sparse file instead
            self._wfd = os.open(self.dir / "data.bin", os.O_WRONLY)
        for k, part in enumerate(parts):
            if np.shape(part) != self.shape[1:]:
                raise StoreError(f"part shape {np.shape(part)} != {self.shape[1:]}", field="shape")
            buf = np.ascontiguousarray(part, dtype=self.dtype)
            os.pwrite(self._wfd, buf, i * self._frame_bytes + k * part_bytes)
        self._filled[i] = 1

    def save_arrays(self, name: str, **arrays: np.ndarray) -> None:
        """Store small side arrays (an index, timestamps) with the entry, atomically."""
        import io

        buf = io.BytesIO()
        np.savez(buf, **arrays)
        atomic_write(self.dir / f"{name}.npz", buf.getvalue())

    def load_arrays(self, name: str) -> dict[str, np.ndarray] | None:
        """The side arrays saved under ``name``, or None if there are none (or unreadable)."""
        p = self.dir / f"{name}.npz"
        try:
            with np.load(p) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            return None

    def get_or_compute(self, i: int, compute: Callable[[int], np.ndarray]) -> np.ndarray:
        """Frame ``i`` from the cache, computing and storing it first if missing."""
        if not self.has(i):
            self.put(i, compute(i))
        return self.get(i)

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
        if getattr(self, "_wfd", None) is not None:
            os.close(self._wfd)
            self._wfd = None
        self._data = None  # type: ignore[assignment]
        self._filled = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"FrameCache({str(self.dir)!r}, count={self.count}, shape={self.shape})"
