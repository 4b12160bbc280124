"""The ROS bag sequence source (``bag:PATH``).

One pass over the bag (in record order, through rosbags' AnyReader) reads the IMU, the
ground-truth topic if any, and the camera headers; stereo pairs are matched by
``header.stamp`` within a tolerance as the messages stream by. With the frame cache on
(the default) the same pass decodes every paired frame straight into the cache, so a
bag is decoded once for all runs and processes; without it, ``images(i)`` reads the
two messages of frame ``i`` from the bag on demand.

Times are ``header.stamp`` seconds (camera clock), ``ns / 1e9`` of the stamps' exact
nanoseconds, which the sequence also keeps (``frame_stamps_ns``). Everything a user can
get wrong (a missing topic, an unsupported encoding, time going backwards, NaN in the
IMU, an image size that is not the calibration's — checked for every frame served, from
a cold or a warm cache) raises :class:`BagError` naming the bag and topic.

A calibration with more than two cameras (the Alphasense Core has up to eight) gives the
stereo pair by label or topic (``stereo=[LEFT, RIGHT]``), by default the topic map's
cam0/cam1 (the front pair); topics are matched with or without their leading ``/``.
"""

from __future__ import annotations

import hashlib
import json
from collections import deque
from collections.abc import Iterable, Iterator, Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.data.calibration_files import CalibrationSpec, load_calibration
from vio_gym.data.rosbag.messages import (
    COMPRESSED,
    IMAGE_TYPES,
    IMU,
    MONO16_PROBE_FRAMES,
    POSE_TYPES,
    check_shift,
    decode_image,
    image_peak,
    imu_row,
    mono16_depth,
    mono16_note,
    pose_of,
    stamp_ns,
    to_ns,
)
from vio_gym.data.rosbag.reader import (
    PathSpec,
    content_digest,
    describe_paths,
    open_reader,
    resolve_paths,
)
from vio_gym.data.rosbag.topics import PRESETS, TopicMap, missing_topic_error
from vio_gym.data.sequence import Sequence
from vio_gym.errors import BagError, SequenceError, VioGymError, warn_data
from vio_gym.trajectory import Trajectory

#: Suffix of the sidecar file an exporter writes beside a bag (calibration, topics, truth).
SIDECAR_SUFFIX = ".vio_gym.yaml"
_SCAN_VERSION = 2  # 2: exact nanosecond stamps in the index


def sidecar_path(paths: list[Path]) -> Path:
    first = paths[0]
    return first.with_name(first.name + SIDECAR_SUFFIX)


def read_sidecar(paths: list[Path]) -> dict[str, Any]:
    """The exporter's sidecar beside the bag (``{}`` if there is none)."""
    from vio_gym.yaml_input import load_yaml

    p = sidecar_path(paths)
    if not p.is_file():
        return {}
    d = load_yaml(p.read_text(encoding="utf-8"), error=SequenceError, file=p) or {}
    if not isinstance(d, dict):
        raise SequenceError("top level must be a mapping", file=p)
    base = p.parent
    for key in ("calibration", "ground_truth"):
        if isinstance(d.get(key), str) and not Path(d[key]).is_absolute():
            d[key] = str(base / d[key])
    return d


class _Pairer:
    """Online stereo pairing by header stamp: emits ``(t0, a, t1, b)`` in stream order."""

    def __init__(self, tolerance: float, horizon: float = 1.0) -> None:
        self.tol = tolerance
        self.horizon = horizon
        self.pending: tuple[deque, deque] = (deque(), deque())
        self.unmatched = [0, 0]

    def push(self, side: int, t: float, item: Any) -> tuple[float, Any, float, Any] | None:
        other = self.pending[1 - side]
        while other and other[0][0] < t - self.tol:  # too old to match anything from now on
            other.popleft()
            self.unmatched[1 - side] += 1
        if other and abs(other[0][0] - t) <= self.tol:
            t_o, item_o = other.popleft()
            return (t, item, t_o, item_o) if side == 0 else (t_o, item_o, t, item)
        mine = self.pending[side]
        while mine and mine[0][0] < t - self.horizon:
            mine.popleft()
            self.unmatched[side] += 1
        mine.append((t, item))
        return None


