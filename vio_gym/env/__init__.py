"""The environment: a sequence as a Gymnasium ``Env``, one stereo frame per step.

Importing this package registers the gymnasium ids (``vio_gym/SyntheticTunnel-v0`` ...);
the heavier classes load on first use.
"""

from __future__ import annotations

from typing import Any

from vio_gym.env.registration import (  # noqa: F401
    register_catalog,
    register_sequence,
    registered_ids,
)

_LAZY = {
    "VioEnv": "vio_gym.env.vio_env",
    "FailureRule": "vio_gym.env.failure",
    "Failure": "vio_gym.env.failure",
    "EpisodeRecord": "vio_gym.env.record",
    "PaddedImu": "vio_gym.env.padded_imu",
    "unpad_imu": "vio_gym.env.padded_imu",
    "PoseSpace": "vio_gym.env.spaces",
    "make_env": "vio_gym.env.factory",
}

__all__ = ["registered_ids", "register_sequence", "register_catalog", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
