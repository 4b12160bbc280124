"""Belief perturbations: the calibration handed to the agent is wrong, the data stays true.

Each wrapper replaces ``info["calibration"]`` at reset with a changed copy (built with
``Calibration.with_camera`` / ``CameraCalibration.replace``) of the calibration it
receives, so several belief errors compose. Directions follow the paper's seeds: reset
seeds 0, 1, 2 choose the x, y, z axis (of the camera frame, OpenCV: x right, y down,
z forward) or the +u, +v, diagonal image direction; ``"random"`` draws a unit vector.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration
from vio_gym.geometry import inv_T
from vio_gym.wrappers.base import (
    BELIEF,
    PerturbationWrapper,
    camera_indices,
    check_axis_spec,
    check_cameras,
    check_choice,
    check_number,
)

RIG = "rig"
PER_CAMERA = "per_camera"


class _BeliefWrapper(PerturbationWrapper):
    target = BELIEF


class ExtrinsicRotationError(_BeliefWrapper):
    """Rotate the believed camera-IMU extrinsic ``T_B_C`` by ``angle`` degrees (belief).

    ``mode="rig"`` (default): the stereo rig turns as one rigid body about the optical
    centre of camera 0, axis in camera 0's frame: ``T_B_Ci' = T_B_C0 @ dT @ T_C0_Ci``, so
    the believed stereo extrinsic ``T_C0_C1`` stays true. ``mode="per_camera"``: each
    camera in ``cameras`` turns about its own centre, ``T_B_Ci' = T_B_Ci @ dT``. Either
    way the rotation between believed and true ``T_B_C`` is exactly ``angle``.

    Args:
        env: environment whose reset info holds ``calibration``.
        angle: degrees, within +-180 (the paper: 0, +-0.4, ..., +-2.0).
        axis: ``"seed"``, ``"random"``, ``"x"``/``"-z"``/..., or a 3-vector (camera frame).
        mode: ``"rig"`` or ``"per_camera"``.
        cameras: ``"all"`` or camera indices (``per_camera`` mode).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = ExtrinsicRotationError(tiny_env(), angle=2.0, axis="y")
        >>> _, info = env.reset(seed=0)
        >>> true = env.true_calibration.cameras[0].T_B_C[:3, :3]
        >>> seen = info["calibration"].cameras[0].T_B_C[:3, :3]
        >>> round(float(np.degrees(Rotation.from_matrix(true.T @ seen).magnitude())), 9)
        2.0
    """

    def __init__(
        self,
        env: gym.Env,
        angle: float = 0.0,
        axis: str | list[float] = "seed",
        mode: str = RIG,
        cameras: str | list[int] = "all",
    ) -> None:
        angle = check_number(angle, "angle", low=-180.0, high=180.0)
        axis, mode, cameras = _check_extrinsic_args(axis, mode, cameras)
        super().__init__(env, angle=angle, axis=axis, mode=mode, cameras=cameras)
        self.angle = angle
        self._axis_spec = axis
        self.mode = mode
        self.cameras = cameras
        self.rotation = np.eye(3)

    def _start(self, obs, info) -> None:
        u = self.axis(self._axis_spec)
        self.rotation = Rotation.from_rotvec(np.radians(self.angle) * u).as_matrix()

    def _believe(self, calibration: Calibration) -> Calibration:
        if self.angle == 0.0:
            return calibration
        dT = np.eye(4)
        dT[:3, :3] = self.rotation
        if self.mode == RIG:
            T_B_C0 = calibration.cameras[0].T_B_C
            T_C0_B = inv_T(T_B_C0)
            new = [T_B_C0 @ dT @ (T_C0_B @ c.T_B_C) for c in calibration.cameras]
        else:
            chosen = set(camera_indices(self.cameras, calibration))
            new = [c.T_B_C @ dT if i in chosen else c.T_B_C for i, c in enumerate(calibration.cameras)]
        return _set_extrinsics(calibration, new)


class ExtrinsicTranslationError(_BeliefWrapper):
    """Shift the believed camera position in ``T_B_C`` by ``offset`` centimetres (belief).

    The shift is along ``axis`` in camera 0's frame (``mode="rig"``, default: every camera
    moves by the same body-frame vector, the stereo extrinsic stays true) or in each
    chosen camera's own frame (``mode="per_camera"``).

    Args:
        env: environment whose reset info holds ``calibration``.
        offset: centimetres, within +-100 (the paper: 0, +-1, ..., +-5).
        axis: ``"seed"``, ``"random"``, ``"x"``/``"-z"``/..., or a 3-vector (camera frame).
        mode: ``"rig"`` or ``"per_camera"``.
        cameras: ``"all"`` or camera indices (``per_camera`` mode).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = ExtrinsicTranslationError(tiny_env(), offset=3.0, axis="x")
        >>> _, info = env.reset(seed=0)
        >>> d = info["calibration"].cameras[1].T_B_C[:3, 3] - env.true_calibration.cameras[1].T_B_C[:3, 3]
        >>> round(float(np.linalg.norm(d)), 9)
        0.03
    """

    def __init__(
        self,
        env: gym.Env,
        offset: float = 0.0,
        axis: str | list[float] = "seed",
        mode: str = RIG,
        cameras: str | list[int] = "all",
    ) -> None:
        offset = check_number(offset, "offset", low=-100.0, high=100.0)
        axis, mode, cameras = _check_extrinsic_args(axis, mode, cameras)
        super().__init__(env, offset=offset, axis=axis, mode=mode, cameras=cameras)
        self.offset = offset
        self._axis_spec = axis
        self.mode = mode
        self.cameras = cameras
        self.direction = np.zeros(3)

    def _start(self, obs, info) -> None:
        self.direction = self.axis(self._axis_spec)

    def _believe(self, calibration: Calibration) -> Calibration:
        if self.offset == 0.0:
            return calibration
        metres = self.offset / 100.0
        new = []
        chosen = set(camera_indices(self.cameras, calibration))
        R0 = calibration.cameras[0].T_B_C[:3, :3]
        for i, c in enumerate(calibration.cameras):
            T = c.T_B_C.copy()
            if self.mode == RIG:
                T[:3, 3] += metres * (R0 @ self.direction)
            elif i in chosen:
                T[:3, 3] += metres * (T[:3, :3] @ self.direction)
            new.append(T)
        return _set_extrinsics(calibration, new)


class FocalLengthError(_BeliefWrapper):
    """Scale the believed focal lengths ``fx, fy`` by ``scale`` (belief).

    Args:
        env: environment whose reset info holds ``calibration``.
        scale: positive factor, at most 10 (the paper: 0.89 ... 1.12).
        cameras: ``"all"`` (default) or camera indices.

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = FocalLengthError(tiny_env(), scale=1.05)
        >>> _, info = env.reset(seed=0)
        >>> info["calibration"].cameras[0].intrinsics[0] / env.true_calibration.cameras[0].intrinsics[0]
        1.05
    """

    def __init__(self, env: gym.Env, scale: float = 1.0, cameras: str | list[int] = "all") -> None:
        scale = check_number(scale, "scale", low=0.0, high=10.0, low_open=True)
        cameras = check_cameras(cameras)
        super().__init__(env, scale=scale, cameras=cameras)
        self.scale = scale
        self.cameras = cameras

    def _believe(self, calibration: Calibration) -> Calibration:
        if self.scale == 1.0:
            return calibration
        for i in camera_indices(self.cameras, calibration):
            cam = calibration.cameras[i]
            fx, fy, cx, cy = cam.intrinsics
            cam = cam.replace(intrinsics=(fx * self.scale, fy * self.scale, cx, cy))
            calibration = calibration.with_camera(i, cam)
        return calibration


class PrincipalPointError(_BeliefWrapper):
    """Move the believed principal point ``(cx, cy)`` by ``offset`` pixels (belief).

    The move is along ``direction``: ``"seed"`` (reset seeds 0, 1, 2: +u, +v, the (+u, +v)
    diagonal), ``"random"``, ``"u"``/``"-v"``, or a 2-vector (normalised).

    Args:
        env: environment whose reset info holds ``calibration``.
        offset: pixels, within +-1000 (the paper: 0, +-10, ..., +-50).
        direction: image direction (see above).
        cameras: ``"all"`` (default) or camera indices.

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = PrincipalPointError(tiny_env(), offset=-20.0, direction="v")
        >>> _, info = env.reset(seed=0)
        >>> info["calibration"].cameras[0].intrinsics[3] - env.true_calibration.cameras[0].intrinsics[3]
        -20.0
    """

    def __init__(
        self,
        env: gym.Env,
        offset: float = 0.0,
        direction: str | list[float] = "seed",
        cameras: str | list[int] = "all",
    ) -> None:
        offset = check_number(offset, "offset", low=-1000.0, high=1000.0)
        direction = check_axis_spec(direction, dim=2, field="direction")
        cameras = check_cameras(cameras)
        super().__init__(env, offset=offset, direction=direction, cameras=cameras)
        self.offset = offset
        self._direction_spec = direction
        self.cameras = cameras
        self.direction = np.zeros(2)

    def _start(self, obs, info) -> None:
        self.direction = self.axis(self._direction_spec, dim=2)

    def _believe(self, calibration: Calibration) -> Calibration:
        if self.offset == 0.0:
            return calibration
        du, dv = self.offset * self.direction
        for i in camera_indices(self.cameras, calibration):
            cam = calibration.cameras[i]
            fx, fy, cx, cy = cam.intrinsics
            calibration = calibration.with_camera(i, cam.replace(intrinsics=(fx, fy, cx + du, cy + dv)))
        return calibration


class DistortionError(_BeliefWrapper):
    """Scale the believed first distortion coefficient ``k1`` by ``scale`` (belief).

    ``k1`` is the first coefficient of either model: radtan's ``k1`` (of k1 k2 p1 p2) and
    equidistant's ``k1`` (of k1 k2 k3 k4; Sevensense files number it k2, the first stored
    value). A camera without distortion (model ``"none"``, or ``k1 = 0``) is unchanged.

    Args:
        env: environment whose reset info holds ``calibration``.
        scale: factor >= 0, at most 10 (the paper: 0.5 ... 2).
        cameras: ``"all"`` (default) or camera indices.

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = DistortionError(tiny_env(), scale=2.0)
        >>> _, info = env.reset(seed=0)
        >>> info["calibration"].cameras[0].distortion[0] / env.true_calibration.cameras[0].distortion[0]
        2.0
    """

    def __init__(self, env: gym.Env, scale: float = 1.0, cameras: str | list[int] = "all") -> None:
        scale = check_number(scale, "scale", low=0.0, high=10.0)
        cameras = check_cameras(cameras)
        super().__init__(env, scale=scale, cameras=cameras)
        self.scale = scale
        self.cameras = cameras

    def _believe(self, calibration: Calibration) -> Calibration:
        if self.scale == 1.0:
            return calibration
        for i in camera_indices(self.cameras, calibration):
            cam = calibration.cameras[i]
            if not cam.distortion:
                gym.logger.warn(f"DistortionError: {cam.name} has no distortion model; unchanged")
                continue
            dist = (cam.distortion[0] * self.scale,) + tuple(cam.distortion[1:])
            calibration = calibration.with_camera(i, cam.replace(distortion=dist))
        return calibration


def _check_extrinsic_args(axis, mode, cameras) -> tuple:
    """The validated ``(axis, mode, cameras)`` of the two extrinsic wrappers."""
    axis = check_axis_spec(axis, dim=3)
    check_choice(mode, "mode", (RIG, PER_CAMERA))
    return axis, mode, check_cameras(cameras)


def _set_extrinsics(calibration: Calibration, T_B_Cs: list[np.ndarray]) -> Calibration:
    for i, T in enumerate(T_B_Cs):
        T = np.array(T, dtype=np.float64)
        T[3] = (0.0, 0.0, 0.0, 1.0)
        calibration = calibration.with_camera(i, calibration.cameras[i].replace(T_B_C=T))
    return calibration
