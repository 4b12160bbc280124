"""Named presets of the synthetic tunnel: geometry, motion, light, camera and IMU values.

Every value is a plain number in SI units so a preset (and any override of it) is small,
serialisable and part of the cache key. ``open_sequence(name, **params)`` accepts any
field of :class:`SynthParams` as a keyword.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from vio_gym.errors import SequenceError


@dataclass(frozen=True)
class SynthParams:
    """All parameters of a synthetic sequence (SI units, angles in degrees).

    Geometry: the tunnel is a chain of straight drifts of an elliptic-arch cross-section
    (half-width ``half_width``, arch semi-axis ``arch_height`` centred ``arch_center`` above
    a flat floor), joined at bends of up to ``max_turn_deg`` per joint; ``bend_rate`` is the
    probability that a joint starts a bend. Each drift's width and arch height vary by up
    to ``profile_variation`` (a fraction) around the nominal ones, which leaves steps in the
    rock at the joints.

    A ventilation duct (a ribbed cylinder of radius ``duct_radius``) hangs along the
    drift, ``duct_offset`` left of the axis at height ``duct_height``.

    Motion: a legged robot walking ``speed_min``..``speed_max`` m/s along the drift,
    ``body_height`` above the floor, with a gait of ``gait_freq_min``..``gait_freq_max`` Hz
    (frequency grows with speed) giving vertical bob, lateral sway, roll and pitch.

    Camera: ``width`` x ``height`` pinhole (``focal``, ``cx``, ``cy``) with distortion
    ``distortion_model`` (``radtan``: coefficients ``k1 k2 0 0``; ``equidistant``, the
    Alphasense factory model: ``k1 k2 0 0`` on the angle), stereo ``baseline`` along the
    camera x axis, both cameras pitched down by ``camera_pitch_deg``.

    Light: a headlamp of relative power ``light_power`` at the rig with beam half-angle
    ``beam_deg``, ``ambient`` light, sensor ``read_noise`` and ``shot_noise`` (in linear
    full-scale units) and ``gain``.
    """

    # geometry
    half_width: float = 2.2
    arch_height: float = 2.5
    arch_center: float = 1.1
    segment_min: float = 5.0
    segment_max: float = 14.0
    max_turn_deg: float = 14.0
    bend_rate: float = 0.35
    profile_variation: float = 0.06
    # ventilation duct under the roof (radius 0: none)
    duct_radius: float = 0.28
    duct_offset: float = 1.0
    duct_height: float = 2.7
    # texture
    smooth_fraction: float = 0.25
    mesh_fraction: float = 0.15
    # motion
    speed_min: float = 0.5
    speed_max: float = 1.0
    body_height: float = 0.55
    lateral_offset: float = 0.35
    gait_freq_min: float = 1.5
    gait_freq_max: float = 3.0
    bob_amplitude: float = 0.010
    sway_amplitude: float = 0.012
    roll_amplitude_deg: float = 1.2
    pitch_amplitude_deg: float = 0.8
    yaw_amplitude_deg: float = 1.0
    standstill: float = 0.0
    # light and sensor
    light_power: float = 1.0
    beam_deg: float = 38.0
    ambient: float = 0.004
    gain: float = 1.0
    read_noise: float = 0.0012
    shot_noise: float = 0.0005
    # camera (Alphasense-like)
    width: int = 720
    height: int = 540
    focal: float = 350.0
    cx: float = 357.6
    cy: float = 271.3
    distortion_model: str = "radtan"
    k1: float = -0.045
    k2: float = 0.008
    baseline: float = 0.11
    camera_pitch_deg: float = 6.0
    # IMU (values in continuous-time Kalibr units; EuRoC-like ADIS16448 magnitudes)
    imu_rate: float = 200.0
    camera_rate: float = 20.0
    gyro_noise_density: float = 1.7e-4
    gyro_random_walk: float = 1.9e-5
    accel_noise_density: float = 2.0e-3
    accel_random_walk: float = 3.0e-3
    gyro_bias_sigma: float = 2.0e-3
    accel_bias_sigma: float = 3.0e-2

    def replace(self, **changes: Any) -> SynthParams:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_BASE = SynthParams()

PRESETS: dict[str, SynthParams] = {
    # the default: a mine drift with a few bends
    "tunnel": _BASE,
    # one straight drift: the easy case
    "straight": _BASE.replace(max_turn_deg=0.0, bend_rate=0.0, lateral_offset=0.2),
    # frequent, sharper bends and a narrower drift
    "winding": _BASE.replace(
        half_width=1.9, arch_height=2.3, max_turn_deg=20.0, bend_rate=0.75,
        segment_min=4.0, segment_max=9.0, lateral_offset=0.25,
        duct_radius=0.25, duct_offset=0.7, duct_height=2.6,
    ),
    # the tunnel with a weak lamp: 8x less light, 3x gain (same sensor: SNR ~3x lower,
    # output noise ~2x higher)
    "dark": _BASE.replace(light_power=0.12, ambient=0.0003, gain=3.0, read_noise=0.0015),
}

PARAM_NAMES = frozenset(f.name for f in dataclasses.fields(SynthParams))


def preset(name: str, **overrides: Any) -> SynthParams:
    """The preset ``name`` with keyword overrides (unknown keys raise SequenceError)."""
    if name not in PRESETS:
        raise SequenceError(
            f"unknown synthetic preset {name!r}; known: {', '.join(sorted(PRESETS))}",
            field="preset",
        )
    unknown = set(overrides) - PARAM_NAMES
    if unknown:
        raise SequenceError(f"unknown synthetic parameter(s) {sorted(unknown)}", field="params")
    base = PRESETS[name]
    cast: dict[str, Any] = {}
    for key, value in overrides.items():
        want = type(getattr(base, key))
        try:
            cast[key] = want(value)
        except (TypeError, ValueError):
            raise SequenceError(f"expected a {want.__name__}, got {value!r}", field=key) from None
    params = base.replace(**cast)
    _validate(params)
    return params


def _duct_fits(p: SynthParams) -> bool:
    """The duct lies inside the arch (with 5 cm to spare) and well above the rig."""
    ang = np.linspace(0, 2 * np.pi, 64)
    y = p.duct_offset + (p.duct_radius + 0.05) * np.cos(ang)
    z = p.duct_height + (p.duct_radius + 0.05) * np.sin(ang)
    shrink = 1.0 - p.profile_variation  # the smallest cross-section of any segment
    inside = (y / (shrink * p.half_width)) ** 2 + ((z - p.arch_center) / (shrink * p.arch_height)) ** 2 < 1.0
    return bool(np.all(inside) and p.duct_height - p.duct_radius > p.body_height + 0.8)


def _validate(p: SynthParams) -> None:
    checks = [
        ("half_width", p.half_width > 0.5),
        ("arch_height", p.arch_height > p.arch_center + 0.3),
        ("arch_center", 0 <= p.arch_center < p.arch_height),
        ("segment_min", 0 < p.segment_min <= p.segment_max),
        ("speed_min", 0 < p.speed_min <= p.speed_max <= 3.0),
        ("body_height", 0.1 < p.body_height < p.arch_center + p.arch_height - 0.3),
        ("gait_freq_min", 0 < p.gait_freq_min <= p.gait_freq_max < 10.0),
        ("max_turn_deg", 0 <= p.max_turn_deg <= 40.0),
        ("bend_rate", 0 <= p.bend_rate <= 1.0),
        ("width", p.width >= 16),
        ("height", p.height >= 16),
        ("focal", p.focal > 0),
        ("baseline", p.baseline > 0),
        ("imu_rate", p.imu_rate > 0 and p.imu_rate >= p.camera_rate),
        ("camera_rate", p.camera_rate > 0),
        ("light_power", p.light_power >= 0),
        ("gain", p.gain > 0),
        ("standstill", p.standstill >= 0),
        ("distortion_model", p.distortion_model in ("radtan", "equidistant", "none")),
        ("duct_radius", p.duct_radius == 0 or _duct_fits(p)),
        # the rig must stay well inside the drift (bends cut corners by up to ~0.3 m)
        ("lateral_offset", p.lateral_offset + p.sway_amplitude
         < 0.6 * (1.0 - p.profile_variation) * p.half_width - 0.3),
        ("profile_variation", 0 <= p.profile_variation <= 0.2),
    ]
    for name, ok in checks:
        if not ok:
            raise SequenceError(f"invalid value {getattr(p, name)!r}", field=name)
    for name in ("gyro_noise_density", "gyro_random_walk", "accel_noise_density",
                 "accel_random_walk", "gyro_bias_sigma", "accel_bias_sigma", "read_noise",
                 "shot_noise", "ambient", "lateral_offset", "bob_amplitude", "sway_amplitude"):
        if not getattr(p, name) >= 0:
            raise SequenceError(f"must not be negative, got {getattr(p, name)!r}", field=name)
