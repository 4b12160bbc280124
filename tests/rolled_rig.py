"""A rolled second camera for tests: cam1's image turned 180 deg, its calibration to match.

The Alphasense Core (CERBERUS) mounts the second camera of a pair upside down. Turning
an image by 180 deg maps pixel ``(u, v)`` to ``(W-1-u, H-1-v)``; the camera that takes the
turned image is the original rolled by 180 deg about its optical axis (``x, y -> -x, -y``):
``T_B_C`` gains ``Rz(pi)``, the principal point moves to ``(W-1-cx, H-1-cy)``, radtan's
tangential coefficients change sign (radial and equidistant terms are even in ``(x, y)``).
``test_rolled_camera_projects_onto_the_turned_pixels`` checks the transform.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.geometry import make_T, so3_exp

ROLL_180 = make_T(np.diag([-1.0, -1.0, 1.0]), np.zeros(3))


def rolled_camera(cam: CameraCalibration) -> CameraCalibration:
    """The camera that sees ``cam``'s image turned by 180 deg."""
    fx, fy, cx, cy = cam.intrinsics
    d = cam.distortion
    if cam.distortion_model == "radtan":
        d = (d[0], d[1], -d[2], -d[3])
    return cam.replace(intrinsics=(fx, fy, cam.width - 1 - cx, cam.height - 1 - cy), distortion=d,
                       T_B_C=cam.T_B_C @ ROLL_180)


def rolled_calibration(calibration: Calibration, camera: int = 1) -> Calibration:
    return calibration.with_camera(camera, rolled_camera(calibration.cameras[camera]))


def turn_image(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(img[::-1, ::-1])


class RolledCam1(gym.Wrapper):
    """cam1 mounted upside down: its images turned by 180 deg and the calibration given to
    the agent transformed to match (data and belief change together: a different rig,
    not a calibration error)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        info = dict(info)
        info["calibration"] = rolled_calibration(info["calibration"])
        return self._turn(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._turn(obs), reward, terminated, truncated, info

    @staticmethod
    def _turn(obs):
        obs = dict(obs)
        obs["cam1"] = turn_image(obs["cam1"])
        return obs


class NudgedCam1(gym.Wrapper):
    """The same rig to numerical precision: cam1's believed extrinsic turned by ``eps`` rad
    about its x axis (a reference run that differs from the plain one only by rounding)."""

    def __init__(self, env, eps: float) -> None:
        super().__init__(env)
        self.eps = eps

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        info = dict(info)
        cal = info["calibration"]
        cam = cal.cameras[1]
        turn = make_T(so3_exp([self.eps, 0.0, 0.0]), np.zeros(3))
        info["calibration"] = cal.with_camera(1, cam.replace(T_B_C=cam.T_B_C @ turn))
        return obs, info
