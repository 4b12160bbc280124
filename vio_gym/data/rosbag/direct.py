"""Zero-copy frames for uncompressed ROS 1 bags: the bag file itself is the frame store.

In a ROS 1 bag whose chunks are not compressed, the pixels of a mono8
``sensor_msgs/Image`` lie in the file as they are; copying them into the frame cache
would only double the disk use and the first pass. :class:`DirectFrames` finds, while
the single scan streams the messages through rosbags, where each image's pixels start in
its file (from rosbags' chunk index: chunk data position + record offset + record header
+ the field's offset in the message), and serves frames as read-only views of a memory
map of the bag.

This reads rosbags' ``Reader`` index (``indexes``, ``chunks``), stable in rosbags
0.10-0.11; anything unexpected (a compressed chunk, another encoding, an offset that does
not check out) raises :class:`NotDirect` and the source falls back to the frame cache.
"""

from __future__ import annotations

import mmap
import struct
from bisect import bisect_left
from pathlib import Path
from typing import Any

import numpy as np

_U32 = struct.Struct("<I")
_OP_MSGDATA = 2
_OP_CONNECTION = 7


class NotDirect(Exception):
    """This bag (or this message) cannot be served zero-copy."""


def direct_possible(anyreader: Any, conns: list) -> bool:
    """True for ROS 1 bags whose image connections are raw Images in uncompressed chunks."""
    try:
        from rosbags.rosbag1 import reader as r1
    except ImportError:  # pragma: no cover
        return False
    if getattr(anyreader, "is2", True):
        return False
    none = r1.decompressors.get("none")
    for c in conns:
        if c.msgtype != "sensor_msgs/msg/Image":
            return False
        owner = c.owner
        chunks = getattr(owner, "chunks", None)
        if not isinstance(chunks, dict) or not hasattr(owner, "indexes"):
            return False
        if any(ch.decompressor is not none for ch in chunks.values()):
            return False
    return True


def _op(header: bytes) -> int:
    i = 0
    while i + 4 <= len(header):
        (n,) = _U32.unpack_from(header, i)
        field = header[i + 4: i + 4 + n]
        if field.startswith(b"op="):
            return field[3]
        i += 4 + n
    return -1


class DirectFrames:
    """Locates image pixels in the bag files during the scan; serves (H, W) views later."""

    def __init__(self, paths: list[Path], start_ns: int | None) -> None:
        self.paths = [str(p) for p in paths]
        self.start_ns = start_ns
        self._counter: dict[tuple[int, int], int] = {}
        self._first: dict[tuple[int, int], int] = {}
        self._maps: list[mmap.mmap | None] = [None] * len(paths)
        self._files: list[Any] = [None] * len(paths)

    def _map(self, k: int) -> mmap.mmap:
        if self._maps[k] is None:
            self._files[k] = open(self.paths[k], "rb")
            self._maps[k] = mmap.mmap(self._files[k].fileno(), 0, access=mmap.ACCESS_READ)
        return self._maps[k]

    def locate(self, conn: Any, raw: bytes, msg: Any) -> tuple[int, int, int, int, int]:
        """``(file, pixel offset, height, width, step)`` of an Image message just yielded."""
        if str(msg.encoding).lower() not in ("mono8", "8uc1"):
            raise NotDirect(f"encoding {msg.encoding}")
        owner = conn.owner
        k = self.paths.index(str(owner.path))
        key = (k, conn.id)
        entries = owner.indexes[conn.id]
        if key not in self._first:
            self._first[key] = 0 if self.start_ns is None else bisect_left(entries, (self.start_ns,))
        n = self._counter.get(key, 0)
        self._counter[key] = n + 1
        entry = entries[self._first[key] + n]
        mm = self._map(k)
        pos = owner.chunks[entry.chunk_pos].datapos + entry.offset
        while True:
            (hl,) = _U32.unpack_from(mm, pos)
            op = _op(mm[pos + 4: pos + 4 + hl])
            (dl,) = _U32.unpack_from(mm, pos + 4 + hl)
            if op != _OP_CONNECTION:
                break
            pos += 8 + hl + dl
        if op != _OP_MSGDATA or dl != len(raw):
            raise NotDirect("record does not match the message")
        data_start = pos + 8 + hl
        base = np.frombuffer(raw, np.uint8)
        off = msg.data.__array_interface__["data"][0] - base.__array_interface__["data"][0]
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        if not 0 <= off <= len(raw) - h * step or step < w:
            raise NotDirect("image data is not a view of the message")
        pix = data_start + off
        if mm[pix: pix + 64] != bytes(msg.data[:64]):
            raise NotDirect("pixel bytes differ from the message")
        return k, pix, h, w, step

    def view(self, k: int, offset: int, h: int, w: int, step: int) -> np.ndarray:
        a = np.ndarray((h, w), dtype=np.uint8, buffer=self._map(k), offset=offset, strides=(step, 1))
        return a  # read-only: the map is ACCESS_READ

    def close(self) -> None:
        for k, m in enumerate(self._maps):
            if m is not None:
                try:
                    m.close()
                except BufferError:  # views still alive: the map is freed with them
                    pass
                self._files[k].close()
        self._maps = [None] * len(self._maps)
