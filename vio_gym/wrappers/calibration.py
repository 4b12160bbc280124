"""Belief perturbations: the calibration handed to the agent is wrong, the data stays true.

Each wrapper replaces ``info["calibration"]`` at reset with a changed copy (built with
``Calibration.with_camera`` / ``CameraCalibration.replace``) of the calibration it
receives, so several belief errors compose. Directions follow the paper's seeds: reset
seeds 0, 1, 2 choose the x, y, z axis (of the camera frame, OpenCV: x right, y down,
z forward) or the +u, +v, diagonal image direction; ``"random"`` draws a unit vector.

Scheduled (``schedule``, :mod:`vio_gym.wrappers.schedule`): the belief is handed out once,
at reset, so an error that appears mid-run is modelled as the *world* changing under the
fixed, nominal belief. The agent's calibration stays the true one of the data, and from
the onset the images are what the cameras would deliver had their true parameters
changed the other way: where the constant wrapper makes the agent believe ``X + e``
about a true ``X``, the scheduled one makes the truth ``X - e`` (a rotation ``dT``
becomes ``dT^-1``, a focal scale ``s`` becomes ``1/s``, a principal point offset ``+d``
becomes ``-d``), at ``factor(t)`` of the level, so the estimator, which unprojects
what it sees with what it believes, meets the same inconsistency: the same bearings,
exactly, for rotations, focal lengths and principal points (to first order for ``k1``). How each camera's
images change:

- a change of intrinsics or distortion, or a pure rotation of a camera about its own
  optical centre, is an exact image remap (undistort with the new camera, rotate, project
  with the old; bilinear, the border replicated), on any sequence, composing with the
  image wrappers inside;
- a camera that moves (a translation; camera 1 of a rig rotating about camera 0's centre)
  changes the image by depth: it is re-rendered where the sequence has geometry (the
  synthetic tunnel renders on the fly), which must then come before (inside) the image
  wrappers. Without geometry a translation raises an error; a rig rotation warps camera 1
  by its rotation only (its centre's move, ``angle x baseline``, 2 mm for 1 deg over 11 cm,
  is left out: the parallax it would add is 2 mm / depth, 0.1 px at 10 m for 500 px focal).
"""

from __future__ import annotations

import copy
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from scipy.spatial.transform import Rotation

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.errors import PerturbationError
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


_IMAGE_WRAPPERS = ("Occlusion", "Photometric", "ImageNoise", "MotionBlur")


