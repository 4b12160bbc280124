"""Image and frame-stream perturbations (measurement): photometry, noise, blur, dropped frames.

These are the stressors of image-fuzzing benchmarks (SLAMFuse) and of the paper's
introduction (low light), which the paper itself does not sweep. They act on both
cameras alike; a wrapper at its identity level returns the observation untouched, and
otherwise writes new arrays (source images may be read-only views of a cache).

Scheduled (``schedule``, :mod:`vio_gym.wrappers.schedule`), each acts on the frame
stamped ``t`` at ``factor(t)`` of its level: brightness ``b f``, contrast and gamma
``1 + (c - 1) f``, noise ``sigma f``, blur length ``length f``, drop rate ``rate f``
(all measurement). ``ImageNoise`` and ``FrameDrop`` draw their random numbers at every
frame, acting or not, so after a step they draw what the constant wrapper draws.
"""

from __future__ import annotations

from typing import Any

import cv2
import gymnasium as gym
import numpy as np

from vio_gym.errors import PerturbationError
from vio_gym.wrappers.base import PerturbationWrapper, check_number

CAMERAS = ("cam0", "cam1")


def _with_images(obs: dict[str, Any], images: dict[str, np.ndarray]) -> dict[str, Any]:
    out = dict(obs)
    out.update(images)
    return out


class Photometric(PerturbationWrapper):
    """Change image brightness, contrast and gamma through one lookup table (measurement).

    A grey level ``v`` becomes
    ``clip(round((255 (v/255)**gamma - 127.5) * contrast + 127.5 + brightness), 0, 255)``:
    ``gamma > 1`` and ``brightness < 0`` darken (low light), ``contrast < 1`` flattens.

    Args:
        env: environment whose observations hold ``cam0``/``cam1`` uint8 images.
        brightness: grey levels added, within +-255.
        contrast: gain about mid-grey, within [0, 10].
        gamma: exponent, within (0, 10].
        schedule: when it acts (see the module docstring).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = Photometric(tiny_env(), brightness=-40.0, gamma=1.5)
        >>> obs, _ = env.reset(seed=0)
        >>> int(obs["cam0"].max()) <= 215
        True
    """

    def __init__(
        self, env: gym.Env, brightness: float = 0.0, contrast: float = 1.0, gamma: float = 1.0,
        schedule: Any = None,
    ) -> None:
        brightness = check_number(brightness, "brightness", low=-255.0, high=255.0)
        contrast = check_number(contrast, "contrast", low=0.0, high=10.0)
        gamma = check_number(gamma, "gamma", low=0.0, high=10.0, low_open=True)
        super().__init__(env, brightness=brightness, contrast=contrast, gamma=gamma, schedule=schedule)
        self.identity = brightness == 0.0 and contrast == 1.0 and gamma == 1.0
        self.levels = (brightness, contrast, gamma)
        self.table = _photometric_table(brightness, contrast, gamma)
        self._tables: dict[float, np.ndarray] = {1.0: self.table}

    def table_at(self, factor: float) -> np.ndarray:
        """The lookup table at ``factor`` of the level (cached)."""
        table = self._tables.get(factor)
        if table is None:
            b, c, g = self.levels
            table = _photometric_table(b * factor, 1.0 + (c - 1.0) * factor, 1.0 + (g - 1.0) * factor)
            if len(self._tables) < 512:
                self._tables[factor] = table
        return table

    def _observe(self, obs):
        if self.identity:
            return obs
        table = self.table
        if self.scheduled:
            f = self.factor_at(obs["t"])
            if f == 0.0:
                return obs
            table = self.table_at(f)
        return _with_images(obs, {c: cv2.LUT(np.ascontiguousarray(obs[c]), table) for c in CAMERAS})


def _photometric_table(brightness: float, contrast: float, gamma: float) -> np.ndarray:
    v = np.arange(256, dtype=np.float64)
    out = (255.0 * (v / 255.0) ** gamma - 127.5) * contrast + 127.5 + brightness
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


