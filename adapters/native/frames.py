"""A stereo pair handed to the worker through shared memory: one copy per frame, no pickling.

Pickling a 752x480 pair into the request, writing it through the socket, reading and
unpickling it in the worker copies it four times (measured: 1-2 ms of CPU per frame on a
loaded 2-core machine, ~15 % of OpenVINS's own step; ``bench/bench_adapter_overhead.py``).
Instead the adapter writes both images into one file in ``/dev/shm`` that both processes
map; the request carries their shapes only, and the bridge's own copy (``to_mat``) reads
them from there. The file is unlinked as soon as the worker has mapped it, so nothing is
left behind however either process ends. Where there is no ``/dev/shm`` the images go in
the request as before.
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path

import numpy as np

SHM_DIR = Path("/dev/shm")


class SharedFrames:
    """The adapter's side: a mapped file with room for two uint8 images of these shapes."""

    def __init__(self, shape_left: tuple[int, ...], shape_right: tuple[int, ...]) -> None:
        self.size = int(np.prod(shape_left)) + int(np.prod(shape_right))
        self.path = SHM_DIR / f"vio_gym_frames_{os.getpid()}_{id(self):x}"
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.ftruncate(fd, self.size)
            self.map = mmap.mmap(fd, self.size)
            self._buf = np.frombuffer(self.map, dtype=np.uint8)
        except OSError:
            self.unlink()
            raise
        finally:
            os.close(fd)

    def write(self, left: np.ndarray, right: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
        """Copy the pair in; their shapes, or None if they do not fit (send them in the request)."""
        n = left.size
        if left.dtype != np.uint8 or right.dtype != np.uint8 or n + right.size > self.size:
            return None
        buf = self._buf
        buf[:n] = left.reshape(-1)
        buf[n:n + right.size] = right.reshape(-1)
        return tuple(left.shape), tuple(right.shape)

    def unlink(self) -> None:
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass


def available() -> bool:
    """Whether pairs can go through ``/dev/shm`` here."""
    return SHM_DIR.is_dir() and os.access(SHM_DIR, os.W_OK)


def attach(path: str) -> mmap.mmap:
    """The worker's side: map the adapter's file (a path in ``/dev/shm`` it created)."""
    p = Path(path)
    if p.parent != SHM_DIR or not p.name.startswith("vio_gym_frames_"):
        raise ValueError(f"not a vio_gym frame buffer: {path}")
    fd = os.open(p, os.O_RDWR)
    try:
        return mmap.mmap(fd, os.fstat(fd).st_size)
    finally:
        os.close(fd)


def views(mapped: mmap.mmap, shape_left: tuple[int, ...], shape_right: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The pair as arrays over the mapped file (no copy: the bridge copies them itself)."""
    n, m = int(np.prod(shape_left)), int(np.prod(shape_right))
    buf = np.frombuffer(mapped, dtype=np.uint8, count=n + m)
    return buf[:n].reshape(shape_left), buf[n:].reshape(shape_right)
