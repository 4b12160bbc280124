"""EuRoC/ASL folder source (``euroc:PATH``).

Layout: ``mav0/cam{0,1}/data.csv`` (``#timestamp [ns],filename``) with the PNGs in
``data/``, ``mav0/cam{0,1}/sensor.yaml`` (``intrinsics``, ``distortion_model``,
``distortion_coefficients``, ``resolution``, ``T_BS`` = ``T_B_C``), ``mav0/imu0/data.csv``
(ns, w xyz, a xyz) and ``sensor.yaml`` (noise densities), and optionally
``mav0/state_groundtruth_estimate0/data.csv`` (ns, p, q as w x y z; its ``sensor.yaml``
``T_BS`` is read as ``T_B_G``). ``PATH`` may be the folder holding ``mav0`` or ``mav0``.
Images are read lazily, one PNG pair per ``images(i)``.

Real folders are checked as they are: a folder without ``cam1`` is an error unless
``mono=True``; ``data.csv`` rows whose image file is missing (EuRoC V1_01's cam1 lists
four) are dropped with one warning per camera, or refused with ``strict=True``; every
frame served is checked against the calibration's image size, and an unreadable image
is one error naming the file. Stamps are kept as the files' integer nanoseconds
(:attr:`~vio_gym.data.Sequence.frame_stamps_ns`), seconds are ``ns / 1e9``. The cache
fingerprint covers every image file (name, size, mtime).

An IMU file without samples, or whose samples do not overlap the frames, is refused
(as the bag source refuses it); one that covers only part of the frames is a warning.
Every assumption is one :class:`~vio_gym.errors.DataWarning`: the IMU rate when
``imu0/sensor.yaml`` is missing (then the measured rate and vio_gym's default noise
figures are used) or disagrees with the data, the ground-truth frame when nothing gives
``T_BS`` of ``state_groundtruth_estimate0``, and the bit depth of 16-bit PNGs (detected
from the largest value of the first frames, unless ``mono16_shift`` is given).
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.calibration_files import CalibrationSpec, load_calibration
from vio_gym.data.kalibr import matrix4, need, read_yaml
from vio_gym.data.sequence import Sequence
from vio_gym.errors import CalibrationError, SequenceError, warn_data
from vio_gym.trajectory import Trajectory

#: IMU samples this close to the frames (s) count as overlapping them (the bag source's margin).
IMU_MARGIN = 1.0
_DIST = {"radial-tangential": "radtan", "radtan": "radtan", "equidistant": "equidistant", "none": "none"}


def _csv_rows(path: Path) -> list[tuple[int, list[str]]]:
    if not path.is_file():
        raise SequenceError("file not found", file=path)
    with open(path, encoding="utf-8-sig", newline="") as fh:  # a byte-order mark is not line 1's
        return [(i + 1, r) for i, r in enumerate(csv.reader(fh))
                if r and r[0].strip() and not r[0].lstrip().startswith("#")]


def _stamps(path: Path, rows: list[tuple[int, list[str]]]) -> np.ndarray:
    ns = []
    for line, r in rows:
        try:
            v = int(r[0])
        except ValueError:
            raise SequenceError(f"timestamp {r[0]!r} is not an integer of nanoseconds", file=path, line=line) from None
        if ns and v <= ns[-1]:
            raise SequenceError(f"timestamps go backwards: {v} after {ns[-1]}", file=path, line=line, field="timestamp")
        ns.append(v)
    return np.array(ns, dtype=np.int64)


def read_camera_yaml(path: Path, name: str) -> CameraCalibration:
    """One EuRoC camera ``sensor.yaml``."""
    d = read_yaml(path)
    res = need(d, "resolution", "", path)
    dm = str(need(d, "distortion_model", "", path))
    if dm not in _DIST:
        raise CalibrationError(f"unknown distortion_model {dm!r}", file=path, field="distortion_model")
    try:
        return CameraCalibration(
            width=int(res[0]), height=int(res[1]), intrinsics=tuple(need(d, "intrinsics", "", path)),
            distortion_model=_DIST[dm],
            distortion=tuple(need(d, "distortion_coefficients", "", path)) if _DIST[dm] != "none" else (),
            T_B_C=matrix4(need(d, "T_BS", "", path), "T_BS", path), name=name,
        )
    except CalibrationError as exc:
        raise CalibrationError(exc.message, file=path, field=exc.field) from None
    except (TypeError, ValueError, IndexError) as exc:  # resolution / coefficients not lists of numbers
        raise CalibrationError(f"malformed values ({exc})", file=path) from None


def read_imu_yaml(path: Path) -> ImuCalibration:
    d = read_yaml(path)
    try:
        return ImuCalibration(
            rate=need(d, "rate_hz", "", path),
            gyro_noise_density=need(d, "gyroscope_noise_density", "", path),
            gyro_random_walk=need(d, "gyroscope_random_walk", "", path),
            accel_noise_density=need(d, "accelerometer_noise_density", "", path),
            accel_random_walk=need(d, "accelerometer_random_walk", "", path),
        )
    except CalibrationError as exc:
        if exc.file is None:
            raise CalibrationError(exc.message, file=path, field=exc.field) from None
        raise


def _time_offset(path: Path) -> float:
    """``time_offset`` (s) of the optional ``mav0/vio_gym.yaml`` (0 if absent)."""
    d = read_yaml(path) or {}
    if not isinstance(d, dict):
        raise CalibrationError("top level must be a mapping", file=path)
    try:
        return float(d.get("time_offset", 0.0))
    except (TypeError, ValueError):
        raise CalibrationError(f"expected seconds, got {d['time_offset']!r}", file=path, field="time_offset") from None


def imu_coverage_note(imu_t: np.ndarray, frame_t: np.ndarray) -> str | None:
    """The warning for IMU samples that start after the first frame or end before the last
    (by more than 0.1 s or two IMU steps), or None when they cover every frame."""
    if imu_t.size == 0 or frame_t.size == 0:
        return None
    step = float(np.median(np.diff(imu_t))) if imu_t.size > 1 else 0.0
    slack = max(0.1, 2.0 * step)
    f0, f1 = float(frame_t[0]), float(frame_t[-1])
    if imu_t[0] <= f0 + slack and imu_t[-1] >= f1 - slack:
        return None
    inside = int(np.count_nonzero((frame_t >= imu_t[0]) & (frame_t <= imu_t[-1])))
    return (f"the IMU covers only {inside} of the {frame_t.size} frames (IMU {imu_t[0]:.3f}..{imu_t[-1]:.3f} s, "
            f"frames {f0:.3f}..{f1:.3f} s): the others have no IMU samples")


class EurocSequence(Sequence):
    """A sequence read from an EuRoC/ASL folder.

    Args:
        path: folder holding ``mav0`` (or ``mav0`` itself).
        calibration: override of the ``sensor.yaml`` calibration (any dialect).
        ground_truth: TUM/CSV file instead of ``state_groundtruth_estimate0``.
        T_B_G: override of the ground truth's ``T_BS``.
        stereo_tolerance: largest |t0 - t1| of a stereo pair (s).
        start, end: time window of the frames kept (s).
        cache: keep decoded frames in the frame cache (filled lazily, shared by processes).
        id: sequence id (default ``euroc/<folder name>``).
        mono: accept a folder without ``cam1`` (a monocular sequence: both images of a
            frame are cam0's, the calibration holds cam0 only).
        strict: refuse ``data.csv`` rows without an image file instead of dropping them.
        mono16_shift: right shift taking 16-bit PNGs to 8 bit; by default detected from
            the largest value of the first frames (12-bit data: 4), with a warning.
    """

    def __init__(
        self,
        path: str | PathLike[str],
        *,
        calibration: CalibrationSpec | None = None,
        ground_truth: str | PathLike[str] | None = None,
        T_B_G: np.ndarray | None = None,
        stereo_tolerance: float = 0.003,
        start: float | None = None,
        end: float | None = None,
        cache: bool = True,
        id: str | None = None,
        mono: bool = False,
        strict: bool = False,
        mono16_shift: int | None = None,
    ) -> None:
        from vio_gym.data.rosbag.messages import check_shift

        root = Path(path).expanduser()
        mav = root if (root / "cam0").is_dir() else root / "mav0"
        if not (mav / "cam0").is_dir():
            raise SequenceError("not an EuRoC folder (no mav0/cam0)", file=root)
        self._mav = mav
        self._shift = check_shift(mono16_shift, error=SequenceError, file=root)
        self._shift_asked = self._shift is not None
        self._id = id or f"euroc/{(mav.parent if mav.name == 'mav0' else mav).name}"
        stereo = (mav / "cam1").is_dir()
        if not stereo and not mono:
            raise SequenceError("no cam1 folder: a stereo sequence needs mav0/cam1 (pass mono=True "
                                "to read cam0 alone)", file=mav, field="cam1")
        if stereo and mono:
            stereo = False  # asked for cam0 alone
        sides = [0, 1] if stereo else [0]
        ns, files = [], []
        for s in sides:
            csv_path = mav / f"cam{s}" / "data.csv"
            rows = _csv_rows(csv_path)
            if not rows:
                raise SequenceError("no frames", file=csv_path)
            stamps = _stamps(csv_path, rows)
            names = [r[1].strip() if len(r) > 1 else f"{r[0]}.png" for _, r in rows]
            stamps, names = self._existing(csv_path, rows, stamps, names, strict)
            ns.append(stamps)
            files.append(names)
        if stereo:
            tol = int(round(stereo_tolerance * 1e9))
            j = np.searchsorted(ns[1], ns[0])
            pairs = []
            for i, jj in enumerate(j):
                best = None
                for k in (jj - 1, jj):
                    if 0 <= k < len(ns[1]) and abs(int(ns[1][k]) - int(ns[0][i])) <= tol:
                        if best is None or abs(int(ns[1][k]) - int(ns[0][i])) < abs(int(ns[1][best]) - int(ns[0][i])):
                            best = k
                if best is not None and (not pairs or best > pairs[-1][1]):
                    pairs.append((i, best))
            if not pairs:
                raise SequenceError("no stereo pairs within tolerance", file=mav / "cam1" / "data.csv")
            idx0 = np.array([p[0] for p in pairs])
            idx1 = np.array([p[1] for p in pairs])
        else:
            idx0 = idx1 = np.arange(len(ns[0]))
        t = ns[0][idx0] / 1e9
        self._sides = len(sides)
        keep = np.ones(len(t), dtype=bool)
        if start is not None:
            keep &= t >= start
        if end is not None:
            keep &= t <= end
        if not keep.any():
            raise SequenceError("no frames in the requested window", file=mav / "cam0" / "data.csv")
        self._files = [
            [mav / "cam0" / "data" / files[0][i] for i in idx0[keep]],
            [mav / f"cam{1 if stereo else 0}" / "data" / files[1 if stereo else 0][i] for i in idx1[keep]],
        ]
        ft = t[keep].astype(np.float64)
        ft.setflags(write=False)
        self._frame_times = ft
        self._frame_ns = ns[0][idx0][keep].copy()
        self._frame_ns.setflags(write=False)
        imu_csv = mav / "imu0" / "data.csv"
        self._imu, self._imu_ns = self._read_imu(imu_csv)
        self._check_imu_overlap(imu_csv)
        if calibration is not None:
            cal = load_calibration(calibration)
            if not stereo:
                cal = cal.replace(cameras=cal.cameras[:1])
        else:
            cams = tuple(read_camera_yaml(mav / f"cam{s}" / "sensor.yaml", f"cam{s}") for s in sides)
            imu_yaml = mav / "imu0" / "sensor.yaml"
            imu = read_imu_yaml(imu_yaml) if imu_yaml.is_file() else self._default_imu(imu_yaml)
            extra = mav / "vio_gym.yaml"
            offset = _time_offset(extra) if extra.is_file() else 0.0
            # the folder's ground-truth frame is its own file's T_BS (read below), or assumed
            cal = Calibration(cameras=cams, imu=imu, time_offset=offset, T_B_G_assumed=True)
        gt_dir = mav / "state_groundtruth_estimate0"
        if T_B_G is None and cal.T_B_G_assumed and (gt_dir / "sensor.yaml").is_file():
            # a calibration that gives no T_B_G (a Kalibr camchain) leaves it to the folder
            d = read_yaml(gt_dir / "sensor.yaml")
            if isinstance(d, dict) and "T_BS" in d:
                T_B_G = matrix4(d["T_BS"], "T_BS", gt_dir / "sensor.yaml")
        if T_B_G is not None:
            cal = cal.replace(T_B_G=np.asarray(T_B_G, dtype=np.float64))
        self._calibration = cal
        self._check_imu_rate(imu_csv)
        from vio_gym.data.groundtruth import read_ground_truth

        if ground_truth is not None:
            gt = read_ground_truth(ground_truth)
        elif (gt_dir / "data.csv").is_file():
            gt = read_ground_truth(gt_dir / "data.csv")
        else:
            gt = Trajectory.empty()
        self._gt = gt
        if len(gt) and cal.T_B_G_assumed:
            where = gt_dir / "sensor.yaml" if ground_truth is None else Path(ground_truth)
            warn_data("no ground-truth frame given (no T_BS in state_groundtruth_estimate0/sensor.yaml, "
                      "none in the calibration): T_B_G = identity assumed, the ground truth taken as the "
                      "IMU's pose; pass T_B_G= if it is another frame", file=where, field="T_B_G", stacklevel=3)
        self._check_sizes()
        self._cache = self._open_cache() if cache else None

    @staticmethod
    def _existing(csv_path: Path, rows, stamps: np.ndarray, names: list[str], strict: bool):
        """The rows whose image file exists; the others dropped with one warning (or refused)."""
        folder = csv_path.parent / "data"
        try:
            present = set(os.listdir(folder))
        except FileNotFoundError:
            raise SequenceError("no data/ folder beside data.csv", file=csv_path.parent, field="data") from None
        ok = np.array([n in present for n in names], dtype=bool)
        if ok.all():
            return stamps, names
        missing = int(np.count_nonzero(~ok))
        first = int(np.flatnonzero(~ok)[0])
        what = f"{missing} of {len(names)} rows name an image that is not in data/ (first: {names[first]!r})"
        if strict:
            raise SequenceError(what, file=csv_path, line=rows[first][0], field="filename")
        warn_data(f"{what}; those rows are dropped (strict=True refuses them)", file=csv_path, field="filename",
                  stacklevel=4)
        return stamps[ok], [n for n, k in zip(names, ok) if k]

    @property
    def frame_stamps_ns(self) -> np.ndarray:
        return self._frame_ns

    @property
    def imu_stamps_ns(self) -> np.ndarray:
        return self._imu_ns

    def _open_cache(self):
        from vio_gym.data.frame_cache import FrameCache

        cams = self._calibration.cameras[: self._sides]
        if len({c.resolution for c in cams}) != 1:
            return None  # two image sizes do not share one cache entry: decode every time
        c0 = cams[0]
        try:
            return FrameCache("euroc", self.fingerprint(), shape=(2, c0.height, c0.width), dtype=np.uint8,
                              count=len(self), meta={"folder": str(self._mav)})
        except OSError as exc:  # read-only or full cache folder: decode every time instead
            import warnings

            warnings.warn(f"frame cache unavailable ({exc}); EuRoC frames are decoded on every read",
                          stacklevel=3)
            return None

    def _read_imu(self, path: Path) -> tuple[np.ndarray, np.ndarray]:
        rows = _csv_rows(path)
        ns = _stamps(path, rows)
        vals = np.empty((len(rows), 7))
        for k, (line, r) in enumerate(rows):
            try:
                v = [float(x) for x in r[1:7]]
            except ValueError:
                raise SequenceError(f"not a number in {','.join(r)!r}", file=path, line=line) from None
            if len(v) != 6:
                raise SequenceError(f"expected 7 columns, got {len(r)}", file=path, line=line)
            if not np.all(np.isfinite(v)):
                raise SequenceError("NaN or infinite IMU value", file=path, line=line, field="imu")
            vals[k, 1:] = v
        vals[:, 0] = ns / 1e9
        vals.setflags(write=False)
        ns.setflags(write=False)
        return vals, ns

    def _check_imu_overlap(self, path: Path) -> None:
        """Refuse an IMU without samples or beside the frames; warn when it covers part of them."""
        t = self._imu[:, 0]
        f0, f1 = float(self._frame_times[0]), float(self._frame_times[-1])
        if t.size == 0:
            raise SequenceError("no IMU samples (the file holds no data rows)", file=path, field="imu")
        if not np.any((t >= f0 - IMU_MARGIN) & (t <= f1 + IMU_MARGIN)):
            raise SequenceError(
                f"no IMU samples overlap the frames: the IMU spans {t[0]:.3f}..{t[-1]:.3f} s, the frames "
                f"{f0:.3f}..{f1:.3f} s", file=path, field="imu")
        note = imu_coverage_note(t, self._frame_times)
        if note:
            warn_data(note, file=path, field="imu", stacklevel=4)

    def _measured_rate(self) -> float | None:
        ns = self._imu_ns  # exact integer steps: 5,000,000 ns is 200 Hz, not 200.005
        return 1e9 / float(np.median(np.diff(ns))) if ns.size >= 10 else None

    def _default_imu(self, yaml_path: Path) -> ImuCalibration:
        """No ``imu0/sensor.yaml``: the rate measured from the data, default noise figures; said."""
        measured = self._measured_rate()
        imu = ImuCalibration() if measured is None else ImuCalibration(rate=round(measured, 1))
        figures = ", ".join(f"{k} {v:g}" for k, v in imu.to_dict().items() if k != "rate")
        rate = f"{imu.rate:g} Hz {'measured (median step)' if measured is not None else 'assumed'}"
        warn_data(f"file not found: IMU rate {rate} and vio_gym's default noise figures used ({figures})",
                  file=yaml_path, field="imu", stacklevel=4)
        self._imu_rate_from_data = True
        return imu

    def _check_imu_rate(self, path: Path) -> None:
        """One warning when the IMU file's rate is not the calibration's (noise discretisation)."""
        if getattr(self, "_imu_rate_from_data", False):
            return
        measured = self._measured_rate()
        said = self._calibration.imu.rate
        if measured is not None and abs(measured - said) > 0.2 * said:
            warn_data(f"the calibration says the IMU runs at {said:g} Hz, its data at {measured:.1f} Hz "
                      "(median step): estimators discretise the noise with the calibration's rate",
                      file=path, field="imu", stacklevel=4)

    def _check_sizes(self) -> None:
        for side in range(self._sides):
            f = self._files[side][0]
            raw = self._read(f)
            if raw.dtype == np.uint16 and self._shift is None:
                self._shift = self._detect_shift()
            self._checked(self._to8(raw), side, f)

    def _detect_shift(self) -> int:
        """The right shift of 16-bit PNGs from the largest value of the first frames (warned)."""
        from vio_gym.data.rosbag.messages import MONO16_PROBE_FRAMES, mono16_depth, mono16_note

        peak, frames = 0, 0
        for side in range(self._sides):
            for f in self._files[side][:MONO16_PROBE_FRAMES]:
                img = self._read(f)
                if img.dtype == np.uint16:
                    peak, frames = max(peak, int(img.max(initial=0))), frames + 1
        warn_data(mono16_note(peak, frames, "mono16_shift="), file=self._files[0][0].parent, field="data",
                  stacklevel=5)
        return mono16_depth(peak)[1]

    def _to8(self, img: np.ndarray) -> np.ndarray:
        if img.dtype == np.uint16:
            shift = 8 if self._shift is None else self._shift
            return np.clip(img >> shift, 0, 255).astype(np.uint8)
        return img

    def _load(self, path: Path) -> np.ndarray:
        return self._to8(self._read(path))

    def _checked(self, img: np.ndarray, side: int, path: Path) -> np.ndarray:
        """``img`` if its size is the calibration's, else one error naming the file and field."""
        cam = self._calibration.cameras[side]
        if img.shape != (cam.height, cam.width):
            raise SequenceError(
                f"image is {img.shape[1]}x{img.shape[0]} but calibration {cam.name} says {cam.width}x{cam.height}",
                file=path, field=f"{cam.name}.resolution",
            )
        return img

    @staticmethod
    def _read(path: Path) -> np.ndarray:
        """The image as stored (uint8, or uint16 for 16-bit PNGs), colour made gray."""
        import cv2

        try:
            img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:  # a truncated PNG can trip libpng inside OpenCV
            raise SequenceError(f"cannot read image ({exc.msg.strip() if hasattr(exc, 'msg') else exc})",
                                file=path, field="data") from None
        if img is None:
            raise SequenceError("cannot read image (missing, truncated or not an image)", file=path, field="data")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        return img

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

    def images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        c = self._cache
        if c is not None and c.has(index):
            pair = c.get(index)  # the entry's shape is the calibration's (it is in the key)
            return pair[0], pair[1]
        f0, f1 = self._files[0][index], self._files[1][index]
        a = self._checked(self._load(f0), 0, f0)
        b = a if f1 == f0 else self._checked(self._load(f1), 1, f1)
        if c is not None:
            c.try_put(index, a, b)  # a full disk: warned once, frames read from the files
        return a, b

    def close(self) -> None:
        if self._cache is not None:
            self._cache.close()
            self._cache = None

    def fingerprint(self) -> str:
        fp = getattr(self, "_fingerprint", None)
        if fp is not None:
            return fp
        h = hashlib.sha1(str(self._mav.resolve()).encode())
        for side in range(self._sides):
            # every image file: a frame replaced in place (same name) changes size or mtime
            for f in self._files[side]:
                try:
                    st = os.stat(f)
                except FileNotFoundError:
                    raise SequenceError("image file vanished", file=f, field="data") from None
                h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns};".encode())
        h.update(self._frame_times.tobytes())
        h.update(self._imu.tobytes())
        if self._shift is not None:  # 16-bit data: the 8-bit frames depend on the shift
            h.update(f"mono16>>{self._shift};".encode())
        h.update(json.dumps(self._calibration.to_dict(), sort_keys=True).encode())
        self._fingerprint = h.hexdigest()[:16]
        return self._fingerprint


def open_sequence(path: str, **options: Any) -> EurocSequence:
    """Open ``euroc:PATH`` (see :class:`EurocSequence` for the options)."""
    from vio_gym.data.catalog import check_options

    check_options(EurocSequence, options, what="euroc:PATH")
    return EurocSequence(path, **options)
