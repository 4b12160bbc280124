"""Image formation: rays through the distorted pinhole, ray casting, headlamp, sensor.

Per camera, the unit ray of every pixel of the *distorted* image is computed once by
inverting the calibration's distortion, so the rendered image carries exactly the
distortion the calibration reports. A frame is then:

1. rays rotated into the world and cast against the drift (:meth:`Tunnel.cast`);
2. albedo looked up in the rock atlas with trilinear mip-mapping (``cv2.remap``);
3. irradiance of a headlamp on the rig: ``power * beam(angle) * cos(incidence) /
   (r^2 + r0^2)`` plus a little ambient light; lens vignetting toward the image edges;
4. sensor: gain, shot noise (variance proportional to the signal) and read noise, a
   gamma-0.5 response, 8-bit quantisation.
"""

from __future__ import annotations

import cv2
import numpy as np

from vio_gym.calibration import CameraCalibration
from vio_gym.data.synthetic.presets import SynthParams
from vio_gym.data.synthetic.texture import ATLAS_WIDTH, LEVELS, TEXEL, band_heights
from vio_gym.data.synthetic.tunnel import CAP, FLOOR, Tunnel

_R0_SQ = 0.25  # softening of the inverse-square law near the lamp (m^2)
_LAMP_SCALE = 3.0  # irradiance at 1 m on the beam axis for light_power = 1


def pixel_rays(cam: CameraCalibration) -> np.ndarray:
    """Unit ray (H*W, 3) float32 in the camera frame of each pixel centre of the distorted image."""
    H, W = cam.height, cam.width
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    fx, fy, cx, cy = cam.intrinsics
    xd = np.stack([(u.ravel() - cx) / fx, (v.ravel() - cy) / fy], axis=1)
    # invert the distortion by fixed-point iteration refined with Newton steps
    x = xd.copy()
    for _ in range(30):
        x = x - (cam.distort(x) - xd)
    h = 1e-6
    for _ in range(3):
        f0 = cam.distort(x) - xd
        jx = (cam.distort(x + [h, 0.0]) - cam.distort(x - [h, 0.0])) / (2 * h)
        jy = (cam.distort(x + [0.0, h]) - cam.distort(x - [0.0, h])) / (2 * h)
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        dx = (jy[:, 1] * f0[:, 0] - jy[:, 0] * f0[:, 1]) / det
        dy = (-jx[:, 1] * f0[:, 0] + jx[:, 0] * f0[:, 1]) / det
        x = x - np.stack([dx, dy], axis=1)
    rays = np.column_stack([x, np.ones(len(x))])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return rays.astype(np.float32)