class BagSequence(Sequence):
    """A stereo-inertial sequence read from a ROS 1 or ROS 2 bag.

    Args:
        path: bag file, list of split files, folder of ``.bag`` files, glob, ROS 2 folder
            or ``.mcap`` file.
        topics: a :class:`TopicMap`, a mapping ``{cam0, cam1, imu, ground_truth}`` or a
            preset name (``cerberus``, ``euroc``). Default: the sidecar's, else ``cerberus``.
            A camera topic that is missing but has a ``/compressed`` sibling uses it.
        calibration: Calibration, mapping or calibration file (Kalibr camchain, Sevensense,
            vio_gym YAML). Required unless the bag has a sidecar.
        imu_calibration: separate IMU file (Kalibr ``imu.yaml`` / Sevensense ``sigmas``).
        ground_truth: a TUM or CSV file; otherwise ``topics.ground_truth`` is read.
        gt_frames: ``(parent, child)`` frame ids picking the transform of a TF topic.
        T_B_G: pose of the ground-truth frame in the IMU frame; overrides the calibration's.
        start, end: time window (header-clock seconds) of the frames kept;
        duration: alternative to ``end``, seconds after the first kept frame.
        stereo_tolerance: largest |stamp0 - stamp1| of a stereo pair (s).
        imu_margin: IMU kept this long before the first and after the last frame (s).
        cache: decode frames once into the frame cache (default) or read on demand.
        mono16_shift: 16-bit images are mapped to 8 bit by this right shift; by default
            the bit depth is detected from the largest value of the first frames (12-bit
            data in ``mono16``: shift 4) and one warning says what was assumed.
        id: the sequence id (default ``bag/<file stem>``).
        stereo: the two cameras of the pair, each a calibration label (``cam2``,
            ``/alphasense_driver_ros/cam2``) or a topic; default: the topic map's cam0/cam1
            (the front pair). Needed only when the calibration has more than two cameras.
            The sequence's calibration holds the pair (left first).
    """

    def __init__(
        self,
        path: PathSpec,
        *,
        topics: TopicMap | Mapping[str, Any] | str | None = None,
        calibration: CalibrationSpec | None = None,
        imu_calibration: str | PathLike[str] | None = None,
        ground_truth: str | PathLike[str] | Trajectory | None = None,
        gt_frames: tuple[str, str] | None = None,
        T_B_G: np.ndarray | None = None,
        start: float | None = None,
        end: float | None = None,
        duration: float | None = None,
        stereo_tolerance: float = 0.003,
        imu_margin: float = 1.0,
        cache: bool = True,
        mono16_shift: int | None = None,
        id: str | None = None,
        stereo: Iterable[str] | None = None,
    ) -> None:
        self._paths = resolve_paths(path)
        self._where = describe_paths(self._paths)
        side = read_sidecar(self._paths)
        topics = topics if topics is not None else side.get("topics", "cerberus")
        self._topics = TopicMap.from_any(topics, file=self._where)
        calibration = calibration if calibration is not None else side.get("calibration")
        if calibration is None:
            raise SequenceError(
                "no calibration: pass calibration= (Kalibr camchain, Sevensense or vio_gym YAML) "
                f"or write {sidecar_path(self._paths).name} beside the bag",
                file=self._where, field="calibration",
            )
        cal = load_calibration(calibration, imu=imu_calibration)
        if T_B_G is None and side.get("T_B_G") is not None and not isinstance(calibration, Calibration):
            T_B_G = side["T_B_G"]
        if T_B_G is not None:
            cal = cal.replace(T_B_G=np.asarray(T_B_G, dtype=np.float64))
        self._full_calibration = cal
        self._calibration = cal
        self._calib_source = None if isinstance(calibration, (Calibration, Mapping)) else str(calibration)
        if stereo is None:
            stereo = side.get("stereo")
        if stereo is not None:
            stereo = tuple(str(x) for x in ([stereo] if isinstance(stereo, str) else stereo))
            if len(stereo) != (1 if self._topics.cam1 is None else 2):
                raise SequenceError(f"stereo must name {1 if self._topics.cam1 is None else 2} cameras, "
                                    f"got {list(stereo)}", file=self._where, field="stereo")
        self._stereo = stereo
        if ground_truth is None and side.get("ground_truth") is not None and self._topics.ground_truth is None:
            ground_truth = side["ground_truth"]
        self._gt_file = ground_truth
        self._gt_frames = tuple(gt_frames) if gt_frames is not None else None
        if end is not None and duration is not None:
            raise SequenceError("give end= or duration=, not both", file=self._where, field="duration")
        self._window = (start, end, duration)
        self._tol = float(stereo_tolerance)
        self._imu_margin = float(imu_margin)
        self._shift = check_shift(mono16_shift, file=self._where)
        self._id = id or side.get("id") or f"bag/{self._paths[0].stem}"
        self._use_cache = bool(cache)
        self._reader = None
        self._cache = None
        self._frames = None  # (N, 2, H, W) read-only memory map of the frame cache
        self._direct = None  # zero-copy frames of an uncompressed ROS 1 bag or MCAP file
        try:
            self._open()
        except BaseException:
            self.close()  # release the bag's file handles before reporting
            raise

    # -- Sequence API ----------------------------------------------------------------
    @property
    def id(self) -> str:
        return self._id

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def frame_times(self) -> np.ndarray:
        return self._frame_times

    @property
    def imu(self) -> np.ndarray:
        return self._imu

    @property
    def ground_truth(self) -> Trajectory:
        return self._gt

    @property
    def topics(self) -> TopicMap:
        """The topics actually read (after the ``/compressed`` fallback)."""
        return self._resolved

    @property
    def paths(self) -> list[Path]:
        return list(self._paths)

    @property
    def frame_stamps_ns(self) -> np.ndarray:
        return self._frame_ns

    @property
    def imu_stamps_ns(self) -> np.ndarray:
        return self._imu_ns

    def fingerprint(self) -> str:
        h = hashlib.sha1(self._scan_key.encode())
        h.update(json.dumps(self._calibration.to_dict(), sort_keys=True).encode())
        h.update(self._gt.t.tobytes())
        h.update(self._gt.T.tobytes())
        return h.hexdigest()[:16]

    def images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"frame {index} out of range (sequence has {n})")
        index %= n
        if self._direct is not None:
            a, b = self._locs[index]
            return self._direct.view(*a), self._direct.view(*b)  # read-only views of the bag's map
        if self._frames is not None:
            pair = self._frames[index]
            return pair[0], pair[1]  # read-only views of the shared memory map
        if self._reader is None:
            raise SequenceError("sequence is closed", file=self._where)
        return self._read_pair(index)

    def iter_images(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        """``(index, cam0, cam1)`` for every frame in order (one sequential bag pass when uncached)."""
        if self._frames is not None or self._direct is not None:
            for i in range(len(self)):
                yield (i, *self.images(i))
            return
        want = {}
        for i, (r0, s0, r1, s1) in enumerate(self._refs):
            want[(0, r0, s0)] = i
            if self._resolved.cam1:
                want[(1, r1, s1)] = i
        got: dict[int, list] = {}
        conns = [c for c in self._conns[0] + self._conns[1]]
        side_of = {(id(c.owner), c.id): 0 for c in self._conns[0]} | {(id(c.owner), c.id): 1 for c in self._conns[1]}
        nxt = 0
        for conn, rec, msg, mt, _raw in self._stream(conns):
            side = side_of[(id(conn.owner), conn.id)]
            key = (side, rec, stamp_ns(msg.header.stamp))
            i = want.get(key)
            if i is None:
                continue
            img = self._decode(msg, mt, side)
            slot = got.setdefault(i, [None, None])
            slot[side] = img
            if not self._resolved.cam1:
                slot[1] = img
            while nxt in got and got[nxt][0] is not None and got[nxt][1] is not None:
                a, b = got.pop(nxt)
                yield nxt, a, b
                nxt += 1

    def close(self) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            except Exception:  # already closed or broken file: nothing to release
                pass
            self._reader = None
        self.close_cache()

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.update({"paths": [str(p) for p in self._paths], "topics": self._resolved.to_dict(),
                  "cameras": [c.name for c in self._calibration.cameras]})
        return d

    # -- opening -----------------------------------------------------------------------
    def _open(self) -> None:
        self._reader = open_reader(self._paths)
        self._resolve_topics()
        if self._shift is None:
            self._shift = self._detect_shift()
        self._warn_assumed_T_B_G()
        key_src = {
            "v": _SCAN_VERSION, "bag": content_digest(self._paths), "topics": self._resolved.to_dict(),
            "window": self._window, "tol": self._tol, "imu_margin": self._imu_margin,
            "shift": self._shift, "gt_frames": self._gt_frames,
            # what the scan accepted depends on the calibration's image sizes
            "resolution": [list(c.resolution) for c in self._calibration.cameras],
        }
        self._scan_key = json.dumps(key_src, sort_keys=True, default=str)
        if not self._use_cache:
            self._load_index(self._scan(None))
            self._finish_gt()
            return
        try:
            self._open_cached(key_src)
            # frames come from the cache or the bag's memory map: the reader is done
            self._reader.close()
            self._reader = None
        except OSError as exc:  # read-only or full cache folder: fall back to reading the bag
            import warnings

            warnings.warn(f"frame cache unavailable ({exc}); frames are read from the bag on demand",
                          stacklevel=3)
            self.close_cache()
            self._reader = self._reader or open_reader(self._paths)
            self._load_index(self._scan(None))
            self._finish_gt()

    def close_cache(self) -> None:
        """Release the frame cache or the bag's memory map (frames handed out stay valid)."""
        for attr in ("_cache", "_direct"):
            obj = getattr(self, attr)
            if obj is not None:
                obj.close()
                setattr(self, attr, None)
        self._frames = None

    def _open_cached(self, key_src: dict[str, Any]) -> None:
        from vio_gym.data.frame_cache import FrameCache, cache_key
        from vio_gym.data.rosbag.direct import DirectFrames, NotDirect, direct_possible

        if direct_possible(self._reader, self._conns[0] + self._conns[1]):
            # uncompressed ROS 1 / MCAP: the bag is the frame store; the cache keeps the index
            holder = FrameCache("bag-direct", cache_key(key_src), shape=(1,), dtype=np.uint8, count=1,
                                meta={"paths": [str(p) for p in self._paths]})
            direct = DirectFrames(self._reader, self._record_window()[0],
                                  [t for t in (self._resolved.cam0, self._resolved.cam1) if t])
            index = holder.load_arrays("index")
            if index is None or "locs" not in index:
                try:
                    index = self._scan(None, direct=direct)
                    holder.save_arrays("index", **index)
                except NotDirect:
                    direct.close()
                    direct = None
            if direct is not None:
                self._load_index(index)
                self._direct = direct
                self._locs = [tuple(tuple(int(v) for v in side) for side in f) for f in index["locs"]]
                self._finish_gt()
                return

        cams = self._calibration.cameras
        n_max = min(self._counts[0], self._counts[1] if self._resolved.cam1 else self._counts[0])
        # n_max bounds the pairs (the unused tail of the sparse entry costs no disk)
        cache = FrameCache("bag", cache_key(key_src), shape=(2, cams[0].height, cams[0].width),
                           dtype=np.uint8, count=max(n_max, 1),
                           meta={"paths": [str(p) for p in self._paths], "topics": self._resolved.to_dict()})
        index = cache.load_arrays("index")  # saved after every frame: its presence = complete
        if index is None or not all(cache.has(i) for i in range(len(index["frame_times"]))):
            index = self._scan(cache)
            cache.save_arrays("index", **index)
        self._load_index(index)
        self._cache = cache
        self._frames = cache.array()[: len(self._frame_times)]
        self._finish_gt()

    def _resolve_topics(self) -> None:
        info = self._reader.topics
        types = {t: i.msgtype for t, i in info.items()}
        tm = self._topics
        cam_topics = self._choose_cameras(types)
        resolved: dict[str, str | None] = {}
        for role in ("cam0", "cam1", "imu", "ground_truth"):
            name = cam_topics[role] if role in cam_topics else getattr(tm, role)
            if name is None:
                resolved[role] = None
                continue
            found = _bag_topic(name, types, camera=role.startswith("cam"))
            if found is None:
                raise missing_topic_error(name, role, types, self._where)
            name = found
            allowed = IMAGE_TYPES if role.startswith("cam") else (IMU,) if role == "imu" else POSE_TYPES
            if types[name] not in allowed:
                raise BagError(
                    f"topic has type {types[name]}, expected {' or '.join(allowed)}",
                    file=self._where, field=name,
                )
            resolved[role] = name
        if self._gt_file is not None:
            resolved["ground_truth"] = None
        self._resolved = TopicMap(**resolved)
        conns = self._reader.connections
        self._conns = [
            [c for c in conns if c.topic == self._resolved.cam0],
            [c for c in conns if c.topic == self._resolved.cam1] if self._resolved.cam1 else [],
            [c for c in conns if c.topic == self._resolved.imu],
            [c for c in conns if c.topic == self._resolved.ground_truth] if self._resolved.ground_truth else [],
        ]
        self._counts = [sum(c.msgcount for c in cs) for cs in self._conns]
        if self._counts[0] == 0:
            raise BagError("camera topic has no messages", file=self._where, field=self._resolved.cam0)
        if self._counts[2] == 0:
            raise BagError("IMU topic has no messages", file=self._where, field=self._resolved.imu)
        cams = self._calibration.cameras
        if self._resolved.cam1 and len(cams) < 2:
            raise SequenceError("bag has a second camera but the calibration has one", file=self._where, field="calibration")

    def _detect_shift(self) -> int:
        """The right shift of 16-bit frames, from the largest value of the first
        :data:`MONO16_PROBE_FRAMES` frames of each camera (8-bit data: the first frame
        tells, the shift is unused); one warning states the bit depth assumed."""
        peak, frames = None, 0
        for side, conns in enumerate(self._conns[:2]):
            if not conns:
                continue  # a mono bag: no cam1 (an empty list would stream every topic)
            topic = self._resolved.cam0 if side == 0 else self._resolved.cam1
            for k, (_conn, _rec, msg, mt, _raw) in enumerate(self._stream(conns)):
                p = image_peak(msg, mt, topic=topic, file=self._where)
                if p is None:
                    break
                peak, frames = max(peak or 0, p), frames + 1
                if k + 1 >= MONO16_PROBE_FRAMES:
                    break
        if peak is None:
            return 8  # 8-bit data: as before (the scan key is unchanged)
        warn_data(mono16_note(peak, frames, "mono16_shift="), file=self._where, field=self._resolved.cam0,
                  stacklevel=5)
        return mono16_depth(peak)[1]

    def _warn_assumed_T_B_G(self) -> None:
        """One warning when ground truth will be compared through an assumed identity T_B_G."""
        if self._calibration.T_B_G_assumed and (self._gt_file is not None or self._resolved.ground_truth):
            src = f" ({self._calib_source})" if self._calib_source else ""
            warn_data(f"the calibration{src} gives no ground-truth frame: T_B_G = identity assumed (the "
                      "ground truth taken as the IMU's pose); pass T_B_G= if the truth is another frame",
                      file=self._where, field="T_B_G", stacklevel=5)

    def _choose_cameras(self, types: Mapping[str, str]) -> dict[str, str]:
        """Pick the stereo pair from the calibration; return the pair's topics by role.

        With at most two cameras (and no ``stereo=``) the calibration's cameras are the
        pair in order and the topic map gives the topics. Otherwise each camera of the pair
        is found by label (``stereo=`` or the topic map's cam0/cam1), and its topic is the
        label if the bag has it, else the name asked for, else the bag's only image topic
        ending in the label's last part.
        """
        from vio_gym.data.sevensense import find_camera

        cal = self._full_calibration
        mono = self._topics.cam1 is None
        n = 1 if mono else 2
        roles = ("cam0",) if mono else ("cam0", "cam1")
        if self._stereo is None and len(cal.cameras) <= 2:
            self._calibration = cal.replace(cameras=cal.cameras[:n]) if mono else cal
            return {}
        asked = self._stereo is not None
        names = self._stereo if asked else tuple(getattr(self._topics, r) for r in roles)
        labels = [c.name for c in cal.cameras]
        where = self._calib_source or self._where
        idx = []
        for name in names:
            i = find_camera(cal, name)
            if i is None:
                raise SequenceError(
                    f"no camera {name!r} in the calibration (its cameras: {', '.join(labels)}); "
                    "choose the pair with stereo=[LEFT, RIGHT]", file=where, field="stereo")
            idx.append(i)
        if len(set(idx)) != len(idx):
            raise SequenceError(f"both cameras of the pair are {labels[idx[0]]}", file=where, field="stereo")
        images = [t for t, m in types.items() if m in IMAGE_TYPES]
        out: dict[str, str] = {}
        for role, name, i in zip(roles, names, idx):
            label = labels[i]
            topic = _bag_topic(label, types, camera=True) or _bag_topic(name, types, camera=True)
            if topic is None:
                tail = label.rstrip("/").rsplit("/", 1)[-1]
                ends = [t for t in images if t.rstrip("/").rsplit("/", 1)[-1] == tail]
                topic = ends[0] if len(ends) == 1 else None
            if topic is None:
                if asked:
                    raise missing_topic_error(label, role, types, self._where)
                topic = getattr(self._topics, role)
            out[role] = topic
        self._calibration = cal.replace(cameras=tuple(cal.cameras[i] for i in idx))
        return out

    def _stream(self, conns: list, start_ns: int | None = None, stop_ns: int | None = None) -> Iterator:
        """``(conn, record_ns, msg, msgtype, raw)``; read errors become BagError naming the topic."""
        reader = self._reader
        it = reader.messages(connections=conns, start=start_ns, stop=stop_ns)
        conn = None
        while True:
            try:
                conn, rec, raw = next(it)
            except StopIteration:
                return
            except VioGymError:
                raise
            except Exception as exc:
                last = f" after a message on {conn.topic}" if conn is not None else ""
                raise BagError(f"cannot read bag{last} ({exc}); is the file truncated?", file=self._where) from None
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise BagError(
                    f"cannot deserialise {conn.msgtype} at record time {rec / 1e9:.9f} ({exc})",
                    file=self._where, field=conn.topic,
                ) from None
            yield conn, rec, msg, conn.msgtype, raw

    def _decode(self, msg: Any, msgtype: str, side: int) -> np.ndarray:
        topic = self._resolved.cam0 if side == 0 else self._resolved.cam1
        img = decode_image(msg, msgtype, topic=topic, file=self._where, mono16_shift=self._shift)
        cam = self._calibration.cameras[min(side, len(self._calibration.cameras) - 1)]
        if img.shape != (cam.height, cam.width):
            src = f" in {self._calib_source}" if self._calib_source else ""
            raise BagError(
                f"image is {img.shape[1]}x{img.shape[0]} but calibration {cam.name}{src} says "
                f"{cam.width}x{cam.height}",
                file=self._where, field=topic,
            )
        return img

    def _record_window(self) -> tuple[int | None, int | None]:
        """Record-time bounds (ns) of the messages to read for the header-time window."""
        start, end, _ = self._window
        margin = 10.0 + self._imu_margin  # record time vs header stamp latency
        start_ns = None if start is None else max(0, to_ns(start - margin))
        stop_ns = None if end is None else to_ns(end + margin)
        return start_ns, stop_ns

    def _scan(self, writer: Any, direct: Any = None) -> dict[str, np.ndarray]:
        """The single pass: IMU, truth, frame headers; frames go into the cache ``writer``
        or, zero-copy, are located in the bag file by ``direct``."""
        start, end, duration = self._window
        stereo = self._resolved.cam1 is not None
        role = {}
        for r, cs in enumerate(self._conns):
            for c in cs:
                role[(id(c.owner), c.id)] = r
        start_ns, stop_ns = self._record_window()
        locs: list[tuple] = []
        pairer = _Pairer(self._tol)
        frame_times: list[float] = []
        refs: list[tuple[int, int, int, int]] = []
        imu_rows: list[tuple] = []
        imu_ns: list[int] = []
        frame_ns: list[int] = []
        gt_rows: list[tuple] = []
        last = [-np.inf, -np.inf, -np.inf, -np.inf]
        t_lo = start
        t_hi = end
        checked = [False, False]
        for conn, rec, msg, mt, raw in self._stream(sum(self._conns, []), start_ns, stop_ns):
            r = role[(id(conn.owner), conn.id)]
            if r == 2:
                row = imu_row(msg)
                t = row[0]  # NaN is checked for all rows at once after the pass
                if t <= last[2]:
                    raise BagError(
                        f"timestamps go backwards: IMU stamp {t:.9f} after {last[2]:.9f}",
                        file=self._where, field=conn.topic,
                    )
                last[2] = t
                imu_rows.append(row)
                imu_ns.append(stamp_ns(msg.header.stamp))
                continue
            if r == 3:
                gt_rows.extend(pose_of(msg, mt, frames=self._gt_frames))
                continue
            ns = stamp_ns(msg.header.stamp)
            t = ns / 1e9
            if t <= last[r]:
                raise BagError(
                    f"timestamps go backwards: image stamp {t:.9f} after {last[r]:.9f}",
                    file=self._where, field=conn.topic,
                )
            last[r] = t
            if t_lo is not None and t < t_lo - self._tol:
                continue
            if t_hi is not None and t > t_hi + self._tol:
                continue
            if writer is not None:
                item = (rec, ns, self._decode(msg, mt, r))
            elif direct is not None:
                if not checked[r]:
                    self._decode(msg, mt, r)  # size check once per camera
                    checked[r] = True
                item = (rec, ns, direct.locate(conn, raw, msg, rec))
            else:
                if not checked[r]:
                    self._decode(msg, mt, r)  # size check once per camera
                    checked[r] = True
                item = (rec, ns, None)
            pair = pairer.push(r, t, item) if stereo else (t, item, t, item)
            if pair is None:
                continue
            t0, a, _t1, b = pair
            if t_lo is not None and t0 < t_lo:
                continue
            if t_lo is None and duration is not None:
                t_lo = t0
            if duration is not None and t_hi is None:
                t_hi = t_lo + duration
            if t_hi is not None and t0 > t_hi:
                continue
            if frame_times and t0 <= frame_times[-1]:
                raise BagError(
                    f"timestamps go backwards: stereo pair at {t0:.9f} after {frame_times[-1]:.9f}",
                    file=self._where, field=self._resolved.cam0,
                )
            if writer is not None:
                writer.put_parts(len(frame_times), a[2], b[2])
            elif direct is not None:
                locs.append((a[2], b[2]))
            frame_times.append(t0)
            frame_ns.append(a[1])
            refs.append((a[0], a[1], b[0], b[1]))
        if not frame_times:
            what = f" within tolerance {self._tol * 1e3:.1f} ms" if stereo else ""
            raise BagError(
                f"no stereo pairs{what} in the requested window "
                f"(unmatched cam0={pairer.unmatched[0]}, cam1={pairer.unmatched[1]})",
                file=self._where, field=self._resolved.cam0,
            )
        ft = np.array(frame_times)
        imu = np.array(imu_rows, dtype=np.float64).reshape(-1, 7)
        finite = np.isfinite(imu)
        if not finite.all():
            k = int(np.flatnonzero(~finite.all(axis=1))[0])
            names = ("t", "angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
                     "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z")
            bad = [n for n, ok in zip(names, finite[k]) if not ok]
            raise BagError(
                f"NaN or infinite {', '.join(bad)} in IMU message {k} at t={imu[k, 0]:.9f}",
                file=self._where, field=self._resolved.imu,
            )
        keep = (imu[:, 0] >= ft[0] - self._imu_margin) & (imu[:, 0] <= ft[-1] + self._imu_margin)
        imu = imu[keep]
        if imu.shape[0] == 0:
            raise BagError("no IMU samples overlap the frames", file=self._where, field=self._resolved.imu)
        gt = np.array([(t / 1e9, *p, *q) for t, p, q in gt_rows], dtype=np.float64).reshape(-1, 8)
        out = {
            "frame_times": ft,
            "frame_ns": np.array(frame_ns, dtype=np.int64),
            "refs": np.array(refs, dtype=np.int64).reshape(-1, 4),
            "imu": imu,
            "imu_ns": np.array(imu_ns, dtype=np.int64)[keep],
            "gt": gt,
            "gt_ns": np.array([t for t, _, _ in gt_rows], dtype=np.int64),
        }
        if direct is not None:
            out["locs"] = np.array(locs, dtype=np.int64).reshape(-1, 2, 5)
        return out

    def _load_index(self, index: Mapping[str, np.ndarray]) -> None:
        ft = np.array(index["frame_times"], dtype=np.float64)
        imu = np.array(index["imu"], dtype=np.float64)
        self._frame_ns = np.array(index["frame_ns"], dtype=np.int64)
        self._imu_ns = np.array(index["imu_ns"], dtype=np.int64)
        for a in (ft, imu, self._frame_ns, self._imu_ns):
            a.setflags(write=False)
        self._frame_times, self._imu = ft, imu
        self._refs = [tuple(int(x) for x in r) for r in np.asarray(index["refs"])]
        self._gt_rows = np.asarray(index["gt"], dtype=np.float64)
        self._gt_ns = np.asarray(index["gt_ns"], dtype=np.int64)
        if "locs" in index:
            self._check_located_sizes(np.asarray(index["locs"]))
        self._check_imu_rate()
        from vio_gym.data.euroc import imu_coverage_note

        note = imu_coverage_note(imu[:, 0], ft)
        if note:
            warn_data(note, file=self._where, field=self._resolved.imu, stacklevel=5)

    def _check_located_sizes(self, locs: np.ndarray) -> None:
        """Every frame's header size against the calibration (a warm index included)."""
        for side, topic in enumerate((self._resolved.cam0, self._resolved.cam1)):
            if topic is None or not len(locs):
                continue
            cam = self._calibration.cameras[side]
            bad = np.flatnonzero((locs[:, side, 2] != cam.height) | (locs[:, side, 3] != cam.width))
            if bad.size:
                k = int(bad[0])
                src = f" in {self._calib_source}" if self._calib_source else ""
                raise BagError(
                    f"image of frame {k} (t={self._frame_times[k]:.9f}) is {int(locs[k, side, 3])}x"
                    f"{int(locs[k, side, 2])} but calibration {cam.name}{src} says {cam.width}x{cam.height}",
                    file=self._where, field=topic)

    def _check_imu_rate(self) -> None:
        """One warning when the IMU topic's rate is not the calibration's (noise discretisation)."""
        t = self._imu[:, 0]
        if t.size < 10:
            return
        measured = 1.0 / float(np.median(np.diff(t)))
        said = self._calibration.imu.rate
        if abs(measured - said) > 0.2 * said:
            warn_data(f"the calibration says the IMU runs at {said:g} Hz, its topic at {measured:.1f} Hz "
                      "(median step): estimators discretise the noise with the calibration's rate",
                      file=self._where, field=self._resolved.imu, stacklevel=5)

    def _finish_gt(self) -> None:
        from vio_gym.data.groundtruth import read_ground_truth

        src = self._gt_file
        if isinstance(src, Trajectory):
            gt = src
        elif src is not None:
            gt = read_ground_truth(src)
        elif self._resolved.ground_truth is not None:
            rows = self._gt_rows
            if len(rows) == 0:
                raise BagError("ground-truth topic has no poses (check gt_frames for a TF topic)",
                               file=self._where, field=self._resolved.ground_truth)
            ns = self._gt_ns
            order = np.argsort(ns, kind="stable")
            rows, ns = rows[order], ns[order]
            keep = np.concatenate([[True], np.diff(ns) > 0])  # of repeated stamps the first
            gt = Trajectory.from_pq(ns[keep] / 1e9, rows[keep, 1:4], rows[keep, 4:8], ns[keep])
        else:
            gt = Trajectory.empty()
        if len(gt):
            lo, hi = self._frame_times[0] - self._imu_margin, self._frame_times[-1] + self._imu_margin
            gt = gt.slice(lo, hi)
        self._gt = gt

    def _read_pair(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        r0, s0, r1, s1 = self._refs[index]
        stereo = self._resolved.cam1 is not None
        conns = self._conns[0] + (self._conns[1] if stereo else [])
        side_of = {(id(c.owner), c.id): 0 for c in self._conns[0]} | {(id(c.owner), c.id): 1 for c in self._conns[1]}
        lo, hi = (min(r0, r1), max(r0, r1)) if stereo else (r0, r0)
        out: list[np.ndarray | None] = [None, None]
        for conn, rec, msg, mt, _raw in self._stream(conns, lo, hi + 1):
            side = side_of[(id(conn.owner), conn.id)]
            want = (r0, s0) if side == 0 else (r1, s1)
            if (rec, stamp_ns(msg.header.stamp)) == want and out[side] is None:
                out[side] = self._decode(msg, mt, side)
        if out[0] is None or (stereo and out[1] is None):
            raise BagError(f"frame {index} vanished from the bag since it was indexed", file=self._where)
        return out[0], out[1] if stereo else out[0]


def _bag_topic(name: str, types: Mapping[str, Any], *, camera: bool = False) -> str | None:
    """``name`` as the bag spells it: exact or with/without the leading ``/``; for a camera
    also its image_transport ``/compressed`` sibling. None if the bag has none of them."""
    alt = name[1:] if name.startswith("/") else "/" + name
    cands = [name, alt]
    if camera:
        cands += [c.rstrip("/") + "/compressed" for c in (name, alt)]
    for c in cands:
        if c in types:
            return c
    return None


def open_sequence(path: str | Iterable[str], **options: Any) -> BagSequence:
    """Open ``bag:PATH`` (see :class:`BagSequence` for the options)."""
    from vio_gym.data.catalog import check_options

    check_options(BagSequence, options, what="bag:PATH")
    return BagSequence(path, **options)


__all__ = ["BagSequence", "open_sequence", "read_sidecar", "sidecar_path", "PRESETS", "COMPRESSED"]