class _BeliefWrapper(PerturbationWrapper):
    target = BELIEF
    #: the world change moves a camera's centre (translation): re-render or refuse
    _moves_centre = False

    # -- scheduled: the world changes under the nominal belief --------------------------
    def _world(self, calibration: Calibration, factor: float) -> Calibration:
        """The true calibration after the world changed by ``factor`` of the level (the
        inverse of :meth:`_believe`'s change, at ``factor``)."""
        raise NotImplementedError

    def _start(self, obs, info) -> None:
        if self.scheduled:
            self._world_setup()

    def _world_setup(self) -> None:
        """Reset, scheduled: decide how the changed images are made (remap or re-render)."""
        seq = self.env.unwrapped.sequence
        self._maps: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}
        self._geometry = callable(getattr(seq, "render_view", None)) and hasattr(seq, "_renderer")
        self._render = False
        if self._moves_centre or (isinstance(self, ExtrinsicRotationError) and self.mode == RIG):
            inner = [type(w).__name__ for w in _stack(self.env)
                     if type(w).__name__ in _IMAGE_WRAPPERS
                     or (isinstance(w, _BeliefWrapper) and w.scheduled)]
            if self._geometry and not inner:
                self._render = True
            elif self._moves_centre:
                why = (f"{seq.id!r} has no geometry (the synthetic tunnel has)" if not self._geometry
                       else f"it must come before (inside) {inner[0]}, whose changes a re-rendering "
                            "would undo")
                raise PerturbationError(
                    f"scheduled, a camera translation changes the images by depth, so they are "
                    f"re-rendered from the scene; {why}", field=type(self).__name__)

    def _observe(self, obs):
        if not self.scheduled:
            return obs
        f = self.factor_at(obs["t"])
        if f == 0.0:
            return obs
        true = self.true_calibration
        world = self._world(true, f)
        out = dict(obs)
        for c, name in enumerate(("cam0", "cam1")[:len(true.cameras)]):
            old, new = true.cameras[c], world.cameras[c]
            if old == new:
                continue
            if self._render and not np.array_equal(old.T_B_C, new.T_B_C):
                out[name] = self._rendered(c, old, new)
            else:
                out[name] = self._remapped(obs[name], c, f, old, new)
        return out

    def _remapped(self, image: np.ndarray, c: int, f: float, old: CameraCalibration,
                  new: CameraCalibration) -> np.ndarray:
        """``image`` of camera ``old`` as camera ``new`` (same centre) sees the scene."""
        key = (c, f)
        maps = self._maps.get(key)
        if maps is None:
            maps = remap_tables(old, new)
            if len(self._maps) >= 8:
                self._maps.pop(next(iter(self._maps)))
            self._maps[key] = maps
        return cv2.remap(np.ascontiguousarray(image), maps[0], maps[1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def _rendered(self, c: int, old: CameraCalibration, new: CameraCalibration) -> np.ndarray:
        """Frame ``frame_index`` rendered from camera ``new`` (the synthetic drift), with the
        sensor noise of camera ``c``'s own image."""
        seq = self.env.unwrapped.sequence
        k = self.frame_index
        renderer = copy.copy(seq._renderer(old))  # the rays are the intrinsics': shared
        renderer.cam = new
        T_W_B = seq.pose(np.array([float(seq.frame_times[k])]))[0]
        rng = np.random.default_rng([seq.seed, 4, k, c]) if seq.image_noise else None
        return renderer.render(T_W_B, rng)


def _stack(env: gym.Env) -> list[gym.Env]:
    from vio_gym.wrappers.base import stack_of

    return stack_of(env)


def remap_tables(old: CameraCalibration, new: CameraCalibration) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` tables that turn an image of camera ``old`` into one of camera ``new``
    at the same optical centre: pixel ``u'`` of ``new`` reads ``old`` at
    ``project_old(R_old_new unproject_new(u'))``."""
    H, W = new.height, new.width
    v, u = np.mgrid[0:H, 0:W]
    uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    xy = new.undistort_points(uv)
    rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
    R = old.T_B_C[:3, :3].T @ new.T_B_C[:3, :3]
    P = rays @ R.T
    src, _ = old.project(P)
    src = np.where(np.isfinite(src), src, -1e4)
    return (src[:, 0].reshape(H, W).astype(np.float32), src[:, 1].reshape(H, W).astype(np.float32))


class ExtrinsicRotationError(_BeliefWrapper):
    """Rotate the believed camera-IMU extrinsic ``T_B_C`` by ``angle`` degrees (belief).

    ``mode="rig"`` (default): the stereo rig turns as one rigid body about the optical
    centre of camera 0, axis in camera 0's frame: ``T_B_Ci' = T_B_C0 @ dT @ T_C0_Ci``, so
    the believed stereo extrinsic ``T_C0_C1`` stays true. ``mode="per_camera"``: each
    camera in ``cameras`` turns about its own centre, ``T_B_Ci' = T_B_Ci @ dT``. Either
    way the rotation between believed and true ``T_B_C`` is exactly ``angle``.

    Scheduled, the world changes (see the module docstring): the rig (or each chosen
    camera) truly turns by ``dT^-1`` at ``factor(t)`` of the angle, the agent keeps the
    nominal extrinsic. Each camera turning about its own centre (camera 0; every camera
    in ``per_camera`` mode) is an exact remap; camera 1 of a rig also moves, so on a
    sequence with geometry the rig is re-rendered, elsewhere camera 1 is remapped by its
    rotation alone.

    Args:
        env: environment whose reset info holds ``calibration``.
        angle: degrees, within +-180 (the paper: 0, +-0.4, ..., +-2.0).
        axis: ``"seed"``, ``"random"``, ``"x"``/``"-z"``/..., or a 3-vector (camera frame).
        mode: ``"rig"`` or ``"per_camera"``.
        cameras: ``"all"`` or camera indices (``per_camera`` mode).
        schedule: when the error appears (the world turns; see above).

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
        schedule: Any = None,
    ) -> None:
        angle = check_number(angle, "angle", low=-180.0, high=180.0)
        axis, mode, cameras = _check_extrinsic_args(axis, mode, cameras)
        super().__init__(env, angle=angle, axis=axis, mode=mode, cameras=cameras, schedule=schedule)
        self.angle = angle
        self._axis_spec = axis
        self.mode = mode
        self.cameras = cameras
        self.rotation = np.eye(3)

    def _start(self, obs, info) -> None:
        u = self.axis(self._axis_spec)
        self._unit = u
        self.rotation = Rotation.from_rotvec(np.radians(self.angle) * u).as_matrix()
        super()._start(obs, info)

    def _world(self, calibration: Calibration, factor: float) -> Calibration:
        dT_inv = np.eye(4)
        dT_inv[:3, :3] = Rotation.from_rotvec(np.radians(self.angle * factor) * self._unit).as_matrix().T
        if self.mode == RIG:
            T_B_C0 = calibration.cameras[0].T_B_C
            T_C0_B = inv_T(T_B_C0)
            new = [T_B_C0 @ dT_inv @ (T_C0_B @ c.T_B_C) for c in calibration.cameras]
        else:
            chosen = set(camera_indices(self.cameras, calibration))
            new = [c.T_B_C @ dT_inv if i in chosen else c.T_B_C for i, c in enumerate(calibration.cameras)]
        return _set_extrinsics(calibration, new)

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

    Scheduled, the world changes (see the module docstring): the cameras truly move by
    ``-offset`` (at ``factor(t)``) under the nominal belief. The images then change by
    depth: they are re-rendered from the scene, which needs a sequence with geometry (the
    synthetic tunnel); elsewhere reset raises an error that says so.

    Args:
        env: environment whose reset info holds ``calibration``.
        offset: centimetres, within +-100 (the paper: 0, +-1, ..., +-5).
        axis: ``"seed"``, ``"random"``, ``"x"``/``"-z"``/..., or a 3-vector (camera frame).
        mode: ``"rig"`` or ``"per_camera"``.
        cameras: ``"all"`` or camera indices (``per_camera`` mode).
        schedule: when the error appears (the cameras move; see above).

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
        schedule: Any = None,
    ) -> None:
        offset = check_number(offset, "offset", low=-100.0, high=100.0)
        axis, mode, cameras = _check_extrinsic_args(axis, mode, cameras)
        super().__init__(env, offset=offset, axis=axis, mode=mode, cameras=cameras, schedule=schedule)
        self.offset = offset
        self._axis_spec = axis
        self.mode = mode
        self.cameras = cameras
        self.direction = np.zeros(3)

    _moves_centre = True

    def _start(self, obs, info) -> None:
        self.direction = self.axis(self._axis_spec)
        if self.offset != 0.0:
            super()._start(obs, info)

    def _world(self, calibration: Calibration, factor: float) -> Calibration:
        return self._shifted(calibration, -self.offset * factor / 100.0)

    def _believe(self, calibration: Calibration) -> Calibration:
        if self.offset == 0.0:
            return calibration
        return self._shifted(calibration, self.offset / 100.0)

    def _shifted(self, calibration: Calibration, metres: float) -> Calibration:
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
        schedule: when the error appears: the world changes, the true focal lengths
            become ``f / s(t)`` with ``s(t) = 1 + (scale - 1) factor(t)`` (an exact remap).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = FocalLengthError(tiny_env(), scale=1.05)
        >>> _, info = env.reset(seed=0)
        >>> info["calibration"].cameras[0].intrinsics[0] / env.true_calibration.cameras[0].intrinsics[0]
        1.05
    """

    def __init__(self, env: gym.Env, scale: float = 1.0, cameras: str | list[int] = "all",
                 schedule: Any = None) -> None:
        scale = check_number(scale, "scale", low=0.0, high=10.0, low_open=True)
        cameras = check_cameras(cameras)
        super().__init__(env, scale=scale, cameras=cameras, schedule=schedule)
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

    def _world(self, calibration: Calibration, factor: float) -> Calibration:
        s = 1.0 + (self.scale - 1.0) * factor
        for i in camera_indices(self.cameras, calibration):
            cam = calibration.cameras[i]
            fx, fy, cx, cy = cam.intrinsics
            calibration = calibration.with_camera(i, cam.replace(intrinsics=(fx / s, fy / s, cx, cy)))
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
        schedule: when the error appears: the world changes, the true principal point
            moves by ``-offset * factor(t)`` along the direction (an exact remap).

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
        schedule: Any = None,
    ) -> None:
        offset = check_number(offset, "offset", low=-1000.0, high=1000.0)
        direction = check_axis_spec(direction, dim=2, field="direction")
        cameras = check_cameras(cameras)
        super().__init__(env, offset=offset, direction=direction, cameras=cameras, schedule=schedule)
        self.offset = offset
        self._direction_spec = direction
        self.cameras = cameras
        self.direction = np.zeros(2)

    def _start(self, obs, info) -> None:
        self.direction = self.axis(self._direction_spec, dim=2)
        super()._start(obs, info)

    def _world(self, calibration: Calibration, factor: float) -> Calibration:
        du, dv = -self.offset * factor * self.direction
        for i in camera_indices(self.cameras, calibration):
            cam = calibration.cameras[i]
            fx, fy, cx, cy = cam.intrinsics
            calibration = calibration.with_camera(i, cam.replace(intrinsics=(fx, fy, cx + du, cy + dv)))
        return calibration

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
        schedule: when the error appears: the world changes, the true ``k1`` becomes
            ``k1 - (scale - 1) k1 factor(t)`` (an exact remap): the belief is off by the
            same ``(scale - 1) k1`` as the constant error's, so the estimator meets the same
            undistortion error to first order (a ratio would not: believing 3 k1 of a true
            k1 errs by 2 k1, believing k1 of a true k1 / 3 by 2/3 k1).

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = DistortionError(tiny_env(), scale=2.0)
        >>> _, info = env.reset(seed=0)
        >>> info["calibration"].cameras[0].distortion[0] / env.true_calibration.cameras[0].distortion[0]
        2.0
    """

    def __init__(self, env: gym.Env, scale: float = 1.0, cameras: str | list[int] = "all",
                 schedule: Any = None) -> None:
        scale = check_number(scale, "scale", low=0.0, high=10.0)
        cameras = check_cameras(cameras)
        super().__init__(env, scale=scale, cameras=cameras, schedule=schedule)
        self.scale = scale
        self.cameras = cameras

    def _world(self, calibration: Calibration, factor: float) -> Calibration:
        for i in camera_indices(self.cameras, calibration):
            cam = calibration.cameras[i]
            if cam.distortion:
                k1 = cam.distortion[0]
                dist = (k1 - (self.scale - 1.0) * k1 * factor,) + tuple(cam.distortion[1:])
                calibration = calibration.with_camera(i, cam.replace(distortion=dist))
        return calibration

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
