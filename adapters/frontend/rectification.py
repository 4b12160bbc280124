"""Stereo of any relative rotation: cam1's image re-rendered in cam0's orientation.

KLT compares image patches, so it finds a left-right match only when the two views of a
point look alike: the same orientation about the optical axis and a similar scale. On a
rig whose second camera is rolled (the Alphasense Core mounts it upside down, ~180 deg
about its optical axis) or turned, the raw pair never matches. The fix is a *derotated*
right camera: a virtual camera at cam1's centre with cam0's orientation, intrinsics and
distortion. Its image is cam1's image resampled through the believed calibration
(one :func:`cv2.remap` per frame with maps computed once), so left and virtual right
differ by the baseline only, as on a parallel rig, and a match found in it maps back to a
real cam1 pixel analytically::

    uv_v --cam0.undistort--> ray in C_v (= C0 orientation) --R_C1_C0--> ray in C1
         --cam1.project--> uv_1

Works for any rotation between the cameras and any pinhole model the calibration
supports (radtan, equidistant, none): only ``undistort_points`` and ``project`` are
used. The same virtual camera serves the ORB-SLAM3 settings writer, whose own
rectification (OpenCV's ``stereoRectify``) turns a rolled pair into a vertical one.

All transforms come from the *believed* calibration, so a belief error in the stereo
extrinsic warps the image wrongly, as rectifying with a wrong calibration would on a real
rig.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.geometry import make_T, rotation_angle


def relative_rotation_deg(calibration: Calibration) -> float:
    """Angle of the believed rotation between cam0 and cam1 (degrees)."""
    return float(np.degrees(rotation_angle(calibration.T_C0_C1[:3, :3])))


@dataclass(frozen=True, eq=False)
class DerotatedCamera:
    """cam1 seen as a virtual camera with cam0's orientation and intrinsics.

    Build with :meth:`from_calibration`. Attributes:

    Attributes:
        virtual: the virtual camera: cam0's size, intrinsics and distortion, ``T_B_C`` =
            cam0's rotation at cam1's position (named ``cam1``).
        real: the believed cam1.
        R_1v: rotation of the virtual frame in the real cam1 frame (``x_C1 = R_1v x_Cv``).
        map_x, map_y: float32 (H, W) source pixel in cam1 of each virtual pixel (-1 where
            the virtual ray misses cam1's image).
    """

    virtual: CameraCalibration
    real: CameraCalibration
    R_1v: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray

    @classmethod
    def from_calibration(cls, calibration: Calibration) -> DerotatedCamera:
        cam0, cam1 = calibration.cameras[0], calibration.cameras[1]
        T_B_Cv = make_T(cam0.T_B_C[:3, :3], cam1.T_B_C[:3, 3])
        virtual = cam0.replace(T_B_C=T_B_Cv, name=cam1.name)
        R_1v = cam1.T_C_B[:3, :3] @ T_B_Cv[:3, :3]
        w, h = virtual.width, virtual.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        uv = np.column_stack([u.ravel(), v.ravel()])
        uv1, valid = _map_points(virtual, cam1, R_1v, uv)
        map_x = np.where(valid, uv1[:, 0], -1.0).reshape(h, w).astype(np.float32)
        map_y = np.where(valid, uv1[:, 1], -1.0).reshape(h, w).astype(np.float32)
        return cls(virtual, cam1, R_1v, map_x, map_y)

    def warp(self, image1: np.ndarray) -> np.ndarray:
        """cam1's image as the virtual camera sees it (bilinear; black where cam1 sees nothing)."""
        return cv2.remap(np.ascontiguousarray(image1), self.map_x, self.map_y, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def to_real(self, uv_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Virtual pixels (N,2) -> cam1 pixels (N,2) and a mask of those inside cam1."""
        return _map_points(self.virtual, self.real, self.R_1v, uv_v)

    def to_virtual(self, uv1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cam1 pixels (N,2) -> virtual pixels (N,2) and a mask of those inside the virtual image."""
        return _map_points(self.real, self.virtual, self.R_1v.T, uv1)


def _map_points(src: CameraCalibration, dst: CameraCalibration, R_dst_src: np.ndarray,
                uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of ``src`` -> pixels of ``dst`` for a pure rotation ``x_dst = R x_src``
    (rays at infinity; the cameras' common centre makes depth irrelevant)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if uv.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    xy = src.undistort_points(uv)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ R_dst_src.T
    return dst.project(rays)
