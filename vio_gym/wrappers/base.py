"""The base of every perturbation wrapper: target, recorded arguments, seeded randomness.

A perturbation changes one of two things, its *target*:

- ``measurement``: the data stream the sensor delivers (IMU rows, image pixels, timing);
- ``belief``: the :class:`~vio_gym.calibration.Calibration` handed to the agent in the
  reset ``info["calibration"]``, while the data stays true.

Randomness (noise, random directions, occluder textures) comes from a generator derived
from the environment's reset seed and the wrapper's *position* in the stack (the number
of perturbation wrappers inside it) and class, so the same seed gives the same perturbed
stream bit for bit, and every wrapper of a stack draws its own stream -- two identical
``ImageNoise(sigma=8)`` add independent noise (sigma * sqrt(2) in all), not the same
noise twice. The level is not part of the stream's key: the same wrapper at the same
position draws the same underlying numbers at every level (common random numbers), so a
level curve changes only because the level does. Source buffers are never written: a
wrapper that changes pixels or samples makes a new array, and a wrapper at its identity
level hands the observation through untouched.

Schedules: every wrapper takes ``schedule`` (a mapping of the keys of
:mod:`vio_gym.wrappers.schedule`, or a :class:`~vio_gym.wrappers.schedule.Schedule`); the
level applied at time ``t`` is ``identity + (level - identity) * factor(t)``, time in
seconds since the first camera frame. A scheduled wrapper draws its random numbers at
every frame, acting or not, so after onset it draws what the constant wrapper draws; an
unscheduled one is exactly what it was (its recorded arguments too). A belief wrapper
hands out its belief once, at reset: scheduled, it models the *world* changing under the
fixed (nominal) belief, and changes the data instead (each says how).
"""

from __future__ import annotations

import zlib
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.errors import PerturbationError
from vio_gym.errors import check_number as _check_number

MEASUREMENT = "measurement"
BELIEF = "belief"
TARGETS = (MEASUREMENT, BELIEF)

#: Unit axes chosen by the paper's seeds s0, s1, s2 (x, y, z of the frame concerned).
SEED_AXES = np.eye(3)
#: Image directions chosen by seeds s0, s1, s2: +u, +v and the (+u, +v) diagonal.
SEED_IMAGE_DIRECTIONS = np.array([[1.0, 0.0], [0.0, 1.0], [np.sqrt(0.5), np.sqrt(0.5)]])
_AXIS_NAMES = {"x": 0, "y": 1, "z": 2, "u": 0, "v": 1}


class PerturbationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Base of the perturbation wrappers (not used directly).

    Subclasses call ``super().__init__(env, **their_kwargs)`` and override the hooks
    :meth:`_start` (episode begins; the generator and episode seed are ready),
    :meth:`_observe` (change an observation) and :meth:`_believe` (change the
    calibration the agent believes). ``target`` is the class's fixed target, or the
    instance's when the class has both (``ImuNoise``, ``TimeOffset``).
    """

    target: ClassVar[str] = MEASUREMENT

    def __init__(self, env: gym.Env, **kwargs: Any) -> None:
        from vio_gym.wrappers.schedule import Schedule

        given = kwargs.pop("schedule", None)
        try:
            schedule = Schedule.from_spec(given)
        except PerturbationError as exc:
            raise PerturbationError(exc.message, field=f"schedule.{exc.field}") from None
        #: the wrapper's schedule (constant 1: unscheduled)
        self.schedule = schedule
        if not schedule.constant:
            kwargs["schedule"] = schedule.to_dict()
        padded = [w for w in stack_of(env) if type(w).__name__ == "PaddedImu"]
        if padded:
            raise PerturbationError(
                "PaddedImu pads the IMU block for vector environments: apply it last, "
                "around the perturbations", field=type(self).__name__,
            )
        gym.utils.RecordConstructorArgs.__init__(self, **kwargs)
        gym.Wrapper.__init__(self, env)
        #: place in the stack: how many perturbation wrappers this one wraps (0 innermost)
        self.position = sum(isinstance(w, PerturbationWrapper) for w in stack_of(env))
        self._salt = zlib.crc32(f"{self.position}:{type(self).__name__}".encode())
        self._rng: np.random.Generator | None = None
        self._episode_seed = 0
        self._frame = 0
        self._shown: dict[str, Any] | None = None  # the images last returned (for render)

    # -- gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None or self._rng is None:
            self._episode_seed = _base_seed(self.env, seed)
            self._rng = np.random.default_rng([self._episode_seed, self._salt])
        self._frame = 0
        times = getattr(self.env.unwrapped, "frame_times", None)
        self._t0 = float(times[0]) if times is not None and len(times) else float(obs.get("t", 0.0))
        try:
            self._start(obs, info)
            if "calibration" in info and self.target == BELIEF and self.schedule.constant:
                info = dict(info)
                info["calibration"] = self._believe(info["calibration"])
            return self._shows(self._observe(obs)), info
        except PerturbationError as exc:
            raise self.located(exc) from None

    def located(self, exc: PerturbationError) -> PerturbationError:
        """``exc`` naming this wrapper's entry, ``[position] Name.argument`` (where a
        problem shows only once the data is known: a camera index past the rig, an area
        the occluder cannot cover)."""
        name = type(self).__name__
        where = exc.field or ""
        if where.startswith("["):
            return exc  # already located (by an inner wrapper)
        arg = where[len(name) + 1:] if where.startswith(f"{name}.") else ("" if where == name else where)
        field = f"[{self.position}] {name}" + (f".{arg}" if arg else "")
        return PerturbationError(exc.message, file=exc.file, field=field, line=exc.line)

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frame += 1
        return self._shows(self._observe(obs)), reward, terminated, truncated, info

    def render(self) -> Any:
        """The observation this wrapper last returned -- what the agent saw, perturbed --
        drawn by the base environment with every occluder of the stack outlined
        (:meth:`vio_gym.env.VioEnv.render_frame`)."""
        draw = getattr(self.env.unwrapped, "render_frame", None)
        if draw is None or self.render_mode != "rgb_array" or self._shown is None:
            return self.env.render()
        outlines = [o for w in stack_of(self) if isinstance(w, PerturbationWrapper) for o in w.outlines()]
        return draw(self._shown["cam0"], self._shown["cam1"], outlines)

    def _shows(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Keep (a reference to) the images returned, for :meth:`render`; returns ``obs``."""
        if self.render_mode == "rgb_array" and "cam0" in obs and "cam1" in obs:
            self._shown = {"cam0": obs["cam0"], "cam1": obs["cam1"]}
        return obs

    # -- hooks ----------------------------------------------------------------------
    def _start(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        """An episode begins (``self.rng`` and ``self.episode_seed`` are set)."""

    def _observe(self, obs: dict[str, Any]) -> dict[str, Any]:
        return obs

    def _believe(self, calibration: Calibration) -> Calibration:
        return calibration

    def outlines(self) -> list[Any]:
        """Image regions this wrapper covers in the observation last returned, as
        :class:`~vio_gym.env.render.Outline` s (none by default; the occluder's)."""
        return []

    # -- helpers for subclasses -----------------------------------------------------
    @property
    def scheduled(self) -> bool:
        """True when the wrapper carries a schedule (it is not constant)."""
        return not self.schedule.constant

    def factor_at(self, t: float) -> float:
        """The schedule's factor at absolute time ``t`` (the sequence's clock)."""
        return self.schedule.factor(float(t) - getattr(self, "_t0", 0.0))

    def factors_at(self, t: np.ndarray) -> np.ndarray:
        """The schedule's factors at absolute times ``t`` (e.g. IMU stamps)."""
        return self.schedule.factors(np.asarray(t, dtype=np.float64) - getattr(self, "_t0", 0.0))

    @property
    def rng(self) -> np.random.Generator:
        """This wrapper's generator for the current episode."""
        if self._rng is None:
            raise PerturbationError("call reset() before stepping", field=type(self).__name__)
        return self._rng

    @property
    def episode_seed(self) -> int:
        """The reset seed the episode's perturbation derives from (chooses default axes)."""
        return self._episode_seed

    @property
    def frame_index(self) -> int:
        """Sequence index of the frame last observed (0 at reset).

        Read from the base environment where it has one (a :class:`~vio_gym.env.VioEnv`),
        so a wrapper outside a :class:`~vio_gym.wrappers.FrameDrop` still counts every
        camera frame, shown or not; else the observations this wrapper returned.
        """
        k = getattr(self.env.unwrapped, "frame_index", None)
        return int(k) if isinstance(k, (int, np.integer)) else self._frame

    @property
    def true_calibration(self) -> Calibration:
        """The sequence's true calibration (the data's), not the believed one."""
        return self.env.unwrapped.sequence.calibration

    def axis(self, spec: str | list[float], *, dim: int = 3) -> np.ndarray:
        """A unit vector from an axis spec: ``"seed"``, ``"random"``, a name or a vector.

        ``"seed"``: the episode seed modulo 3 chooses x, y, z (3-D) or +u, +v and the
        diagonal (image, ``dim=2``), as the paper's seeds s0, s1, s2 do. ``"random"``: a
        uniformly distributed unit vector drawn from the wrapper's generator.
        """
        return resolve_axis(spec, dim=dim, seed=self._episode_seed, rng=self._rng)


def _base_seed(env: gym.Env, seed: int | None) -> int:
    if seed is not None:
        return int(seed)
    base = env.unwrapped.np_random_seed
    return int(base) if base is not None and base >= 0 else 0


def resolve_axis(
    spec: str | list[float] | tuple[float, ...] | np.ndarray,
    *,
    dim: int,
    seed: int = 0,
    rng: np.random.Generator | None = None,
    field: str = "axis",
) -> np.ndarray:
    """Unit vector of an axis spec (see :meth:`PerturbationWrapper.axis`); errors name ``field``."""
    if isinstance(spec, str):
        if spec == "seed":
            table = SEED_AXES if dim == 3 else SEED_IMAGE_DIRECTIONS
            return table[seed % 3].copy()
        if spec == "random":
            if rng is None:
                raise PerturbationError("random axis needs reset() first", field=field)
            while True:
                v = rng.standard_normal(dim)
                n = float(np.linalg.norm(v))
                if n > 1e-9:
                    return v / n
        name = spec.lstrip("+-")
        if name in _AXIS_NAMES and _AXIS_NAMES[name] < dim:
            v = np.zeros(dim)
            v[_AXIS_NAMES[name]] = -1.0 if spec.startswith("-") else 1.0
            return v
        names = "x, y, z" if dim == 3 else "u, v"
        raise PerturbationError(
            f"unknown axis {spec!r}; expected 'seed', 'random', {names} or a {dim}-vector",
            field=field,
        )
    v = _real_vector(spec)
    n = float(np.linalg.norm(v)) if v is not None and v.size == dim else 0.0
    if v is None or v.size != dim or not np.isfinite(n) or n < 1e-12:
        raise PerturbationError(f"axis must be a non-zero {dim}-vector, got {spec!r}", field=field)
    return v / n


def _real_vector(spec: Any) -> np.ndarray | None:
    """A flat list/tuple/array of real numbers (no bools, no text) as floats, else None."""
    if isinstance(spec, np.ndarray):
        if spec.ndim != 1 or spec.dtype.kind not in "iuf":
            return None
        items = spec.tolist()
    elif isinstance(spec, (list, tuple)):
        items = list(spec)
    else:
        return None
    if not all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
               for x in items):
        return None
    try:
        return np.array([float(x) for x in items], dtype=np.float64)
    except OverflowError:
        return None


