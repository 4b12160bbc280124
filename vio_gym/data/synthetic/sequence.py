"""The synthetic subterranean sequence: exact ground truth, consistent IMU, lazy images.

Clocks and rates: frames at ``k / camera_rate`` (20 Hz), IMU and ground truth at
``j / imu_rate`` (200 Hz), both from t = 0 to ``duration``, on one clock (time offset 0).

Frames: body B = IMU frame (x forward, y left, z up); cameras look forward, pitched down
by ``camera_pitch_deg``, ``cam0`` left and ``cam1`` right of B by half the baseline.
Ground truth is ``T_W_G = T_W_B @ T_B_G``: with ``gt_frame="body"`` (default) G = B and
``T_B_G`` is the identity; ``gt_frame="offset"`` puts G on a fixed, rotated mount
(:data:`GT_OFFSET`) to exercise ``T_B_G`` handling. ``gt_rate``/``gt_offset`` sample the
ground truth elsewhere than the IMU clock (``gt_offset + k / gt_rate``): CERBERUS's
ground truth is at the LiDAR's 10 Hz, off the camera frames.

Determinism: everything is a function of (preset parameters, seed). Durations up to the
same whole minute share one underlying run (the trajectory, IMU noise and images of a
5 s sequence are the first 5 s of the 60 s one), so their frames share a cache entry.
"""

from __future__ import annotations

import math
import warnings
from functools import cached_property
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.data.frame_cache import FrameCache, cache_key
from vio_gym.data.sequence import Sequence
from vio_gym.data.synthetic.motion import Motion, generate_motion
from vio_gym.data.synthetic.presets import SynthParams, preset
from vio_gym.data.synthetic.tunnel import Tunnel
from vio_gym.errors import CalibrationError, SequenceError, StoreError
from vio_gym.geometry import make_T
from vio_gym.imu import ImuState
from vio_gym.trajectory import Trajectory

#: Bumped whenever rendering or generation changes what a (params, seed) produces.
GENERATOR_VERSION = 5
#: T_B_G of ``gt_frame="offset"``: a mount 0.3 m above and 0.2 m behind the IMU, turned 30 deg
#: about z and tilted 5 deg about x.
GT_OFFSET = make_T(
    np.array([[np.cos(np.pi / 6), -np.sin(np.pi / 6), 0.0],
              [np.sin(np.pi / 6), np.cos(np.pi / 6), 0.0],
              [0.0, 0.0, 1.0]])
    @ np.array([[1.0, 0.0, 0.0],
                [0.0, np.cos(np.pi / 36), -np.sin(np.pi / 36)],
                [0.0, np.sin(np.pi / 36), np.cos(np.pi / 36)]]),
    np.array([-0.2, 0.0, 0.3]),
)
_START_S = 8.0  # the robot starts this far into the drift (m)


def rig_calibration(p: SynthParams, imu_noise_model: ImuCalibration | None = None,
                    T_B_G: np.ndarray | None = None) -> Calibration:
    """The true calibration of the synthetic rig described by ``p``."""
    th = np.deg2rad(p.camera_pitch_deg)
    R_base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    R_pitch = np.array([[np.cos(th), 0.0, np.sin(th)], [0.0, 1.0, 0.0], [-np.sin(th), 0.0, np.cos(th)]])
    R_B_C = R_pitch @ R_base
    cams = []
    for i, side in enumerate((1.0, -1.0)):
        T_B_C = make_T(R_B_C, np.array([0.08, side * p.baseline / 2.0, 0.05]))
        cams.append(CameraCalibration(
            width=p.width, height=p.height, intrinsics=(p.focal, p.focal, p.cx, p.cy),
            distortion_model=p.distortion_model,
            distortion=() if p.distortion_model == "none" else (p.k1, p.k2, 0.0, 0.0), T_B_C=T_B_C,
            name=f"cam{i}"))
    imu = imu_noise_model or ImuCalibration(
        rate=p.imu_rate, gyro_noise_density=p.gyro_noise_density,
        gyro_random_walk=p.gyro_random_walk, accel_noise_density=p.accel_noise_density,
        accel_random_walk=p.accel_random_walk)
    return Calibration(cameras=tuple(cams), imu=imu,
                       T_B_G=np.eye(4) if T_B_G is None else T_B_G, time_offset=0.0)