class ImageNoise(PerturbationWrapper):
    """Add white Gaussian noise of ``sigma`` grey levels to every pixel (measurement).

    Each camera and frame draws fresh noise, seeded from the wrapper's generator; the
    noise is rounded to whole grey levels and the sum clipped to uint8.

    Args:
        env: environment whose observations hold ``cam0``/``cam1`` uint8 images.
        sigma: standard deviation in grey levels, within [0, 255].
        schedule: when it acts (see the module docstring).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = ImageNoise(tiny_env(), sigma=8.0)
        >>> obs, _ = env.reset(seed=0)
        >>> clean, _ = env.unwrapped.reset(seed=0)
        >>> 6.0 < float(np.std(obs["cam0"].astype(float) - clean["cam0"])) < 10.0
        True
    """

    def __init__(self, env: gym.Env, sigma: float = 0.0, schedule: Any = None) -> None:
        sigma = check_number(sigma, "sigma", low=0.0, high=255.0)
        super().__init__(env, sigma=sigma, schedule=schedule)
        self.sigma = sigma

    def _observe(self, obs):
        if self.sigma == 0.0:
            return obs
        sigma = self.sigma
        if self.scheduled:
            f = self.factor_at(obs["t"])
            seeds = [int(self.rng.integers(0, 2**31 - 1)) for _ in CAMERAS]  # drawn, acting or not
            if f == 0.0:
                return obs
            sigma = self.sigma * f
            out = {}
            for c, seed in zip(CAMERAS, seeds):
                cv2.setRNGSeed(seed)
                noise = np.empty(obs[c].shape, np.int16)
                cv2.randn(noise, 0.0, sigma)
                out[c] = cv2.add(obs[c], noise, dtype=cv2.CV_8U)
            return _with_images(obs, out)
        out = {}
        for c in CAMERAS:
            img = obs[c]
            # OpenCV's Gaussian generator (2x faster than numpy's here), reseeded from this
            # wrapper's generator for every image so the stream stays reproducible; its
            # state is per thread. int16 noise is the rounded Gaussian, and the saturating
            # add clips to [0, 255].
            cv2.setRNGSeed(int(self.rng.integers(0, 2**31 - 1)))
            noise = np.empty(img.shape, np.int16)
            cv2.randn(noise, 0.0, self.sigma)
            out[c] = cv2.add(img, noise, dtype=cv2.CV_8U)
        return _with_images(obs, out)


class MotionBlur(PerturbationWrapper):
    """Blur both images along a line of ``length`` pixels at ``angle`` degrees (measurement).

    The kernel is a normalised line segment (a linear motion during the exposure);
    ``length <= 1`` is the identity. ``angle`` 0 is horizontal, 90 vertical.

    Args:
        env: environment whose observations hold ``cam0``/``cam1`` uint8 images.
        length: blur length in pixels, within [0, 101].
        angle: direction of motion in degrees.
        schedule: when it acts (see the module docstring).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = MotionBlur(tiny_env(), length=9.0)
        >>> obs, _ = env.reset(seed=0)
        >>> clean, _ = env.unwrapped.reset(seed=0)
        >>> float(np.abs(np.diff(obs["cam0"].astype(float), axis=1)).mean()) < float(np.abs(np.diff(clean["cam0"].astype(float), axis=1)).mean())
        True
    """

    def __init__(self, env: gym.Env, length: float = 0.0, angle: float = 0.0, schedule: Any = None) -> None:
        length = check_number(length, "length", low=0.0, high=101.0)
        angle = check_number(angle, "angle", low=-360.0, high=360.0)
        super().__init__(env, length=length, angle=angle, schedule=schedule)
        self.length = length
        self.angle = angle
        self.kernel = _line_kernel(length, angle) if length > 1.0 else None
        self._kernels: dict[float, np.ndarray | None] = {1.0: self.kernel}

    def _observe(self, obs):
        if self.kernel is None:
            return obs
        k = self.kernel
        if self.scheduled:
            f = self.factor_at(obs["t"])
            if f not in self._kernels:
                length = self.length * f
                kernel = _line_kernel(length, self.angle) if length > 1.0 else None
                if len(self._kernels) < 512:
                    self._kernels[f] = kernel
            else:
                kernel = self._kernels[f]
            if kernel is None:
                return obs
            k = kernel
        return _with_images(
            obs, {c: cv2.filter2D(obs[c], -1, k, borderType=cv2.BORDER_REFLECT) for c in CAMERAS}
        )


