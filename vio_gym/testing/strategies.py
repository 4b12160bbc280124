"""Hypothesis strategies for perturbations: bounded, with the identity as the simplest value.

Every strategy draws perturbation spec entries (dicts for :func:`vio_gym.wrappers.perturb`).
A level is drawn on a grid of ``resolution`` steps as an integer count of steps away from
the identity (0, or 1 for a scale), so hypothesis's integer shrinking moves a failing
example toward the identity and stops at the *smallest failing grid point*: a shrunk
counterexample sits at the boundary, to within one resolution step.

Example:
    >>> from hypothesis import given, settings
    >>> from vio_gym.testing import strategies as vst
    >>> @settings(max_examples=20, database=None)
    ... @given(vst.perturbations(vst.extrinsic_rotation(max_angle=0.8), vst.imu_bias(max_magnitude=0.2)))
    ... def check(stack):
    ...     assert all(e["name"] in ("ExtrinsicRotationError", "ImuBias") for e in stack)
    >>> check()
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from hypothesis import strategies as st

from vio_gym.errors import PerturbationError
from vio_gym.search.trials import identity_of

# TimeOffset re-reads the IMU from the sequence: it must be the innermost IMU wrapper.
_ORDER = ("TimeOffset",)


def level(
    low: float,
    high: float,
    *,
    identity: float = 0.0,
    resolution: float | None = None,
) -> st.SearchStrategy[float]:
    """Floats in ``[low, high]`` on a grid of ``resolution`` around ``identity``.

    ``identity`` must lie in the interval; it is the simplest value, and shrinking moves
    toward it one grid step at a time (positive deviations before negative ones).
    ``resolution`` defaults to 1/1000 of the interval.
    """
    low, high, identity = float(low), float(high), float(identity)
    if not (math.isfinite(low) and math.isfinite(high) and low <= identity <= high):
        raise PerturbationError(f"need low <= identity <= high, got {low}, {identity}, {high}", field="level")
    resolution = float(resolution) if resolution is not None else max(high - low, 1e-12) / 1000.0
    if not resolution > 0:
        raise PerturbationError(f"resolution must be > 0, got {resolution}", field="resolution")
    k_low = -math.floor((identity - low) / resolution + 1e-9)
    k_high = math.floor((high - identity) / resolution + 1e-9)
    digits = max(0, -math.floor(math.log10(resolution)) + 3)
    return st.integers(k_low, k_high).map(lambda k: round(identity + k * resolution, digits) + 0.0)


def _entry(name: str, fixed: Mapping[str, Any], **levels: st.SearchStrategy) -> st.SearchStrategy[dict]:
    return st.fixed_dictionaries(levels).map(lambda drawn: {"name": name, **dict(fixed), **drawn})


def _axis(axis: Any) -> Any:
    return axis if isinstance(axis, st.SearchStrategy) else st.just(axis)


def imu_bias(
    sensor: str = "accel", max_magnitude: float = 0.25, *, axis: Any = "seed", resolution: float | None = None,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.ImuBias` with ``magnitude`` in [0, max] (m/s^2 or rad/s)."""
    res = resolution or (1e-3 if sensor == "accel" else 1e-4)
    return _entry("ImuBias", {"sensor": sensor}, magnitude=level(0.0, max_magnitude, resolution=res),
                  axis=_axis(axis))