class Renderer:
    """Renders images of one camera of the rig from body poses."""

    def __init__(self, cam: CameraCalibration, tunnel: Tunnel, mips: list[np.ndarray],
                 params: SynthParams, lamp_B: np.ndarray, lamp_axis_B: np.ndarray) -> None:
        self.cam = cam
        self.tunnel = tunnel
        self.mips = mips
        self.params = params
        self.rays_C = pixel_rays(cam)
        self.lamp_B = np.asarray(lamp_B, dtype=np.float64)
        self.lamp_axis_B = np.asarray(lamp_axis_B, dtype=np.float64)
        self.lamp_axis_B /= np.linalg.norm(self.lamp_axis_B)
        # lens vignetting: cos^3 of the angle to the optical axis
        self.vignette = (self.rays_C[:, 2] ** 3).astype(np.float32)
        self.wall_rows, self.floor_rows = band_heights(params)
        self.focal = 0.5 * (cam.intrinsics[0] + cam.intrinsics[1])

    def world_rays(self, T_W_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T_W_C = T_W_B @ self.cam.T_B_C
        R = T_W_C[:3, :3].astype(np.float32)
        return T_W_C[:3, 3].copy(), self.rays_C @ R.T

    def depth(self, T_W_B: np.ndarray) -> np.ndarray:
        """Ray-cast z-depth (m, along the optical axis) of each pixel, float32 (H, W)."""
        o, d = self.world_rays(T_W_B)
        hits = self.tunnel.cast(o, d)
        return (hits.t * self.rays_C[:, 2]).reshape(self.cam.height, self.cam.width)

    def render(self, T_W_B: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The uint8 (H, W) image seen from body pose ``T_W_B``; ``rng`` draws sensor noise
        (None: noise-free)."""
        p = self.params
        tun = self.tunnel
        o, d = self.world_rays(T_W_B)
        hits = tun.cast(o, d)
        t = hits.t
        # --- texture coordinates (texels) -----------------------------------------
        s_along = (tun.s0[hits.seg].astype(np.float32) + hits.u)
        floor = hits.kind == FLOOR
        cap = hits.kind == CAP
        theta = np.arctan2((hits.z - tun.zc) / tun.Hs, hits.y / tun.W)
        theta = np.where(theta < -0.5 * np.pi, theta + 2 * np.pi, theta)
        v_wall = (theta - tun.theta_floor) * tun.arch_radius
        tex_x = np.where(cap, hits.y * 1.0 + 7.3 * hits.seg, s_along) / TEXEL
        tex_y = np.where(cap, hits.z, v_wall) / TEXEL + 8.0
        tex_y = np.where(floor, self.wall_rows + 8.0 + (hits.y + tun.W) / TEXEL, tex_y)
        tex_x = np.mod(tex_x, ATLAS_WIDTH).astype(np.float32)
        tex_y = tex_y.astype(np.float32)
        # --- shading ----------------------------------------------------------------
        n = tun.normals(hits, d)
        P = o.astype(np.float32) + t[:, None] * d
        lamp_W = (T_W_B[:3, :3] @ self.lamp_B + T_W_B[:3, 3]).astype(np.float32)
        axis_W = (T_W_B[:3, :3] @ self.lamp_axis_B).astype(np.float32)
        L = P - lamp_W
        r2 = np.einsum("ij,ij->i", L, L)
        inv_r = 1.0 / np.sqrt(np.maximum(r2, 1e-6))
        cos_inc = np.maximum(-np.einsum("ij,ij->i", n, L) * inv_r, 0.0)
        cos_beam = np.einsum("ij,j->i", L, axis_W) * inv_r
        beam_rad = np.deg2rad(p.beam_deg)
        ang = np.arccos(np.clip(cos_beam, -1.0, 1.0))
        beam = np.exp(-np.log(2.0) * (ang / beam_rad) ** 2)
        irr = (p.light_power * _LAMP_SCALE) * beam * cos_inc / (r2 + _R0_SQ) + p.ambient
        # --- albedo with trilinear mip-mapping ------------------------------------------
        cos_view = np.maximum(-np.einsum("ij,ij->i", n, d), 0.05)
        footprint = t / (self.focal * TEXEL * np.sqrt(cos_view))
        lod = np.clip(np.log2(np.maximum(footprint, 1e-6)), 0.0, LEVELS - 1.001).astype(np.float32)
        albedo = self._sample(tex_x, tex_y, lod)
        radiance = albedo * irr * self.vignette
        # --- sensor -------------------------------------------------------------------
        signal = radiance.astype(np.float32)
        if rng is not None:
            sigma = np.sqrt(p.shot_noise * np.maximum(signal, 0.0) + p.read_noise**2)
            signal = signal + sigma * rng.standard_normal(signal.shape[0], dtype=np.float32)
        out = np.sqrt(np.clip(signal * p.gain, 0.0, 1.0)) * 255.0
        return np.rint(out).astype(np.uint8).reshape(self.cam.height, self.cam.width)

    def _sample(self, x: np.ndarray, y: np.ndarray, lod: np.ndarray) -> np.ndarray:
        """Trilinear albedo in [0, 1] at texel coordinates (x, y) and level of detail ``lod``."""
        out = np.empty(x.shape, dtype=np.float32)
        level = lod.astype(np.int32)
        frac = lod - level
        for L in range(LEVELS - 1):
            sel = np.flatnonzero(level == L)
            if sel.size == 0:
                continue
            xs, ys = x[sel], y[sel]
            a = _remap(self.mips[L], xs / (1 << L), ys / (1 << L))
            b = _remap(self.mips[L + 1], xs / (2 << L), ys / (2 << L))
            f = frac[sel]
            out[sel] = a + (b - a) * f
        return out * np.float32(1.0 / 255.0)


def _remap(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear lookup of ``img`` at float coordinates (wrapping around), as float32."""
    n = x.shape[0]
    cols = 1024
    rows = -(-n // cols)
    pad = rows * cols - n
    mx = np.pad(x.astype(np.float32), (0, pad)).reshape(rows, cols)
    my = np.pad(y.astype(np.float32), (0, pad)).reshape(rows, cols)
    res = cv2.remap(img, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return res.reshape(-1)[:n].astype(np.float32)