def check_axis_spec(spec: Any, *, dim: int, field: str = "axis") -> Any:
    """Validate an axis spec at construction (``random``/``seed`` resolve at reset)."""
    if isinstance(spec, str) and spec in ("seed", "random"):
        return spec
    resolve_axis(spec, dim=dim, field=field)
    return spec if isinstance(spec, str) else _real_vector(spec).tolist()


def check_number(value: Any, field: str, **limits: Any) -> float | None:
    """:func:`vio_gym.errors.check_number` raising :class:`PerturbationError`."""
    return _check_number(value, field, error=PerturbationError, **limits)


def check_choice(value: Any, field: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise PerturbationError(f"expected one of {list(choices)}, got {value!r}", field=field)
    return value


def check_cameras(value: Any, field: str = "cameras") -> str | list[int]:
    """``"all"`` or a list of camera indices."""
    if value == "all":
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(
        isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in value
    ):
        raise PerturbationError(f"expected 'all' or a list of camera indices, got {value!r}", field=field)
    return [int(i) for i in value]


def camera_indices(spec: str | list[int], calibration: Calibration, field: str = "cameras") -> list[int]:
    n = len(calibration.cameras)
    if spec == "all":
        return list(range(n))
    bad = [i for i in spec if i >= n]
    if bad:
        raise PerturbationError(f"camera index {bad[0]} out of range (rig has {n})", field=field)
    return list(spec)


def stack_of(env: gym.Env) -> list[gym.Env]:
    """The wrappers around ``env``'s base environment, outermost first."""
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(env)
        env = env.env
    return out
