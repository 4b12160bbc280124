"""Perturbations as Gymnasium wrappers, each stating its target: measurement or belief.

Measurement (the data changes): :class:`ImuBias`, :class:`ImuNoise` (``target=
"measurement"``), :class:`TimeOffset`, :class:`ImuGap`, :class:`Occlusion`,
:class:`Photometric`, :class:`ImageNoise`, :class:`MotionBlur`, :class:`FrameDrop`.
Belief (the calibration the agent is handed changes, the data stays true):
:class:`ExtrinsicRotationError`, :class:`ExtrinsicTranslationError`,
:class:`FocalLengthError`, :class:`PrincipalPointError`, :class:`DistortionError`,
:class:`ImuNoise` (``target="belief"``), :class:`TimeOffset` (``target="belief"``).

Every wrapper may carry a schedule (onset, window, ramp, pulses, a profile:
:mod:`vio_gym.wrappers.schedule`); without one it is constant. A belief wrapper scheduled
mid-run models the world changing under the fixed belief (each says how).

Every wrapper records its constructor arguments, so ``env.spec`` (and
:func:`perturbation_spec`) rebuild the stack; :func:`perturb` builds one from a list, a
mapping or a YAML file. The paper's level tables are in ``scenarios/levels/paper.yaml``
(:func:`load_levels`).
"""

from vio_gym.wrappers.base import BELIEF, MEASUREMENT, PerturbationWrapper
from vio_gym.wrappers.calibration import (
    DistortionError,
    ExtrinsicRotationError,
    ExtrinsicTranslationError,
    FocalLengthError,
    PrincipalPointError,
)
from vio_gym.wrappers.image import FrameDrop, ImageNoise, MotionBlur, Photometric
from vio_gym.wrappers.imu import (
    NOMINAL_ACCEL_BIAS,
    NOMINAL_ACCEL_NOISE,
    NOMINAL_GYRO_BIAS,
    ImuBias,
    ImuGap,
    ImuNoise,
    TimeOffset,
)
from vio_gym.wrappers.occlusion import Occlusion
from vio_gym.wrappers.schedule import Event, LiveSchedule, Schedule, events_of, schedule_of
from vio_gym.wrappers.spec import (
    PERTURBATIONS,
    LevelTable,
    load_levels,
    parse_spec,
    perturb,
    perturbation_spec,
)

__all__ = [
    "BELIEF", "MEASUREMENT", "PERTURBATIONS", "NOMINAL_ACCEL_BIAS", "NOMINAL_ACCEL_NOISE",
    "NOMINAL_GYRO_BIAS", "PerturbationWrapper", "ImuBias", "ImuNoise", "TimeOffset", "ImuGap",
    "ExtrinsicRotationError", "ExtrinsicTranslationError", "FocalLengthError",
    "PrincipalPointError", "DistortionError", "Occlusion", "Photometric", "ImageNoise",
    "MotionBlur", "FrameDrop", "LevelTable", "load_levels", "parse_spec", "perturb",
    "perturbation_spec", "Event", "Schedule", "LiveSchedule", "events_of", "schedule_of",
]
