"""Decoded bag frames on disk: the adapter between the bag source and the frame cache.

TEMPORARY: a minimal memory-mapped store under ``$VIO_GYM_CACHE/frames`` until
``vio_gym.data.frame_cache`` lands; then these two functions delegate to it.

A store is written once (temp folder, then an atomic rename, so concurrent writers
race harmlessly and readers never see a half-written store) and read by any number of
processes as a read-only ``(N, 2, H, W)`` uint8 memory map plus a small index.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np


def cache_root() -> Path:
    return Path(os.environ.get("VIO_GYM_CACHE") or Path.home() / ".cache" / "vio_gym")


def _final(key: str) -> Path:
    return cache_root() / "frames" / f"bag-{key}"


def open_frames(key: str) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """``(frames read-only memmap, index arrays)`` of a committed store, or None."""
    d = _final(key)
    meta = d / "meta.json"
    if not meta.is_file():
        return None
    try:
        m = json.loads(meta.read_text())
        shape = tuple(m["shape"])
        frames = np.memmap(d / "frames.u8", dtype=np.uint8, mode="r", shape=shape) if shape[0] else np.zeros(shape, np.uint8)
        with np.load(d / "index.npz") as z:
            index = {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError):
        return None  # damaged store: decode again
    return frames, index


class FrameWriter:
    """Appends frames to a new store in order; :meth:`commit` publishes it.

    Frames are written with plain sequential ``write`` calls (no memory map while
    writing): a fresh mapped page costs a fault, a write goes straight to the page cache.
    """

    def __init__(self, key: str, n_max: int, shape: tuple[int, int, int]) -> None:
        self.key = key
        self.shape = shape
        parent = cache_root() / "frames"
        parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".bag-{key}.", dir=parent))
        self.fh = open(self.tmp / "frames.u8", "wb", buffering=0)
        self.n = 0
        # writes release the GIL: a writer thread overlaps them with the caller's decoding
        self._queue: queue.Queue = queue.Queue(maxsize=32)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._drain, name="vio_gym-frame-writer", daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    for img in item:
                        self.fh.write(img)
                except BaseException as exc:  # reported to the caller by put/commit
                    self._error = exc

    def put(self, i: int, cam0: np.ndarray, cam1: np.ndarray) -> None:
        if i != self.n:
            raise ValueError(f"frames must be appended in order (expected {self.n}, got {i})")
        if self._error is not None:
            raise self._error
        for img in (cam0, cam1):
            if img.shape != self.shape[1:] or img.dtype != np.uint8:
                raise ValueError(f"frame {i} has shape {img.shape} {img.dtype}, store holds {self.shape[1:]} uint8")
        self._queue.put(tuple(im if im.flags.c_contiguous else np.ascontiguousarray(im) for im in (cam0, cam1)))
        self.n += 1

    def _stop(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        if not self.fh.closed:
            self.fh.close()

    def commit(self, n: int, index: dict[str, np.ndarray]) -> np.ndarray:
        if n != self.n:
            raise ValueError(f"committing {n} frames but {self.n} were written")
        self._stop()
        if self._error is not None:
            raise self._error
        np.savez(self.tmp / "index.npz", **index)
        (self.tmp / "meta.json").write_text(json.dumps({"shape": [n, *self.shape]}))
        final = _final(self.key)
        try:
            os.rename(self.tmp, final)
        except OSError:  # another process committed the same key first
            shutil.rmtree(self.tmp, ignore_errors=True)
        got = open_frames(self.key)
        assert got is not None
        return got[0]

    def abort(self) -> None:
        self._stop()
        shutil.rmtree(self.tmp, ignore_errors=True)


def create_frames(key: str, n_max: int, shape: tuple[int, int, int]) -> Any:
    return FrameWriter(key, n_max, shape)
