"""IMU perturbations: bias, white noise and bias random walk, camera-IMU time offset, gaps.

IMU rows are ``[t, wx, wy, wz, ax, ay, az]`` in the body (IMU) frame (rad/s, m/s^2).

Nominal values (the paper's level tables scale these by ``10**x``):

- ``b_a`` = 0.1 m/s^2: the paper's OpenVINS threshold ``10**0.4`` is quoted as
  b_a ~ 0.2512 m/s^2, which fixes this nominal.
- ``b_g`` = 0.01 rad/s (0.57 deg/s): our choice, the order of a MEMS gyroscope's
  zero-rate offset (the Alphasense's BMI085 specifies +-1 deg/s = 0.017 rad/s), and the
  same bias-to-noise ratio (10 sqrt(Hz)) the paper's accelerometer nominals imply.
- ``sigma_a``, ``sigma_g``: the sequence's calibrated noise densities, so ``x = 0`` is
  the unperturbed run on any sequence. The paper's sigma_a ~ 0.02512 at ``10**0.4``
  implies 0.01 m/s^2/sqrt(Hz) for CERBERUS (``NOMINAL_ACCEL_NOISE``; pass
  ``nominal=0.01`` to use that absolute scale); it gives no number for sigma_g.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.errors import PerturbationError
from vio_gym.wrappers.base import (
    BELIEF,
    MEASUREMENT,
    TARGETS,
    PerturbationWrapper,
    check_axis_spec,
    check_choice,
    check_number,
    stack_of,
)

NOMINAL_ACCEL_BIAS = 0.1  # m/s^2
NOMINAL_GYRO_BIAS = 0.01  # rad/s
NOMINAL_ACCEL_NOISE = 0.01  # m/s^2/sqrt(Hz), the paper's CERBERUS value (not a default)

SENSORS = ("accel", "gyro")
_COLUMNS = {"gyro": slice(1, 4), "accel": slice(4, 7)}


def _with_imu(obs: dict[str, Any], imu: np.ndarray) -> dict[str, Any]:
    out = dict(obs)
    out["imu"] = imu
    return out


class ImuBias(PerturbationWrapper):
    """Add a constant bias vector to the accelerometer or gyroscope samples (measurement).

    The bias has magnitude ``nominal * 10**x`` (or ``magnitude`` when given; 0 is the
    identity) and points along ``axis`` in the body frame: ``"seed"`` (default: reset
    seeds 0, 1, 2 give +x, +y, +z), ``"random"`` (a unit vector drawn from the seeded
    generator), ``"x"``/``"-y"``/..., or an explicit 3-vector.

    Args:
        env: environment whose observations hold ``imu`` rows.
        sensor: ``"accel"`` (m/s^2, nominal 0.1) or ``"gyro"`` (rad/s, nominal 0.01).
        x: log10 scale of the nominal magnitude.
        magnitude: the bias norm itself, overriding ``x`` and ``nominal``.
        nominal: the magnitude at ``x = 0`` (default: the sensor's nominal above).
        axis: direction of the bias (see above).
        schedule: when the bias acts (:mod:`vio_gym.wrappers.schedule`): each sample at
            time ``t`` gets ``factor(t)`` times the bias (measurement: a bias that steps
            or ramps as the unit warms).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = ImuBias(tiny_env(), sensor="accel", x=0.4, axis="z")
        >>> obs, info = env.reset(seed=0)
        >>> round(float(np.linalg.norm(env.bias)), 4)
        0.2512
    """

    def __init__(
        self,
        env: gym.Env,
        sensor: str = "accel",
        x: float = 0.0,
        magnitude: float | None = None,
        nominal: float | None = None,
        axis: str | list[float] = "seed",
        schedule: Any = None,
    ) -> None:
        check_choice(sensor, "sensor", SENSORS)
        x = check_number(x, "x", low=-10.0, high=10.0)
        nominal = check_number(nominal, "nominal", low=0.0, optional=True)
        magnitude = check_number(magnitude, "magnitude", low=0.0, optional=True)
        axis = check_axis_spec(axis, dim=3)
        super().__init__(env, sensor=sensor, x=x, magnitude=magnitude, nominal=nominal, axis=axis,
                         schedule=schedule)
        if magnitude is None:
            if nominal is None:
                nominal = NOMINAL_ACCEL_BIAS if sensor == "accel" else NOMINAL_GYRO_BIAS
            magnitude = nominal * 10.0**x
        self.sensor = sensor
        self.magnitude = float(magnitude)
        self._axis_spec = axis
        self.bias = np.zeros(3)

    def _start(self, obs, info) -> None:
        self.bias = self.magnitude * self.axis(self._axis_spec)

    def _observe(self, obs):
        if self.magnitude == 0.0:
            return obs
        if self.scheduled:
            f = self.factors_at(obs["imu"][:, 0])
            if not f.any():
                return obs
            imu = np.array(obs["imu"], dtype=np.float64, copy=True)
            if (f == 1.0).all():
                imu[:, _COLUMNS[self.sensor]] += self.bias
            else:
                imu[:, _COLUMNS[self.sensor]] += f[:, None] * self.bias
            return _with_imu(obs, imu)
        imu = np.array(obs["imu"], dtype=np.float64, copy=True)
        imu[:, _COLUMNS[self.sensor]] += self.bias
        return _with_imu(obs, imu)


class ImuNoise(PerturbationWrapper):
    """Scale the accelerometer or gyroscope noise density by ``10**x``, in data or in belief.

    ``target="measurement"``: white noise is added so the stream's density becomes
    ``nominal * 10**x``, assuming the data carries ``nominal`` already: the added density
    is ``nominal * sqrt(10**(2x) - 1)`` (none for ``x <= 0``: noise cannot be removed),
    per-sample standard deviation ``density * sqrt(rate)``; ``added_density`` sets the
    added density directly instead. ``random_walk`` (units/s/sqrt(Hz)) adds a bias random
    walk as well. ``target="belief"``: the agent's calibration states the noise density
    ``nominal * 10**x`` (the data stays true).

    ``nominal`` defaults to the sequence's calibrated density (the true data's), so
    ``x = 0`` is the identity in both targets.

    Args:
        env: environment whose observations hold ``imu`` rows.
        sensor: ``"accel"`` or ``"gyro"``.
        x: log10 scale of the noise density.
        target: ``"measurement"`` or ``"belief"``.
        nominal: density at ``x = 0``.
        added_density: measurement only: the added white-noise density, overriding ``x``.
        random_walk: measurement only: density of an added bias random walk.
        schedule: when the noise acts (:mod:`vio_gym.wrappers.schedule`). Measurement:
            the added density (and the walk's) at sample time ``t`` is ``factor(t)``
            times its level; the generator draws at every sample, acting or not, so
            after a step the noise is the constant wrapper's. Belief: the calibration
            stays nominal and the *world* changes under it -- the data's density
            becomes ``nominal * 10**(-x * factor(t))`` (the agent then believes the
            noise ``10**x`` times what it is, as the constant belief error says); only
            ``x <= 0`` can be simulated (noise cannot be taken out of the data).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = ImuNoise(tiny_env(), sensor="gyro", x=1.0, target="belief")
        >>> obs, info = env.reset(seed=0)
        >>> float(info["calibration"].imu.gyro_noise_density)
        0.01
    """

    def __init__(
        self,
        env: gym.Env,
        sensor: str = "accel",
        x: float = 0.0,
        target: str = MEASUREMENT,
        nominal: float | None = None,
        added_density: float | None = None,
        random_walk: float = 0.0,
        schedule: Any = None,
    ) -> None:
        check_choice(sensor, "sensor", SENSORS)
        check_choice(target, "target", TARGETS)
        x = check_number(x, "x", low=-10.0, high=10.0)
        nominal = check_number(nominal, "nominal", low=0.0, optional=True)
        added_density = check_number(added_density, "added_density", low=0.0, optional=True)
        random_walk = check_number(random_walk, "random_walk", low=0.0)
        if target == BELIEF and (added_density is not None or random_walk != 0.0):
            raise PerturbationError(
                "added_density and random_walk change the data: use target='measurement'",
                field="target",
            )
        super().__init__(
            env, sensor=sensor, x=x, target=target, nominal=nominal,
            added_density=added_density, random_walk=random_walk, schedule=schedule,
        )
        if target == BELIEF and self.scheduled and x > 0.0:
            raise PerturbationError(
                "a belief noise above the truth scheduled mid-run is the world's noise dropping "
                "below the data's, which cannot be simulated: use x <= 0, or target='measurement'",
                field="x")
        self.sensor = sensor
        self.target = target
        self.x = x
        self._nominal = nominal
        self._added = added_density
        self.random_walk = random_walk
        self.density = 0.0  # added white-noise density (measurement)
        self._sigma = 0.0
        self._walk_sigma = 0.0
        self._walk = np.zeros(3)

    def nominal_density(self) -> float:
        """Density at ``x = 0``: ``nominal``, else the sequence's calibrated density."""
        if self._nominal is not None:
            return self._nominal
        imu = self.true_calibration.imu
        return imu.accel_noise_density if self.sensor == "accel" else imu.gyro_noise_density

    def _start(self, obs, info) -> None:
        if self.target == BELIEF and not self.scheduled:
            return
        if self.target == BELIEF:  # the world's noise grows under the nominal belief
            self.density = self.nominal_density()
            rate = self.true_calibration.imu.rate
            self._sigma = self.density * float(np.sqrt(rate))
            self._walk_sigma = 0.0
            self._walk = np.zeros(3)
            return
        if self._added is not None:
            self.density = self._added
        else:
            factor2 = 10.0 ** (2.0 * self.x)
            self.density = self.nominal_density() * float(np.sqrt(max(factor2 - 1.0, 0.0)))
        rate = self.true_calibration.imu.rate
        self._sigma = self.density * float(np.sqrt(rate))
        self._walk_sigma = self.random_walk / float(np.sqrt(rate))
        self._walk = np.zeros(3)

    def _observe(self, obs):
        if self.scheduled:
            return self._observe_scheduled(obs)
        if self.target == BELIEF or (self._sigma == 0.0 and self._walk_sigma == 0.0):
            return obs
        imu = np.array(obs["imu"], dtype=np.float64, copy=True)
        n = imu.shape[0]
        cols = _COLUMNS[self.sensor]
        if self._sigma > 0.0:
            imu[:, cols] += self._sigma * self.rng.standard_normal((n, 3))
        if self._walk_sigma > 0.0 and n:
            steps = self._walk_sigma * self.rng.standard_normal((n, 3))
            walk = self._walk + np.cumsum(steps, axis=0)
            imu[:, cols] += walk
            self._walk = walk[-1].copy()
        return _with_imu(obs, imu)

    def _observe_scheduled(self, obs):
        if self._sigma == 0.0 and self._walk_sigma == 0.0:
            return obs
        n = obs["imu"].shape[0]
        # drawn at every sample, acting or not: after onset the constant wrapper's numbers
        white = self.rng.standard_normal((n, 3)) if self._sigma > 0.0 else None
        steps = self.rng.standard_normal((n, 3)) if self._walk_sigma > 0.0 and n else None
        f = self.factors_at(obs["imu"][:, 0])
        if not f.any() and not self._walk.any():
            return obs
        imu = np.array(obs["imu"], dtype=np.float64, copy=True)
        cols = _COLUMNS[self.sensor]
        if white is not None:
            if self.target == BELIEF:  # added density nominal * sqrt(10**(-2 x f) - 1)
                gain = np.sqrt(np.maximum(10.0 ** (-2.0 * self.x * f) - 1.0, 0.0))
                imu[:, cols] += (self._sigma * gain)[:, None] * white
            elif (f == 1.0).all():
                imu[:, cols] += self._sigma * white
            else:
                imu[:, cols] += (self._sigma * f)[:, None] * white
        if steps is not None:
            walk = self._walk + np.cumsum((self._walk_sigma * f)[:, None] * steps, axis=0)
            imu[:, cols] += walk
            self._walk = walk[-1].copy()
        return _with_imu(obs, imu)

    def _believe(self, calibration: Calibration) -> Calibration:
        key = "accel_noise_density" if self.sensor == "accel" else "gyro_noise_density"
        value = self.nominal_density() * 10.0**self.x
        return calibration.replace(imu=calibration.imu.replace(**{key: value}))


_IMU_MEASUREMENT = ("ImuBias", "ImuNoise", "ImuGap")


class TimeOffset(PerturbationWrapper):
    """Shift the IMU clock against the camera clock by ``offset`` seconds.

    ``target="measurement"`` (default): an IMU sample taken at camera-clock time ``tau`` is
    stamped ``tau + offset`` (Kalibr's ``t_imu = t_cam + timeshift``), and each frame
    delivers the samples whose stamps fall in ``(t_prev, t]``; the calibration still says
    the clocks agree. The rows come from the sequence (``env.unwrapped.sequence.imu``),
    so this wrapper must sit inside (be applied before) any other IMU measurement wrapper.
    Offsets compose: a measurement ``TimeOffset`` around others shifts by the sum of its
    own offset and theirs (``0.01`` then ``-0.01`` is the unshifted stream).
    ``target="belief"``: the agent's ``calibration.time_offset`` is shifted instead (and
    stacked belief offsets add as well).

    Scheduled (``schedule``, :mod:`vio_gym.wrappers.schedule`), the shift of a sample
    taken at ``tau`` is ``offset * factor(tau)``: a clock that jumps (a step) or drifts (a
    ramp). Each frame delivers the samples whose stamps fall in ``(t_prev, t]``, sorted by
    stamp, so a jump back makes the stream run over the same stamps twice, as a real
    clock jump does. A scheduled *belief* offset models the world: the calibration stays
    nominal (``t_imu = t_cam``) and the data's clock moves by ``-offset * factor(tau)``
    -- the same inconsistency as the belief ``t_imu = t_cam + offset`` against true data
    -- so it too re-reads the IMU and must be applied before the IMU measurement wrappers.

    Args:
        env: a VioEnv (or a stack of belief/image wrappers around one).
        offset: seconds, within +-1.
        target: ``"measurement"`` or ``"belief"``.
        schedule: when the offset acts (see above).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env, truth_action
        >>> env = TimeOffset(tiny_env(), offset=0.005)
        >>> obs, info = env.reset(seed=0)
        >>> obs, *_ = env.step(truth_action(env, obs["t"]))
        >>> bool(np.all(obs["imu"][:, 0] <= obs["t"]))
        True
    """

    def __init__(self, env: gym.Env, offset: float = 0.0, target: str = MEASUREMENT,
                 schedule: Any = None) -> None:
        offset = check_number(offset, "offset", low=-1.0, high=1.0)
        check_choice(target, "target", TARGETS)
        if target == MEASUREMENT or schedule:
            below = [type(w).__name__ for w in stack_of(env) if type(w).__name__ in _IMU_MEASUREMENT
                     and getattr(w, "target", MEASUREMENT) == MEASUREMENT]
            if below:
                raise PerturbationError(
                    f"TimeOffset re-reads the IMU from the sequence and would undo {below[0]}: "
                    "apply TimeOffset first",
                    field="TimeOffset",
                )
        super().__init__(env, offset=offset, target=target, schedule=schedule)
        self.offset = offset
        self.target = target
        #: the shift applied to the stamps: this offset plus those of the measurement
        #: TimeOffsets inside it (whose rows this one reads anew from the sequence)
        self.total_offset = offset + sum(
            w.offset for w in stack_of(env) if isinstance(w, TimeOffset) and w.target == MEASUREMENT
        )
        #: the TimeOffsets whose shifts this one's stamps carry, itself first (scheduled
        #: belief offsets shift the data by -offset)
        self._chain = [self] + [w for w in stack_of(env) if isinstance(w, TimeOffset) and w.rereads]
        self._t_prev = -np.inf

    @property
    def rereads(self) -> bool:
        """True when this wrapper re-reads the IMU from the sequence (a measurement offset,
        or a scheduled belief offset: the world's clock)."""
        return self.target == MEASUREMENT or self.scheduled

    def _start(self, obs, info) -> None:
        # the first frame carries one nominal frame interval, as VioEnv's does
        times = np.asarray(self.env.unwrapped.sequence.frame_times)
        dt = float(np.median(np.diff(times))) if times.size > 1 else 0.05
        self._t_prev = float(obs["t"]) - dt
        t_seq = self.env.unwrapped.sequence.imu[:, 0]
        self._varying = any(w.scheduled for w in self._chain)
        if not self._varying:
            self._stamps = t_seq + self.total_offset
            return
        shift = np.zeros_like(t_seq, dtype=np.float64)
        for w in self._chain:
            if w.rereads:
                sign = 1.0 if w.target == MEASUREMENT else -1.0
                shift += sign * w.offset * w.schedule.factors(t_seq - self._t0)
        self._stamps = t_seq + shift
        self._max_shift = float(np.abs(shift).max()) if shift.size else 0.0

    def _observe(self, obs):
        if not self.rereads or self.offset == 0.0:
            return obs
        if self._varying:
            return self._observe_varying(obs)
        t = float(obs["t"])
        seq_imu = self.env.unwrapped.sequence.imu
        i0 = int(np.searchsorted(self._stamps, self._t_prev, side="right"))
        i1 = int(np.searchsorted(self._stamps, t, side="right"))
        rows = np.array(seq_imu[i0:i1], dtype=np.float64, copy=True)
        rows[:, 0] = self._stamps[i0:i1]
        self._t_prev = t
        return _with_imu(obs, rows)

    def _observe_varying(self, obs):
        t = float(obs["t"])
        seq_imu = self.env.unwrapped.sequence.imu
        t_seq = seq_imu[:, 0]
        pad = self._max_shift + 1e-9
        i0 = int(np.searchsorted(t_seq, self._t_prev - pad, side="left"))
        i1 = int(np.searchsorted(t_seq, t + pad, side="right"))
        stamps = self._stamps[i0:i1]
        pick = np.flatnonzero((stamps > self._t_prev) & (stamps <= t))
        pick = pick[np.argsort(stamps[pick], kind="stable")]
        rows = np.array(seq_imu[i0:i1][pick], dtype=np.float64, copy=True)
        rows[:, 0] = stamps[pick]
        self._t_prev = t
        return _with_imu(obs, rows)

    def _believe(self, calibration: Calibration) -> Calibration:
        return calibration.replace(time_offset=calibration.time_offset + self.offset)


class ImuGap(PerturbationWrapper):
    """Drop every IMU sample in one window of ``duration`` seconds (measurement).

    The window starts ``start`` seconds after the first frame; with ``start=None`` the
    start is drawn uniformly from the seeded generator so that the window lies within the
    sequence. ``duration = 0`` is the identity.

    Scheduled (``schedule``, :mod:`vio_gym.wrappers.schedule`): a gap has no strength,
    so a sample is dropped where it lies in the window and the schedule is on (factor
    above 0), and with ``start=None`` the window opens at the schedule's onset:
    ``{duration: 0.5, at: 10 s}`` is a gap of 0.5 s at 10 s, and ``pulses`` within a
    long window are repeated driver hiccups.

    Args:
        env: environment whose observations hold ``imu`` rows.
        duration: length of the gap in seconds (>= 0).
        start: seconds after the first frame, or ``None`` (random; the onset, scheduled).
        schedule: when the gap may act (see above).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env, truth_action
        >>> env = ImuGap(tiny_env(), duration=0.5, start=0.0)
        >>> obs, info = env.reset(seed=0)
        >>> obs, *_ = env.step(truth_action(env, obs["t"]))
        >>> obs["imu"].shape[0]
        0
    """

    def __init__(self, env: gym.Env, duration: float = 0.0, start: float | None = None,
                 schedule: Any = None) -> None:
        duration = check_number(duration, "duration", low=0.0)
        start = check_number(start, "start", low=0.0, optional=True)
        super().__init__(env, duration=duration, start=start, schedule=schedule)
        self.duration = duration
        self._start_spec = start
        self.window = (0.0, 0.0)

    def _start(self, obs, info) -> None:
        t0 = float(obs["t"])
        if self._start_spec is None and self.scheduled:  # the gap opens at the onset
            begin = t0 + (self.schedule.onset() or 0.0)
            self.window = (begin, begin + self.duration)
            return
        if self._start_spec is None:
            room = max(float(self.env.unwrapped.sequence.duration) - self.duration, 0.0)
            begin = t0 + float(self.rng.uniform(0.0, room))
        else:
            begin = t0 + self._start_spec
        self.window = (begin, begin + self.duration)

    def _observe(self, obs):
        if self.duration == 0.0:
            return obs
        imu = obs["imu"]
        t = imu[:, 0]
        keep = (t < self.window[0]) | (t >= self.window[1])
        if self.scheduled:
            keep |= self.factors_at(t) == 0.0
        if keep.all():
            return obs
        return _with_imu(obs, np.array(imu[keep], dtype=np.float64, copy=True))
