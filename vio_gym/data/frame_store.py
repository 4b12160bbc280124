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
import shutil
import tempfile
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
    """Fills a new store frame by frame; :meth:`commit` publishes it."""

    def __init__(self, key: str, n_max: int, shape: tuple[int, int, int]) -> None:
        self.key = key
        self.shape = shape
        parent = cache_root() / "frames"
        parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".bag-{key}.", dir=parent))
        self.n_max = n_max
        self.mm = np.memmap(self.tmp / "frames.u8", dtype=np.uint8, mode="w+", shape=(n_max, *shape))

    def put(self, i: int, cam0: np.ndarray, cam1: np.ndarray) -> None:
        self.mm[i, 0] = cam0
        self.mm[i, 1] = cam1

    def commit(self, n: int, index: dict[str, np.ndarray]) -> np.ndarray:
        self.mm.flush()
        del self.mm
        item = int(np.prod(self.shape))
        os.truncate(self.tmp / "frames.u8", n * item)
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
        self.mm = None
        shutil.rmtree(self.tmp, ignore_errors=True)


def create_frames(key: str, n_max: int, shape: tuple[int, int, int]) -> Any:
    return FrameWriter(key, n_max, shape)
