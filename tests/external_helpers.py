"""Shared by the orbslam3/external tests: a calibration with known values, perturbed beliefs."""

from __future__ import annotations

from typing import Any

import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration, ImuCalibration
from vio_gym.geometry import make_T

R_B_C = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def known_calibration(model: str = "radtan") -> Calibration:
    """Two 640x480 cameras 10 cm apart along body y, EuRoC-like IMU, 2.5 ms time offset."""
    dist = {"radtan": [(-0.1, 0.02, 0.001, -0.002), (-0.11, 0.021, 0.0005, -0.001)],
            "equidistant": [(0.01, -0.002, 0.0003, -0.00004), (0.011, -0.0021, 0.00031, -0.00005)]}[model]
    cams = (
        CameraCalibration(640, 480, (400.5, 401.25, 320.125, 240.0625), model, dist[0],
                          make_T(R_B_C, [0.1, 0.05, -0.02]), name="cam0"),
        CameraCalibration(640, 480, (399.75, 400.5, 318.5, 241.25), model, dist[1],
                          make_T(R_B_C, [0.1, -0.05, -0.02]), name="cam1"),
    )
    imu = ImuCalibration(rate=200.0, gyro_noise_density=1.7e-4, gyro_random_walk=1.9e-5,
                         accel_noise_density=2.0e-3, accel_random_walk=3.0e-3)
    return Calibration(cams, imu, time_offset=0.0025)


def believed(perturbation: dict[str, Any] | None, model: str = "radtan") -> Calibration:
    """The calibration a belief wrapper hands out over the tiny env (seed 0)."""
    from vio_gym.wrappers import perturb
    from vio_gym.wrappers.testing import tiny_env

    env = tiny_env(frames=3, distortion_model=model)
    if perturbation:
        env = perturb(env, [perturbation])
    _, info = env.reset(seed=0)
    return info["calibration"]


def flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings/lists -> ``{"a.b[0].c": leaf}``; a list of numbers stays one leaf."""
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(d, list) and d and all(isinstance(x, dict) for x in d):
        for i, v in enumerate(d):
            out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = d
    return out


def changed_keys(a: dict[str, Any], b: dict[str, Any]) -> set[str]:
    keys = set(a) | set(b)
    return {k for k in keys if not _equal(a.get(k), b.get(k))}


def _equal(x: Any, y: Any) -> bool:
    try:
        a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-12, atol=1e-12))
    except (TypeError, ValueError):
        return x == y