def imu_noise(
    sensor: str = "accel", max_x: float = 2.0, *, min_x: float | None = None, target: str = "measurement",
    resolution: float = 0.01,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.ImuNoise`: density scaled by ``10**x``, ``x`` in
    [min_x, max_x] (min_x defaults to 0 in the data, where noise cannot be removed, and to
    ``-max_x`` in belief)."""
    lo = (0.0 if target == "measurement" else -max_x) if min_x is None else min_x
    return _entry("ImuNoise", {"sensor": sensor, "target": target}, x=level(lo, max_x, resolution=resolution))


def extrinsic_rotation(
    max_angle: float = 2.0, *, axis: Any = "seed", mode: str = "rig", resolution: float = 0.01,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.ExtrinsicRotationError`, ``angle`` in +-max (deg)."""
    return _entry("ExtrinsicRotationError", {"mode": mode},
                  angle=level(-max_angle, max_angle, resolution=resolution), axis=_axis(axis))


def extrinsic_translation(
    max_offset: float = 5.0, *, axis: Any = "seed", mode: str = "rig", resolution: float = 0.01,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.ExtrinsicTranslationError`, ``offset`` in +-max (cm)."""
    return _entry("ExtrinsicTranslationError", {"mode": mode},
                  offset=level(-max_offset, max_offset, resolution=resolution), axis=_axis(axis))


def focal_length(
    min_scale: float = 0.89, max_scale: float = 1.12, *, resolution: float = 1e-3,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.FocalLengthError`, ``scale`` in [min, max] (identity 1)."""
    return _entry("FocalLengthError", {}, scale=level(min_scale, max_scale, identity=1.0, resolution=resolution))


def principal_point(
    max_offset: float = 50.0, *, direction: Any = "seed", resolution: float = 0.1,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.PrincipalPointError`, ``offset`` in +-max (px)."""
    return _entry("PrincipalPointError", {}, offset=level(-max_offset, max_offset, resolution=resolution),
                  direction=_axis(direction))


def distortion(
    min_scale: float = 0.5, max_scale: float = 2.0, *, resolution: float = 0.01,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.DistortionError`, ``k1`` scale in [min, max] (identity 1)."""
    return _entry("DistortionError", {}, scale=level(min_scale, max_scale, identity=1.0, resolution=resolution))


def time_offset(
    max_offset: float = 0.02, *, target: str = "measurement", resolution: float = 1e-4,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.TimeOffset`, ``offset`` in +-max (s)."""
    return _entry("TimeOffset", {"target": target}, offset=level(-max_offset, max_offset, resolution=resolution))


def occlusion(
    max_rate: float = 0.9, *, dynamics: Any = None, max_dynamics: float = 20.0, style: str = "textured",
    resolution: float = 0.005,
) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.Occlusion`: covered fraction ``rate`` in [0, max_rate]
    and dynamic factor ``d`` (default: the paper's levels up to ``max_dynamics``, 1 the
    simplest; or a value or strategy)."""
    if dynamics is None:
        paper = (1.0, 0.5, 2.0, 0.2, 5.0, 0.1, 10.0, 0.05, 20.0)
        dynamics = st.sampled_from([d for d in paper if d <= max_dynamics] or [1.0])
    return _entry("Occlusion", {"style": style}, rate=level(0.0, max_rate, resolution=resolution),
                  dynamics=_axis(dynamics))


def image_noise(max_sigma: float = 20.0, *, resolution: float = 0.1) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.ImageNoise`, ``sigma`` in [0, max] (grey levels)."""
    return _entry("ImageNoise", {}, sigma=level(0.0, max_sigma, resolution=resolution))


def photometric(max_brightness: float = 80.0, *, resolution: float = 1.0) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.Photometric`, ``brightness`` in +-max (grey levels)."""
    return _entry("Photometric", {}, brightness=level(-max_brightness, max_brightness, resolution=resolution))


def motion_blur(max_length: float = 15.0, *, resolution: float = 0.1) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.MotionBlur`, ``length`` in [0, max] (px), angle 0."""
    return _entry("MotionBlur", {}, length=level(0.0, max_length, resolution=resolution))


def frame_drop(max_rate: float = 0.5, *, resolution: float = 0.005) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.FrameDrop`, drop probability in [0, max] (< 1)."""
    return _entry("FrameDrop", {}, rate=level(0.0, min(max_rate, 0.99), resolution=resolution))


def imu_gap(max_duration: float = 1.0, *, start: Any = None, resolution: float = 0.01) -> st.SearchStrategy[dict]:
    """:class:`~vio_gym.wrappers.ImuGap`, ``duration`` in [0, max] (s), start drawn by the seed."""
    return _entry("ImuGap", {"start": start}, duration=level(0.0, max_duration, resolution=resolution))


#: The strategy of each perturbation, by the name a spec uses.
STRATEGIES = {
    "ImuBias": imu_bias, "ImuNoise": imu_noise, "ExtrinsicRotationError": extrinsic_rotation,
    "ExtrinsicTranslationError": extrinsic_translation, "FocalLengthError": focal_length,
    "PrincipalPointError": principal_point, "DistortionError": distortion, "TimeOffset": time_offset,
    "Occlusion": occlusion, "ImageNoise": image_noise, "Photometric": photometric,
    "MotionBlur": motion_blur, "FrameDrop": frame_drop, "ImuGap": imu_gap,
}


def perturbation(name: str, **bounds: Any) -> st.SearchStrategy[dict]:
    """The strategy of perturbation ``name`` (see :data:`STRATEGIES`) with its bounds."""
    if name not in STRATEGIES:
        from vio_gym.wrappers.spec import _suggest

        raise PerturbationError(f"no strategy for {name!r}{_suggest(name, list(STRATEGIES))}", field="name")
    return STRATEGIES[name](**bounds)


def perturbations(*entries: st.SearchStrategy[dict]) -> st.SearchStrategy[list[dict]]:
    """A stack drawing one entry from each strategy, identity entries left out.

    The simplest stack is ``[]`` (no perturbation). Entries are ordered so the stack can
    be built (``TimeOffset`` innermost).
    """
    def build(drawn: tuple[dict, ...]) -> list[dict]:
        kept = [e for e in drawn if not is_identity(e)]
        return sorted(kept, key=lambda e: 0 if e["name"] in _ORDER else 1)

    return st.tuples(*entries).map(build)


def seeds(max_seed: int = 2) -> st.SearchStrategy[int]:
    """Episode seeds 0..max_seed (0 simplest); with ``axis="seed"`` they choose directions."""
    return st.integers(0, int(max_seed))


#: The argument holding each perturbation's level (the one identity is judged on).
LEVELS = {
    "ImuBias": ("magnitude",), "ImuNoise": ("x",), "ExtrinsicRotationError": ("angle",),
    "ExtrinsicTranslationError": ("offset",), "FocalLengthError": ("scale",), "PrincipalPointError": ("offset",),
    "DistortionError": ("scale",), "TimeOffset": ("offset",), "Occlusion": ("rate",), "ImageNoise": ("sigma",),
    "Photometric": ("brightness", "contrast", "gamma"), "MotionBlur": ("length",), "FrameDrop": ("rate",),
    "ImuGap": ("duration",),
}


def is_identity(entry: Mapping[str, Any]) -> bool:
    """True if a spec entry leaves data and belief unchanged (its levels at identity)."""
    name = entry["name"]
    for arg in LEVELS.get(name, ()):
        if arg in entry and float(entry[arg]) != identity_of(name, arg):
            return False
    if name == "ImuBias" and entry.get("magnitude") is None:
        return False  # a bias given by x is never zero
    return True