def _flag(value: Any, name: str) -> bool:
    """A boolean option: a bool, 0/1, or the strings true/false/yes/no/on/off."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)) and value in (0, 1):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
        return value.strip().lower() in _TRUE
    raise SequenceError(f"expected true or false, got {value!r}", field=name)


def _gt_clock(rate: Any, offset: Any) -> tuple[float | None, float]:
    """Validated ``(gt_rate, gt_offset)``."""
    from vio_gym.errors import check_number

    off = check_number(offset, "gt_offset", error=SequenceError, low=0.0)
    if rate is None:
        if off:
            raise SequenceError("needs gt_rate", field="gt_offset")
        return None, 0.0
    r = check_number(rate, "gt_rate", error=SequenceError, low=0.0, low_open=True, high=10_000.0)
    if off >= 1.0 / r:
        raise SequenceError(f"must be below one ground-truth period ({1.0 / r:g} s), got {off:g}",
                            field="gt_offset")
    return r, off


_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


class SyntheticSequence(Sequence):
    """A procedural drift walked by a legged robot (see the module docstring).

    Args:
        name: preset name (``tunnel``, ``straight``, ``winding``, ``dark``).
        seed: seeds geometry, texture, motion and all noise.
        duration: seconds of data (default 60).
        imu_noise: add white noise and bias random walks to the IMU (default True).
        imu_bias: add constant biases drawn from the seed (default True);
            ``gyro_bias`` / ``accel_bias`` (3 values each) set them explicitly instead.
        image_noise: add sensor noise to images (default True).
        gt_frame: ``"body"`` (T_B_G = I) or ``"offset"`` (T_B_G = :data:`GT_OFFSET`).
        gt_rate: ground-truth rate (Hz); None (default): the IMU times (200 Hz).
        gt_offset: with ``gt_rate``, the first ground-truth stamp (s, in [0, 1 / gt_rate)).
        calibration: render another rig: a :class:`Calibration` or the path of a vio_gym
            calibration YAML. Its first two cameras (any pinhole intrinsics, radtan or
            equidistant distortion, ``T_B_C``) are rendered, its IMU noise model and rate
            drive the IMU, its ``T_B_G`` defines G; it is then the sequence's calibration.
        cache: keep rendered frames in the on-disk frame cache (default True).
        **params: overrides of :class:`SynthParams` fields.
    """

    def __init__(self, name: str, *, seed: int = 0, duration: float = 60.0,
                 imu_noise: bool = True, imu_bias: bool = True,
                 gyro_bias: Any = None, accel_bias: Any = None, image_noise: bool = True,
                 gt_frame: str = "body", gt_rate: float | None = None, gt_offset: float = 0.0,
                 calibration: Calibration | str | None = None,
                 cache: bool = True, **params: Any) -> None:
        self._name = name
        self.params = preset(name, **params)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise SequenceError(f"seed must be an integer, got {seed!r}", field="seed")
        self.seed = int(seed)
        if self.seed < 0:
            raise SequenceError(f"seed must not be negative, got {seed}", field="seed")
        try:
            duration = float(duration)
        except (TypeError, ValueError):
            raise SequenceError(f"duration must be a number, got {duration!r}", field="duration") from None
        if not math.isfinite(duration) or duration <= 0:
            raise SequenceError(f"duration must be positive, got {duration}", field="duration")
        if duration > 3600:
            raise SequenceError(f"duration must be at most 3600 s, got {duration}", field="duration")
        if gt_frame not in ("body", "offset"):
            raise SequenceError(f"gt_frame must be 'body' or 'offset', got {gt_frame!r}", field="gt_frame")
        self._duration = duration
        self.gt_rate, self.gt_offset = _gt_clock(gt_rate, gt_offset)
        self.imu_noise = _flag(imu_noise, "imu_noise")
        self.imu_bias = _flag(imu_bias, "imu_bias")
        self.image_noise = _flag(image_noise, "image_noise")
        self.gt_frame = gt_frame
        self.use_cache = _flag(cache, "cache")
        custom = self._load_calibration(calibration)
        if custom is not None:
            c0 = custom.cameras[0]
            self.params = self.params.replace(
                width=c0.width, height=c0.height, imu_rate=custom.imu.rate,
                gyro_noise_density=custom.imu.gyro_noise_density,
                gyro_random_walk=custom.imu.gyro_random_walk,
                accel_noise_density=custom.imu.accel_noise_density,
                accel_random_walk=custom.imu.accel_random_walk)
            if self.params.imu_rate < self.params.camera_rate:
                raise SequenceError("IMU rate below the camera rate", field="calibration.imu.rate")
        p = self.params
        self.horizon = 60.0 * math.ceil(duration / 60.0 - 1e-9)
        self._gyro_bias0, self._accel_bias0 = self._constant_biases(gyro_bias, accel_bias)
        rng_geo = np.random.default_rng([self.seed, 1])
        length = _START_S + p.speed_max * (self.horizon + 2.0) + 60.0
        self.tunnel = Tunnel.generate(p, rng_geo, length)
        self.motion: Motion = generate_motion(p, self.tunnel, np.random.default_rng([self.seed, 2]),
                                              self.horizon, _START_S)
        n_frames = int(math.floor(duration * p.camera_rate + 1e-9)) + 1
        self._frame_times = np.arange(n_frames) / p.camera_rate
        self._frame_times.setflags(write=False)
        self._n_frames_horizon = int(math.floor(self.horizon * p.camera_rate + 1e-9)) + 1
        if custom is not None:
            self._calibration = custom
        else:
            self._calibration = rig_calibration(p, T_B_G=GT_OFFSET if gt_frame == "offset" else None)
        self._custom = custom is not None
        self._renderers = None
        self._cache: FrameCache | None = None

    # -- contract ----------------------------------------------------------------------
    @property
    def id(self) -> str:
        return f"synthetic/{self._name}"

    @property
    def name(self) -> str:
        return self._name

    @property
    def calibration(self) -> Calibration:
        return self._calibration

    @property
    def frame_times(self) -> np.ndarray:
        return self._frame_times

    @cached_property
    def imu_times(self) -> np.ndarray:
        p = self.params
        n = int(math.floor(self._duration * p.imu_rate + 1e-9)) + 1
        t = np.arange(n) / p.imu_rate
        t.setflags(write=False)
        return t

    @cached_property
    def imu_clean(self) -> np.ndarray:
        """Exact IMU rows (no noise, no bias)."""
        a = self.motion.imu(self.imu_times)
        a.setflags(write=False)
        return a

    @cached_property
    def _bias_and_noise(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(gyro bias (M,3), accel bias (M,3), gyro white noise, accel white noise)."""
        p = self.params
        m_h = int(math.floor(self.horizon * p.imu_rate + 1e-9)) + 1
        m = len(self.imu_times)
        dt = 1.0 / p.imu_rate
        bg = np.tile(self._gyro_bias0, (m, 1))
        ba = np.tile(self._accel_bias0, (m, 1))
        ng = np.zeros((m, 3))
        na = np.zeros((m, 3))
        if self.imu_noise:
            rng = np.random.default_rng([self.seed, 3])
            z = rng.standard_normal((4, m_h, 3))[:, :m]
            ng = p.gyro_noise_density * math.sqrt(p.imu_rate) * z[0]
            na = p.accel_noise_density * math.sqrt(p.imu_rate) * z[1]
            walk_g = np.cumsum(p.gyro_random_walk * math.sqrt(dt) * z[2], axis=0)
            walk_a = np.cumsum(p.accel_random_walk * math.sqrt(dt) * z[3], axis=0)
            bg = bg + walk_g - walk_g[0]
            ba = ba + walk_a - walk_a[0]
        return bg, ba, ng, na

    @property
    def gyro_bias(self) -> np.ndarray:
        """True gyroscope bias (M,3) at the IMU times (rad/s)."""
        return self._bias_and_noise[0]

    @property
    def accel_bias(self) -> np.ndarray:
        """True accelerometer bias (M,3) at the IMU times (m/s^2)."""
        return self._bias_and_noise[1]

    @cached_property
    def imu(self) -> np.ndarray:
        bg, ba, ng, na = self._bias_and_noise
        a = self.imu_clean.copy()
        a[:, 1:4] += bg + ng
        a[:, 4:7] += ba + na
        a.setflags(write=False)
        return a

    @cached_property
    def body_trajectory(self) -> Trajectory:
        """True T_W_B at the IMU times (200 Hz)."""
        return Trajectory(self.imu_times, self.motion.pose(self.imu_times))

    @cached_property
    def ground_truth(self) -> Trajectory:
        if self.gt_rate is None:
            body = self.body_trajectory
        else:
            n = int(math.floor((self._duration - self.gt_offset) * self.gt_rate + 1e-9)) + 1
            t = self.gt_offset + np.arange(n) / self.gt_rate
            body = Trajectory(t, self.motion.pose(t))
        if np.array_equal(self._calibration.T_B_G, np.eye(4)):
            return body
        return body.transform(right=self._calibration.T_B_G)

    def pose(self, t: float | np.ndarray) -> np.ndarray:
        """True body pose T_W_B at any time(s) in the sequence."""
        return self.motion.pose(np.asarray(t, dtype=np.float64))

    def state(self, t: float) -> ImuState:
        """True IMU state (R_WB, p, v) at time ``t`` (e.g. to start dead reckoning)."""
        T = self.motion.pose(np.array([float(t)]))[0]
        v = self.motion.velocity(np.array([float(t)]))[0]
        return ImuState.from_pose(float(t), T, v)

    def fingerprint(self) -> str:
        return cache_key({
            "v": GENERATOR_VERSION, "id": self.id, "params": self.params.to_dict(),
            "seed": self.seed, "duration": self._duration, "imu_noise": self.imu_noise,
            "imu_bias": self.imu_bias, "gyro_bias": self._gyro_bias0, "accel_bias": self._accel_bias0,
            "image_noise": self.image_noise, "gt_frame": self.gt_frame,
            "calibration": self._calibration.to_dict() if self._custom else None,
            **({"gt_rate": self.gt_rate, "gt_offset": self.gt_offset} if self.gt_rate is not None else {}),
        }, length=16)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.update(preset=self._name, seed=self.seed, imu_noise=self.imu_noise,
                 imu_bias=self.imu_bias, image_noise=self.image_noise, gt_frame=self.gt_frame)
        if self.gt_rate is not None:
            d.update(gt_rate=self.gt_rate, gt_offset=self.gt_offset)
        return d

    # -- images ------------------------------------------------------------------------
    def _frame_key(self) -> str:
        cams = [c.to_dict() for c in self._calibration.cameras[:2]] if self._custom else None
        return cache_key({"v": GENERATOR_VERSION, "params": self.params.to_dict(), "seed": self.seed,
                          "horizon": self.horizon, "image_noise": self.image_noise, "cameras": cams})

    def _renderer(self, camera: CameraCalibration):
        """A renderer of ``camera`` (any pinhole camera, ``T_B_C`` in the IMU frame) in this
        sequence's drift, lit by the rig's headlamp; one per camera and process."""
        from vio_gym.data.synthetic.render import Renderer
        from vio_gym.data.synthetic.texture import atlas_pyramid

        if getattr(self, "_views", None) is None:
            self._views = {}
        key = cache_key(camera.to_dict())
        if key not in self._views:
            if getattr(self, "_mips", None) is None:
                self._mips = atlas_pyramid(self.params, self.seed)
            th = np.deg2rad(self.params.camera_pitch_deg + 4.0)
            lamp_axis = np.array([np.cos(th), 0.0, -np.sin(th)])
            lamp = np.array([0.08, 0.0, 0.12])
            self._views[key] = Renderer(camera, self.tunnel, self._mips, self.params, lamp, lamp_axis)
        return self._views[key]

    def _get_renderers(self):
        if self._renderers is None:
            self._renderers = tuple(self._renderer(c) for c in self._calibration.cameras[:2])
        return self._renderers

    def render_view(self, index: int, camera: CameraCalibration, noise_stream: int) -> np.ndarray:
        """Frame ``index`` as seen by ``camera`` — any camera on the rig, rolled or looking
        sideways — as uint8 (H, W). Sensor noise is drawn from ``[seed, 4, index,
        noise_stream]``: stream 0 and 1 with the rig's own cameras give :meth:`render`'s images."""
        i = self._check_index(index)
        T_W_B = self.motion.pose(np.array([self._frame_times[i]]))[0]
        rng = np.random.default_rng([self.seed, 4, i, int(noise_stream)]) if self.image_noise else None
        return self._renderer(camera).render(T_W_B, rng)

    def _check_index(self, index: int) -> int:
        i = int(index)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1}")
        return i

    def render(self, index: int) -> np.ndarray:
        """Render frame ``index`` now (no cache): (2, H, W) uint8."""
        i = self._check_index(index)
        T_W_B = self.motion.pose(np.array([self._frame_times[i]]))[0]
        out = np.empty((2, self.params.height, self.params.width), dtype=np.uint8)
        for c, r in enumerate(self._get_renderers()):
            rng = np.random.default_rng([self.seed, 4, i, c]) if self.image_noise else None
            out[c] = r.render(T_W_B, rng)
        return out

    def images(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        i = self._check_index(index)
        if not self.use_cache:
            pair = self.render(i)
            return pair[0], pair[1]
        if self._cache is None:
            p = self.params
            try:
                self._cache = FrameCache(
                    "synthetic", self._frame_key(), shape=(2, p.height, p.width), dtype=np.uint8,
                    count=self._n_frames_horizon,
                    meta={"preset": self._name, "seed": self.seed, "horizon": self.horizon})
            except OSError as exc:  # unwritable or full cache folder: render every time
                warnings.warn(f"frame cache unavailable ({exc}); rendering without it", stacklevel=2)
                self.use_cache = False
                pair = self.render(i)
                return pair[0], pair[1]
        pair = self._cache.get_or_compute(i, self.render)
        return pair[0], pair[1]

    def depth(self, index: int, cam: int = 0) -> np.ndarray:
        """True ray-cast z-depth (m, float32 (H, W)) of frame ``index`` in camera ``cam``."""
        i = self._check_index(index)
        T_W_B = self.motion.pose(np.array([self._frame_times[i]]))[0]
        return self._get_renderers()[cam].depth(T_W_B)

    # -- actors: occluders rendered into the scene --------------------------------------
    def rock_statistics(self) -> tuple[float, float]:
        """Mean and standard deviation of the rock's albedo (walls and roof, in [0, 1]):
        the statistics an actor's materials are scaled to."""
        from vio_gym.data.synthetic.actors import reference_statistics
        from vio_gym.data.synthetic.texture import atlas_pyramid, band_heights

        return reference_statistics(atlas_pyramid(self.params, self.seed), band_heights(self.params)[0])

    def render_actor(self, index: int, prims_W, materials, noise_key: Any) -> list:
        """An actor standing in the drift at frame ``index``, as each camera sees it.

        ``prims_W``: its :class:`~vio_gym.data.synthetic.actors.Primitives` in the world;
        ``materials``: its :class:`~vio_gym.data.synthetic.actors.Materials`; ``noise_key``:
        a sequence of integers seeding the sensor noise on its pixels (with the camera
        index appended; unused when the sequence has no image noise). Returns per camera
        ``(hits, values)``: the :class:`~vio_gym.data.synthetic.actors.ActorHits` where the
        actor is nearer than the drift and their uint8 values, lit and exposed as the scene
        is (:meth:`Renderer.render_actor`).
        """
        i = self._check_index(index)
        T_W_B = self.motion.pose(np.array([self._frame_times[i]]))[0]
        out = []
        for c, r in enumerate(self._get_renderers()):
            rng = np.random.default_rng([*noise_key, c]) if self.image_noise else None
            out.append(r.render_actor(T_W_B, prims_W, materials, rng))
        return out

    def actor_renderers(self, margin: int = 0) -> tuple:
        """The :class:`~vio_gym.data.synthetic.render.Renderer` of each camera (made once per
        process), or with ``margin`` > 0 of each camera extended by ``margin`` pixels on every
        side (the same intrinsics and distortion about a principal point moved by ``margin``):
        what draws an actor's key views and exposes them
        (:class:`~vio_gym.wrappers.occluder_actor.ActorSprites`)."""
        if margin <= 0:
            return tuple(self._get_renderers())
        out = []
        for cam in self._calibration.cameras[:2]:
            fx, fy, cx, cy = cam.intrinsics
            out.append(self._renderer(cam.replace(width=cam.width + 2 * margin, height=cam.height + 2 * margin,
                                                  intrinsics=(fx, fy, cx + margin, cy + margin))))
        return tuple(out)

    def actor_key_store(self, spec: dict[str, Any], frame_bytes: int, count: int) -> FrameCache | None:
        """The on-disk store of an actor's key views
        (:class:`~vio_gym.wrappers.occluder_actor.ActorSprites`): a frame-cache entry
        (namespace ``actor_keys``) of ``count`` records of at most ``frame_bytes`` bytes,
        keyed by this sequence's drift and sensor (what the renderers depend on) and
        ``spec`` (the actor, its materials, its placement, the key cameras); shared by every
        run and process that draws the same actor in the same drift, whatever its d or
        estimator. None when the sequence keeps no cache (``cache=False``) or the cache
        folder is unusable."""
        if not self.use_cache:
            return None
        try:
            return FrameCache("actor_keys", cache_key({"frames": self._frame_key(), "spec": spec}),
                              shape=(int(frame_bytes),), dtype=np.uint8, count=int(count),
                              meta={"preset": self._name, "seed": self.seed, "actor": spec.get("kind")})
        except (OSError, StoreError) as exc:  # (StoreError: an entry of this key but another layout)
            warnings.warn(f"frame cache unavailable ({exc}); the actor's key views are rendered in every run",
                          stacklevel=2)
            return None

    def __getstate__(self) -> dict[str, Any]:
        # renderers and memory maps are rebuilt on demand in the receiving process
        state = self.__dict__.copy()
        state["_cache"] = None
        state["_renderers"] = None
        state["_views"] = None
        state["_mips"] = None
        return state

    def close(self) -> None:
        if self._cache is not None:
            self._cache.close()
            self._cache = None

    # -- helpers -----------------------------------------------------------------------
    @staticmethod
    def _load_calibration(calibration: Calibration | str | Any) -> Calibration | None:
        if calibration is None:
            return None
        if not isinstance(calibration, Calibration):
            calibration = Calibration.from_yaml(calibration)
        cams = calibration.cameras
        if len(cams) < 2:
            raise CalibrationError("a stereo rig needs two cameras", field="cameras")
        if cams[0].resolution != cams[1].resolution:
            raise CalibrationError("both cameras must have one resolution", field="cameras[1]")
        return calibration

    def _constant_biases(self, gyro_bias: Any, accel_bias: Any) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng([self.seed, 5])
        drawn_g = rng.normal(0.0, self.params.gyro_bias_sigma, 3)
        drawn_a = rng.normal(0.0, self.params.accel_bias_sigma, 3)
        out = []
        for name, given, drawn in (("gyro_bias", gyro_bias, drawn_g), ("accel_bias", accel_bias, drawn_a)):
            if given is None:
                b = drawn if self.imu_bias else np.zeros(3)
            else:
                try:
                    b = np.array(given, dtype=np.float64).reshape(3)
                except (TypeError, ValueError):
                    raise SequenceError(f"expected 3 numbers, got {given!r}", field=name) from None
                if not np.all(np.isfinite(b)):
                    raise SequenceError("must be finite", field=name)
            out.append(b)
        return out[0], out[1]