def _line_kernel(length: float, angle: float) -> np.ndarray:
    size = int(np.ceil(length)) | 1
    k = np.zeros((size, size), np.float32)
    c = (size - 1) / 2.0
    dx, dy = np.cos(np.radians(angle)), -np.sin(np.radians(angle))
    half = (length - 1.0) / 2.0
    # sample the segment densely and splat bilinearly, so fractional lengths are smooth
    for s in np.linspace(-half, half, max(int(length * 8), 2)):
        x, y = c + s * dx, c + s * dy
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        for xi, yi, w in ((x0, y0, (1 - fx) * (1 - fy)), (x0 + 1, y0, fx * (1 - fy)),
                          (x0, y0 + 1, (1 - fx) * fy), (x0 + 1, y0 + 1, fx * fy)):
            if 0 <= xi < size and 0 <= yi < size:
                k[yi, xi] += w
    return k / k.sum()


class FrameDrop(PerturbationWrapper):
    """Drop camera frames at random with probability ``rate`` each (measurement).

    A dropped frame is never shown, and nobody answers for it: the stack is stepped past
    it with :func:`~vio_gym.env.vio_env.frame_dropped`, so the wrappers inside still
    perturb its data and the environment records nothing for it (no pose, no error, no
    status; a perfect estimator scores zero error at any rate). Its IMU samples are
    delivered with the next frame shown, so the IMU stream stays complete. The first
    frame of an episode is never dropped. ``info["frames_dropped"]`` counts the frames
    skipped before the one returned (their indices are in the episode record's
    ``dropped``); rewards of skipped frames (0) are summed.

    One observation may carry the IMU of many frames; a :class:`~vio_gym.env.PaddedImu`
    around it sizes its block for that (``max_frames_merged``).

    Args:
        env: environment whose observations hold ``imu`` rows.
        rate: drop probability per frame, within [0, 1).
        schedule: when it acts: a frame stamped ``t`` is dropped with probability
            ``rate * factor(t)`` (a driver hiccup: ``{rate: 0.9, at: 10 s, for: 0.5 s}``).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env, truth_action
        >>> env = FrameDrop(tiny_env(), rate=0.5)
        >>> obs, _ = env.reset(seed=0)
        >>> obs, _, _, _, info = env.step(truth_action(env, obs["t"]))
        >>> info["frames_dropped"] >= 0
        True
    """

    def __init__(self, env: gym.Env, rate: float = 0.0, schedule: Any = None) -> None:
        rate = check_number(rate, "rate", low=0.0, high=1.0)
        if rate >= 1.0:
            raise PerturbationError(f"must be < 1 (every frame dropped), got {rate:g}", field="rate")
        super().__init__(env, rate=rate, schedule=schedule)
        self.rate = rate

    def _rate_at(self, obs: dict[str, Any]) -> float:
        """The drop probability of the frame of ``obs``."""
        if not self.scheduled:
            return self.rate
        return self.rate * self.factor_at(obs["t"])

    @property
    def max_frames_merged(self) -> int:
        """The most camera frames whose IMU one observation may carry (all, for rate > 0)."""
        if self.rate == 0.0:
            return 1
        return max(len(self.env.unwrapped.frame_times), 1)

    def step(self, action: Any):
        if self.rate == 0.0:
            return super().step(action)
        from vio_gym.env.vio_env import frame_dropped

        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frame += 1
        total = float(reward)
        skipped: list[np.ndarray] = []
        while not (terminated or truncated) and self.rng.random() < self._rate_at(obs):
            skipped.append(obs["imu"])
            obs, reward, terminated, truncated, info = self.env.step(frame_dropped())
            self._frame += 1
            total += float(reward)
        if skipped:
            obs = dict(obs)
            obs["imu"] = np.concatenate(skipped + [obs["imu"]], axis=0)
        info = dict(info)
        info["frames_dropped"] = len(skipped)
        return self._shows(self._observe(obs)), total, terminated, truncated, info
