"""The synthetic subterranean tunnel: procedural, deterministic from a seed, exact truth.

``open_sequence("tunnel", seed=0, duration=60.0, **params)`` returns a
:class:`SyntheticSequence` (id ``synthetic/tunnel``); the catalog opens it as
``vio_gym.data.open_sequence("synthetic/tunnel", ...)``. Presets: ``tunnel`` (a drift with
a few bends), ``straight``, ``winding`` (frequent sharp bends, narrower) and ``dark`` (a
weak lamp: low light, high gain, much more noise). See :mod:`.sequence` for the options
(``imu_noise``, ``imu_bias``, ``gyro_bias``, ``accel_bias``, ``image_noise``,
``gt_frame``, ``cache``) and :class:`.presets.SynthParams` for the parameters.

Example:
    >>> from vio_gym.data import open_sequence
    >>> seq = open_sequence("synthetic/straight", seed=1, duration=2.0)
    >>> seq.id, len(seq), seq.imu.shape
    ('synthetic/straight', 41, (401, 7))
"""

from __future__ import annotations

from typing import Any

from vio_gym.data.synthetic.presets import PRESETS, SynthParams, preset
from vio_gym.data.synthetic.sequence import GT_OFFSET, SyntheticSequence, rig_calibration

__all__ = ["sequence_names", "open_sequence", "SyntheticSequence", "SynthParams", "PRESETS",
           "preset", "rig_calibration", "GT_OFFSET"]


def sequence_names() -> list[str]:
    """Names of the presets: ``["dark", "straight", "tunnel", "winding"]``."""
    return sorted(PRESETS)


def open_sequence(name: str, seed: int = 0, duration: float = 60.0, **params: Any) -> SyntheticSequence:
    """Open preset ``name`` (see :class:`SyntheticSequence` for the options)."""
    return SyntheticSequence(name, seed=seed, duration=duration, **params)
