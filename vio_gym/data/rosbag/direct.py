"""Zero-copy frames for uncompressed bags: the bag file itself is the frame store.

In a ROS 1 bag or a ROS 2 MCAP file whose chunks are not compressed, the pixels of a
mono8 ``sensor_msgs/Image`` lie in the file as they are; copying them into the frame
cache would only double the disk use and the first pass. :class:`DirectFrames` finds,
while the single scan streams the messages through rosbags, where each image's pixels
start in its file, and serves frames as read-only views of a memory map of the bag:

- ROS 1: from rosbags' chunk index (chunk data position + record offset + record header);
- MCAP: from the message records of the uncompressed chunks (parsed once, headers only);

plus the field's offset inside the serialised message. This reads rosbags' reader
internals (ROS 1 ``indexes``/``chunks``, MCAP ``chunks``/``channels``), stable in rosbags
0.10-0.11; anything unexpected (compression, another encoding, an offset whose bytes do
not match the message) raises :class:`NotDirect` and the source falls back to the frame
cache.
"""

from __future__ import annotations

import mmap
import struct
from bisect import bisect_left
from typing import Any

import numpy as np

_U32 = struct.Struct("<I")
_OP_MSGDATA = 2
_OP_CONNECTION = 7


class NotDirect(Exception):
    """This bag (or this message) cannot be served zero-copy."""


def _mcap_storages(anyreader: Any) -> list | None:
    """The MCAP storages of a ROS 2 AnyReader, if every one can be served zero-copy."""
    out = []
    for r in getattr(anyreader, "readers", []):
        try:
            if r.compression_mode not in (None, "", "none"):
                return None
        except Exception:  # not a rosbags 0.11 Reader: no zero-copy
            return None
        plugin = getattr(r, "storage", None)
        storages = getattr(plugin, "storages", None)
        if storages is None:
            storages = [plugin]  # a bare .mcap file
        for st in storages:
            chunks = getattr(st, "chunks", None)
            if not chunks or not hasattr(st, "channels") or not hasattr(st, "path"):
                return None  # sqlite3, or an unindexed MCAP
            if any(ch.compression != "" for ch in chunks):
                return None
            out.append(st)
    return out or None


def direct_possible(anyreader: Any, conns: list) -> bool:
    """True when the image connections are raw Images in uncompressed ROS 1 / MCAP chunks."""
    if any(c.msgtype != "sensor_msgs/msg/Image" for c in conns):
        return False
    if getattr(anyreader, "is2", True):
        return _mcap_storages(anyreader) is not None
    try:
        from rosbags.rosbag1 import reader as r1
    except ImportError:  # pragma: no cover
        return False
    none = r1.decompressors.get("none")
    for c in conns:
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

    def __init__(self, anyreader: Any, start_ns: int | None, topics: list[str]) -> None:
        self.is2 = bool(getattr(anyreader, "is2", False))
        self.start_ns = start_ns
        if self.is2:
            storages = _mcap_storages(anyreader) or []
            self.paths = [str(st.path) for st in storages]
        else:
            self.paths = [str(r.path) for r in anyreader.readers]
        self._maps: list[mmap.mmap | None] = [None] * len(self.paths)
        self._files: list[Any] = [None] * len(self.paths)
        self._mcap: dict[tuple[str, int], tuple[int, int, int]] = {}
        if self.is2:
            for k, st in enumerate(storages):
                self._index_mcap(k, st, set(topics))

    def _index_mcap(self, k: int, storage: Any, topics: set[str]) -> None:
        """``(topic, log_time) -> (file, data offset, data length)`` of the wanted channels."""
        wanted = {cid for cid, ch in storage.channels.items() if ch.topic in topics}
        mm = self._map(k)
        q = struct.Struct("<Q")
        hiq = struct.Struct("<HIQ")
        for chunk in storage.chunks:
            if not any(chunk.channel_count.get(cid, 0) for cid in wanted):
                continue
            pos = chunk.chunk_start_offset + 9 + 40  # the records of an uncompressed chunk
            end = pos + chunk.uncompressed_size
            while pos < end:
                op = mm[pos]
                (n,) = q.unpack_from(mm, pos + 1)
                if op == 0x05:
                    cid, _seq, log_time = hiq.unpack_from(mm, pos + 9)
                    if cid in wanted:
                        key = (storage.channels[cid].topic, log_time)
                        if key in self._mcap:
                            raise NotDirect("two messages share a topic and a log time")
                        self._mcap[key] = (k, pos + 9 + 22, n - 22)
                pos += 9 + n

    def _map(self, k: int) -> mmap.mmap:
        if self._maps[k] is None:
            self._files[k] = open(self.paths[k], "rb")
            self._maps[k] = mmap.mmap(self._files[k].fileno(), 0, access=mmap.ACCESS_READ)
        return self._maps[k]

    def locate(self, conn: Any, raw: bytes, msg: Any, rec: int) -> tuple[int, int, int, int, int]:
        """``(file, pixel offset, height, width, step)`` of an Image message just yielded."""
        if str(msg.encoding).lower() not in ("mono8", "8uc1"):
            raise NotDirect(f"encoding {msg.encoding}")
        if self.is2:
            try:
                k, data_start, dl = self._mcap[(conn.topic, rec)]
            except KeyError:
                raise NotDirect("message not found in the MCAP chunks") from None
            if dl != len(raw):
                raise NotDirect("record does not match the message")
            return self._finish(k, data_start, raw, msg)
        owner = conn.owner
        k = self.paths.index(str(owner.path))
        entries = owner.indexes[conn.id]
        i = bisect_left(entries, (rec,))
        # entries of one connection sharing a record time: the one whose bytes match
        while i < len(entries) and entries[i].time == rec:
            try:
                return self._finish(k, self._ros1_data_start(k, owner, entries[i], len(raw)), raw, msg)
            except NotDirect:
                i += 1
        raise NotDirect("message not found in the ROS 1 index")

    def _ros1_data_start(self, k: int, owner: Any, entry: Any, size: int) -> int:
        mm = self._map(k)
        pos = owner.chunks[entry.chunk_pos].datapos + entry.offset
        while True:
            (hl,) = _U32.unpack_from(mm, pos)
            op = _op(mm[pos + 4: pos + 4 + hl])
            (dl,) = _U32.unpack_from(mm, pos + 4 + hl)
            if op != _OP_CONNECTION:
                break
            pos += 8 + hl + dl
        if op != _OP_MSGDATA or dl != size:
            raise NotDirect("record does not match the message")
        return pos + 8 + hl

    def _finish(self, k: int, data_start: int, raw: bytes, msg: Any) -> tuple[int, int, int, int, int]:
        mm = self._map(k)
        # ``data`` is the last field of an Image in both ROS 1 and CDR serialisations, so it
        # is the tail of the record; the byte comparison below guards the assumption
        off = len(raw) - int(msg.data.size)
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        if off < 0 or msg.data.size < h * step or step < w:
            raise NotDirect("image data does not fit the message")
        pix = data_start + off
        n = min(64, h * step)
        if mm[pix: pix + n] != bytes(msg.data[:n]) or mm[pix + h * step - n: pix + h * step] != bytes(msg.data[h * step - n: h * step]):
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
