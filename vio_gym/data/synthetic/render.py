"""Image formation: rays through the distorted pinhole, ray casting, headlamp, sensor.

Per camera, the unit ray of every pixel of the *distorted* image is computed once by
inverting the calibration's distortion (``cv2.undistortPoints``, residual < 1e-9 px), so
the rendered image carries exactly the distortion the calibration reports. A frame is:

1. rays rotated into the world and cast against the drift (:meth:`Tunnel.cast`);
2. per ray: texture coordinates, level of detail and headlamp irradiance
   ``power * beam(angle) * (0.7 cos(incidence) + 0.3) / (r^2 + r0^2) + ambient``;
3. albedo looked up in the rock atlas with trilinear mip-mapping (``cv2.remap``), times
   irradiance and lens vignetting (cos^3 toward the image edges);
4. sensor: gain, shot noise (variance proportional to the signal), read noise, a
   gamma-0.5 response and 8-bit quantisation.

Speed: step 2 is smooth across a surface, so it runs on a half-resolution grid of rays
and is upsampled bilinearly; pixels near an edge (floor/wall, joint, end wall, occlusion,
image border) are recomputed exactly from their own rays. Texture lookup (step 3) and
noise run at full resolution. :meth:`Renderer.depth` is always exact per pixel.
"""

from __future__ import annotations

import functools
import json

import cv2
import numpy as np

from vio_gym.calibration import CameraCalibration
from vio_gym.data.synthetic.actors import (
    RETRO,
    RETRO_GAIN,
    ActorHits,
    Materials,
    Primitives,
    View,
    cast_layer,
    coarse_camera,
)
from vio_gym.data.synthetic.presets import SynthParams
from vio_gym.data.synthetic.texture import ATLAS_PERIOD, ATLAS_WIDTH, LEVELS, TEXEL, band_heights
from vio_gym.data.synthetic.tunnel import CAP, DUCT, FLOOR, Tunnel

_R0_SQ = 0.25  # softening of the inverse-square law near the lamp (m^2)
_LAMP_SCALE = 5.0  # irradiance at 1 m on the beam axis for light_power = 1
_SCATTER = 0.3  # share of the lamp's light arriving regardless of incidence
_F32 = np.float32


def pixel_rays(cam: CameraCalibration, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit rays (3, N) float32 in the camera frame through distorted pixel positions (u, v)."""
    uv = np.column_stack([np.ravel(u), np.ravel(v)]).astype(np.float64)
    x = cam.undistort_points(uv)
    rays = np.column_stack([x, np.ones(len(x))])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return np.ascontiguousarray(rays.T.astype(np.float32))


@functools.lru_cache(maxsize=8)
def _camera_rays(cam_json: str) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution and half-resolution ray grids of a camera (cached per process)."""
    cam = CameraCalibration.from_dict(json.loads(cam_json))
    H, W = cam.height, cam.width
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    full = pixel_rays(cam, u, v)
    # coarse grid: sample (i, j) sits at full-res (2j + 0.5, 2i + 0.5), which is where
    # cv2.resize(INTER_LINEAR) by 2 takes its source samples from
    uc, vc = np.meshgrid(2.0 * np.arange((W + 1) // 2) + 0.5, 2.0 * np.arange((H + 1) // 2) + 0.5)
    coarse = pixel_rays(cam, uc, vc)
    full.setflags(write=False)
    coarse.setflags(write=False)
    return full, coarse


class Renderer:
    """Renders images (and exact depth) of one camera of the rig from body poses."""

    def __init__(self, cam: CameraCalibration, tunnel: Tunnel, mips: list[np.ndarray],
                 params: SynthParams, lamp_B: np.ndarray, lamp_axis_B: np.ndarray) -> None:
        self.cam = cam
        self.tunnel = tunnel
        self.mips = mips
        self.params = params
        H, W = cam.height, cam.width
        self.rays, self.rays_c = _camera_rays(json.dumps(cam.to_dict(), sort_keys=True))
        self.Hc, self.Wc = (H + 1) // 2, (W + 1) // 2
        self.lamp_B = np.asarray(lamp_B, dtype=np.float64)
        axis = np.asarray(lamp_axis_B, dtype=np.float64)
        self.lamp_axis_B = axis / np.linalg.norm(axis)
        self.vignette = (self.rays[2] ** 3).reshape(H, W).astype(_F32)
        self.wall_rows, self.floor_rows, _ = band_heights(params)
        self.focal = 0.5 * (cam.intrinsics[0] + cam.intrinsics[1])
        border = np.zeros((H, W), dtype=np.uint8)
        border[[0, 1, -2, -1], :] = 1
        border[:, [0, 1, -2, -1]] = 1
        self._border = border
        beam = np.deg2rad(params.beam_deg)
        # beam(angle) = 2^-(angle/beam)^2, written with 1 - cos(angle) ~ angle^2 / 2
        self._beam_k = _F32(2.0 * np.log(2.0) / beam**2)

    # -- geometry ----------------------------------------------------------------------
    def _camera(self, T_W_B: np.ndarray):
        T_W_C = T_W_B @ self.cam.T_B_C
        return T_W_C[:3, 3].copy(), T_W_C[:3, :3].astype(_F32)

    def depth(self, T_W_B: np.ndarray) -> np.ndarray:
        """Exact ray-cast z-depth (m, along the optical axis) per pixel, float32 (H, W)."""
        o, R = self._camera(T_W_B)
        d = R @ self.rays
        hits = self.tunnel.cast(o, d[0], d[1], d[2])
        return (hits.t * self.rays[2]).reshape(self.cam.height, self.cam.width)

    def _attributes(self, T_W_B: np.ndarray, o: np.ndarray, d: np.ndarray):
        """Per ray: texture x (unwrapped), texture y, level of detail, irradiance, t, seg, kind."""
        tun = self.tunnel
        dx, dy, dz = d[0], d[1], d[2]
        hits = tun.cast(o, dx, dy, dz)
        t = hits.t
        floor = hits.kind == FLOOR
        cap = hits.kind == CAP
        # texture coordinates (texels)
        seg = hits.seg
        theta = np.arctan2((hits.z - _F32(tun.zc)) * (1.0 / tun.Hseg).astype(_F32)[seg],
                           hits.y * (1.0 / tun.Wseg).astype(_F32)[seg])
        theta[theta < -0.5 * np.pi] += _F32(2.0 * np.pi)
        # along the drift: the segment's own start in the atlas (wrapped to the atlas
        # period here so float32 keeps sub-texel precision)
        start = np.mod(tun.tex_offset, ATLAS_PERIOD).astype(_F32)
        tex_x = tun.tex_dir.astype(_F32)[seg]  # +1, or -1 on a mirrored lap
        tex_x *= hits.u
        tex_x += start[seg]
        tex_y = (theta - tun.theta_floor.astype(_F32)[seg]) * tun.arch_radius.astype(_F32)[seg]
        if np.any(cap):
            tex_x[cap] = hits.y[cap] + _F32(7.3) * hits.seg[cap]
            tex_y[cap] = hits.z[cap]
        tex_y[floor] = hits.y[floor] + (tun.Wseg.astype(_F32) + _F32((self.wall_rows - 8) * TEXEL))[seg[floor]]
        duct = np.flatnonzero(hits.kind == DUCT)
        if duct.size:
            phi = np.arctan2(hits.z[duct] - _F32(tun.duct_z), hits.y[duct] - _F32(tun.duct_y))
            tex_y[duct] = (phi + _F32(np.pi)) * _F32(tun.duct_r) + _F32(
                (self.wall_rows + self.floor_rows - 8) * TEXEL)
        tex_x *= _F32(1.0 / TEXEL)
        tex_y *= _F32(1.0 / TEXEL)
        tex_y += _F32(8.0)
        nx, ny, nz = tun.normals(hits)
        irr = self._irradiance(T_W_B, o, dx, dy, dz, t, nx, ny, nz)
        lod = self._lod(dx, dy, dz, t, nx, ny, nz)
        return tex_x, tex_y, lod, irr, t, hits.seg, hits.kind

    def _lamp(self, T_W_B: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The headlamp's position relative to the camera centre ``o`` and its beam axis,
        in the world frame (float32)."""
        R = T_W_B[:3, :3]
        lamp = (R @ self.lamp_B + T_W_B[:3, 3] - o).astype(_F32)
        return lamp, (R @ self.lamp_axis_B).astype(_F32)

    def _irradiance(self, T_W_B: np.ndarray, o: np.ndarray, dx, dy, dz, t, nx, ny, nz, *,
                    retro: bool = False) -> np.ndarray:
        """Headlamp irradiance at the hits ``t`` (m) along world rays ``d`` from the camera
        centre ``o`` on surfaces of normal ``n`` (all float32):
        ``power * beam(angle) * (0.7 cos(incidence) + 0.3) / (r^2 + r0^2) + ambient``.

        ``retro``: the light a retro-reflector returns toward the lamp (and the camera
        beside it), which does not fall off with the angle of incidence."""
        p = self.params
        lamp, axis = self._lamp(T_W_B, o)
        lx = t * dx - lamp[0]
        ly = t * dy - lamp[1]
        lz = t * dz - lamp[2]
        r2 = lx * lx + ly * ly + lz * lz
        inv_r = 1.0 / np.sqrt(r2)
        cos_inc = -(nx * lx + ny * ly + nz * lz) * inv_r
        np.maximum(cos_inc, 0.0, out=cos_inc)
        cos_beam = (lx * axis[0] + ly * axis[1] + lz * axis[2]) * inv_r
        beam = np.exp((cos_beam - 1.0) * self._beam_k)
        if retro:
            cos_inc = np.ones_like(cos_inc)
        # Lambertian term plus a view-independent share standing in for light scattered
        # by dust and inter-reflections, so grazing walls are not black
        cos_inc *= _F32(1.0 - _SCATTER)
        cos_inc += _F32(_SCATTER)
        irr = beam * cos_inc
        irr *= _F32(p.light_power * _LAMP_SCALE) / (r2 + _F32(_R0_SQ))
        irr += _F32(p.ambient)
        return irr

    def _lod(self, dx, dy, dz, t, nx, ny, nz) -> np.ndarray:
        return level_of_detail(dx, dy, dz, t, nx, ny, nz, self.focal)

    # -- actors ------------------------------------------------------------------------
    def actor_view(self) -> View:
        """This camera's rays at full and half resolution, for :func:`cast_actor` (made once)."""
        view = getattr(self, "_actor_view", None)
        if view is None:
            H, W = self.cam.height, self.cam.width
            view = View(self.cam, self.rays.reshape(3, H, W), self.rays_c.reshape(3, self.Hc, self.Wc),
                        coarse_camera(self.cam))
            self._actor_view = view
        return view

    def actor_hits(self, T_W_B: np.ndarray, prims_W: Primitives) -> ActorHits:
        """The pixels where an actor (primitives in the world) is in front of the drift,
        seen from body pose ``T_W_B`` (:func:`cast_actor`, depth-tested against the drift:
        leaving the camera's own segment is a lower bound of where the rock is, and rays
        that could meet rock before the actor are ray-cast through the whole drift), with
        its headlamp irradiance and texture level of detail in ``extra``."""
        hits, layer = self._actor_layer(T_W_B, prims_W)
        return hits if layer is None else layer.hits()

    def actor_farther(self, T_W_B: np.ndarray):
        """``farther(d_C, t)``: whether the drift lies beyond distances ``t`` (N,) along
        camera-frame unit rays ``d_C`` (3, N) seen from body pose ``T_W_B`` (exactly: leaving
        the camera's own segment is a lower bound of where the rock is, and rays that could
        meet rock before ``t`` are ray-cast through the whole drift)."""
        o, R = self._camera(T_W_B)

        def farther(d_C: np.ndarray, t: np.ndarray) -> np.ndarray:
            d = R @ d_C
            front = t < self.tunnel.cast(o, d[0], d[1], d[2], max_steps=1).t
            unsure = np.flatnonzero(~front)
            if unsure.size:
                du = np.ascontiguousarray(d[:, unsure])
                front[unsure] = t[unsure] < self.tunnel.cast(o, du[0], du[1], du[2]).t
            return front

        return farther

    def drift_distance(self, T_W_B: np.ndarray, d_C: np.ndarray) -> np.ndarray:
        """Distance (m, float32) to the drift along camera-frame unit rays ``d_C`` (3, N)
        seen from body pose ``T_W_B`` (ray-cast through the whole drift)."""
        o, R = self._camera(T_W_B)
        d = np.ascontiguousarray(R @ d_C)
        return self.tunnel.cast(o, d[0], d[1], d[2]).t

    def _actor_layer(self, T_W_B: np.ndarray, prims_W: Primitives, depth_test: bool = True):
        """:meth:`actor_hits` as :func:`cast_layer` gives it (hits, or a layer over the
        actor's pixel box); ``depth_test=False``: the whole actor, the drift ignored."""
        T_C_W = np.linalg.inv(T_W_B @ self.cam.T_B_C)
        o, R = self._camera(T_W_B)
        retro_ids = np.array(sorted(RETRO))
        farther = self.actor_farther(T_W_B) if depth_test else None

        def lighting(d_C, t, n_C, material):
            d = R @ d_C
            n = R @ n_C
            dx, dy, dz, nx, ny, nz = d[0], d[1], d[2], n[0], n[1], n[2]
            irr = self._irradiance(T_W_B, o, dx, dy, dz, t, nx, ny, nz)
            retro = np.flatnonzero(np.isin(material, retro_ids))
            if retro.size:
                back = self._irradiance(T_W_B, o, dx[retro], dy[retro], dz[retro], t[retro],
                                        nx[retro], ny[retro], nz[retro], retro=True)
                irr[retro] = back * _F32(RETRO_GAIN)
            return irr, self._lod(dx, dy, dz, t, nx, ny, nz)

        return cast_layer(prims_W.transformed(T_C_W), self.actor_view(), farther, lighting, 2)

    def render_actor(self, T_W_B: np.ndarray, prims_W: Primitives, materials: Materials,
                     rng: np.random.Generator | None) -> tuple[ActorHits, np.ndarray]:
        """An actor in the drift as this camera sees it from body pose ``T_W_B``: its
        visible pixels (:meth:`actor_hits`) and their uint8 values, lit by the headlamp
        with the scene's fall-off, vignetting and sensor (``rng`` draws the sensor noise;
        None: noise-free). Retro-reflective materials return ``RETRO_GAIN`` times the
        lamp's light regardless of incidence.

        A large actor (cast on the half-resolution grid) is textured and lit on the dense
        pixel box it spans (no per-pixel gathers), and only its visible pixels exposed:
        the same numbers, pixel for pixel, as on the list of its pixels."""
        hits, layer = self._actor_layer(T_W_B, prims_W)
        if layer is not None:
            if layer.index.size == 0:
                return layer.hits(), np.zeros(0, np.uint8)
            y0, y1, x0, x1 = layer.crop
            x, y = materials.texel_coords(layer.material(), layer.field(4), layer.field(5))
            signal = albedo_box(materials.mips, x, y, layer.field(7))
            signal *= layer.field(6)
            signal *= self.vignette[y0:y1, x0:x1]
            return layer.hits(), self._expose(signal.reshape(-1)[layer.local], rng)
        if hits.index.size == 0:
            return hits, np.zeros(0, np.uint8)
        irr, lod = hits.extra
        x, y = materials.texel_coords(hits.material, hits.tu, hits.tv)
        signal = sample_albedo(materials.mips, x, y, lod)
        signal *= irr
        signal *= self.vignette.ravel()[hits.index]
        return hits, self._expose(signal, rng)

    def actor_sprite(self, T_W_B: np.ndarray, prims_W: Primitives, materials: Materials) -> tuple:
        """A key view of an actor for :mod:`vio_gym.wrappers.occluder_actor`'s sprites: the
        whole actor as this camera sees it from body pose ``T_W_B`` with the drift ignored,
        lit by the headlamp as :meth:`render_actor` lights it, before vignetting and the
        sensor. Returns ``(crop, signal, t, material)``: the pixel box ``(y0, y1, x0, x1)``
        and over it, dense, the float32 signal (albedo times irradiance; 0 where there is no
        actor), the float32 distance along each pixel's ray and the int8 material (-1 where
        there is no actor)."""
        W = self.cam.width
        hits, layer = self._actor_layer(T_W_B, prims_W, depth_test=False)
        if layer is not None:
            crop = layer.crop
            x, y = materials.texel_coords(layer.material(), layer.field(4), layer.field(5))
            signal = albedo_box(materials.mips, x, y, layer.field(7))
            signal *= layer.field(6)
            seen = layer.visible
            signal[~seen] = 0.0
            t = np.where(seen, layer.field(0), _F32(0.0)).astype(_F32)
            material = np.where(seen, layer.material(), np.int8(-1)).astype(np.int8)
            return crop, signal, t, material
        if hits.index.size == 0:
            z = np.zeros((0, 0), _F32)
            return (0, 0, 0, 0), z, z, np.zeros((0, 0), np.int8)
        rows, cols = hits.index // W, hits.index % W
        crop = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)
        h, w = crop[1] - crop[0], crop[3] - crop[2]
        local = (rows - crop[0]) * w + (cols - crop[2])
        irr, lod = hits.extra
        x, y = materials.texel_coords(hits.material, hits.tu, hits.tv)
        value = sample_albedo(materials.mips, x, y, lod)
        value *= irr
        signal = np.zeros(h * w, _F32)
        signal[local] = value
        t = np.zeros(h * w, _F32)
        t[local] = hits.t
        material = np.full(h * w, -1, np.int8)
        material[local] = hits.material
        return crop, signal.reshape(h, w), t.reshape(h, w), material.reshape(h, w)

    def expose_codes(self, code: np.ndarray, factor: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The sensor (:meth:`_expose`: shot and read noise from ``rng``, gain, gamma 0.5,
        8 bits) on the signal ``code * factor`` (uint16 codes, float32 factors of one shape,
        e.g. a pixel box), in fewer passes (the same numbers to float32 rounding); uint8 of
        that shape."""
        p = self.params
        signal = np.multiply(code, factor, dtype=_F32)
        if rng is not None:
            sigma = signal * _F32(p.shot_noise)
            sigma += _F32(p.read_noise**2)
            np.sqrt(sigma, out=sigma)
            sigma *= _normals(rng, signal.size).reshape(signal.shape)
            signal += sigma
        signal *= _F32(p.gain * 255.0**2)
        np.clip(signal, 0.0, _F32(255.0**2), out=signal)
        np.sqrt(signal, out=signal)
        signal += _F32(0.5)
        return signal.astype(np.uint8)

    def expose(self, signal: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The sensor of this camera (:meth:`_expose`) on a flat float32 signal (overwritten)."""
        return self._expose(signal, rng)

    # -- image -------------------------------------------------------------------------
    def render(self, T_W_B: np.ndarray, rng: np.random.Generator | None, *,
               exact: bool = False) -> np.ndarray:
        """The uint8 (H, W) image seen from body pose ``T_W_B``; ``rng`` draws the sensor
        noise (None: noise-free). ``exact=True`` computes every pixel's attributes from its
        own ray (the slow reference the half-resolution path is checked against)."""
        H, W = self.cam.height, self.cam.width
        Hc, Wc = self.Hc, self.Wc
        o, R = self._camera(T_W_B)
        if exact:
            full = [a.reshape(H, W) for a in self._attributes(T_W_B, o, R @ self.rays)[:4]]
            return self._shade(full, rng)
        # coarse attributes, upsampled
        tx, ty, lod, irr, t, seg, kind = self._attributes(T_W_B, o, R @ self.rays_c)
        fields = [np.ascontiguousarray(a.reshape(Hc, Wc)) for a in (tx, ty, lod, irr)]
        # (contiguous even for odd sizes: the exact edge pixels are written in place below)
        full = [np.ascontiguousarray(cv2.resize(f, (2 * Wc, 2 * Hc), interpolation=cv2.INTER_LINEAR)[:H, :W])
                for f in fields]
        # where the coarse grid straddles an edge, recompute exactly
        code = (seg.astype(np.int32) * 4 + kind).reshape(Hc, Wc)
        tc = t.reshape(Hc, Wc)
        bad = np.zeros((Hc, Wc), dtype=np.uint8)
        jump_x = (code[:, 1:] != code[:, :-1]) | (np.abs(tc[:, 1:] - tc[:, :-1]) > 0.15 * np.minimum(tc[:, 1:], tc[:, :-1]))
        jump_y = (code[1:, :] != code[:-1, :]) | (np.abs(tc[1:, :] - tc[:-1, :]) > 0.15 * np.minimum(tc[1:, :], tc[:-1, :]))
        bad[:, 1:] |= jump_x
        bad[:, :-1] |= jump_x
        bad[1:, :] |= jump_y
        bad[:-1, :] |= jump_y
        bad = cv2.dilate(bad, np.ones((3, 3), np.uint8))
        bad_full = cv2.resize(bad, (2 * Wc, 2 * Hc), interpolation=cv2.INTER_NEAREST)[:H, :W]
        bad_full |= self._border
        sel = np.flatnonzero(bad_full.ravel())
        self.last_exact_fraction = sel.size / (H * W)
        if sel.size:
            d = R @ self.rays[:, sel]
            ex = self._attributes(T_W_B, o, d)[:4]
            for f, e in zip(full, ex):
                f.ravel()[sel] = e
        return self._shade(full, rng)

    def _shade(self, full: list[np.ndarray], rng: np.random.Generator | None) -> np.ndarray:
        """Texture lookup, lighting and the sensor, from per-pixel attribute images."""
        H, W = self.cam.height, self.cam.width
        tex_x, tex_y, lod, irr = (np.ascontiguousarray(f).ravel() for f in full)
        np.mod(tex_x, ATLAS_WIDTH, out=tex_x)
        albedo = self._sample(tex_x, tex_y, lod)
        signal = albedo * irr
        signal *= self.vignette.ravel()
        return self._expose(signal, rng).reshape(H, W)

    def _expose(self, signal: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """The sensor: shot and read noise (``rng``; None: noise-free), gain, gamma 0.5 and
        8-bit quantisation of a float32 signal (1 = full well); uint8 of the same shape."""
        p = self.params
        if rng is not None:
            sigma = np.maximum(signal, 0.0)
            sigma *= _F32(p.shot_noise)
            sigma += _F32(p.read_noise**2)
            np.sqrt(sigma, out=sigma)
            sigma *= _normals(rng, signal.shape[0])
            signal += sigma
        signal *= _F32(p.gain)
        np.maximum(signal, 0.0, out=signal)
        np.minimum(signal, 1.0, out=signal)
        np.sqrt(signal, out=signal)
        signal *= _F32(255.0)
        signal += _F32(0.5)
        return signal.astype(np.uint8)

    def _sample(self, x: np.ndarray, y: np.ndarray, lod: np.ndarray) -> np.ndarray:
        """Trilinear albedo in [0, 1] at texel coordinates (x, y) and level of detail ``lod``."""
        return sample_albedo(self.mips, x, y, lod)


def level_of_detail(dx, dy, dz, t, nx, ny, nz, focal: float) -> np.ndarray:
    """Mip level of detail (float32) of texture seen along unit rays ``d`` at distance ``t``
    (m) on surfaces of normal ``n``: log2 of the pixel footprint in texels, for a camera of
    ``focal`` pixels."""
    cos_view = -(nx * dx + ny * dy + nz * dz)
    np.maximum(cos_view, 0.05, out=cos_view)
    footprint = t / np.sqrt(cos_view)
    footprint *= _F32(1.0 / (focal * TEXEL))
    lod = np.log2(np.maximum(footprint, 1e-6))
    np.maximum(lod, 0.0, out=lod)
    np.minimum(lod, _F32(LEVELS - 1.001), out=lod)
    return lod


def sample_albedo(mips: list[np.ndarray], x: np.ndarray, y: np.ndarray, lod: np.ndarray) -> np.ndarray:
    """Trilinear albedo in [0, 1] (float32) of a mip pyramid at texel coordinates (x, y) of
    level 0 and level of detail ``lod`` (both wrap around the texture)."""
    out = np.empty(x.shape, dtype=_F32)
    level = lod.astype(np.uint8)
    for L in range(LEVELS - 1):
        sel = np.flatnonzero(level == L)
        if sel.size == 0:
            continue
        xs, ys = x[sel], y[sel]
        sa = _F32(1.0 / (1 << L))
        a = _remap(mips[L], xs * sa, ys * sa)
        sa *= _F32(0.5)
        b = _remap(mips[L + 1], xs * sa, ys * sa)
        b -= a
        b *= lod[sel] - _F32(L)
        a += b
        out[sel] = a
    out *= _F32(1.0 / 255.0)
    return out


def albedo_box(mips: list[np.ndarray], x: np.ndarray, y: np.ndarray, lod: np.ndarray) -> np.ndarray:
    """:func:`sample_albedo` on (h, w) arrays (a pixel box): a level of detail that most of
    the box shares is looked up on the whole box at once, the others pixel by pixel; the
    same value at every pixel as :func:`sample_albedo`."""
    out = np.empty(x.shape, dtype=_F32)
    level = lod.astype(np.uint8)
    counts = np.bincount(level.reshape(-1), minlength=LEVELS)
    total = level.size
    for L in range(LEVELS - 1):
        if counts[L] == 0:
            continue
        sa = _F32(1.0 / (1 << L))
        if 3 * counts[L] < total:  # as sample_albedo does
            sel = np.flatnonzero(level.reshape(-1) == L)
            xs, ys = x.reshape(-1)[sel], y.reshape(-1)[sel]
            a = _remap(mips[L], xs * sa, ys * sa)
            sa *= _F32(0.5)
            b = _remap(mips[L + 1], xs * sa, ys * sa)
            b -= a
            b *= lod.reshape(-1)[sel] - _F32(L)
            a += b
            out.reshape(-1)[sel] = a
            continue
        a = cv2.remap(mips[L], x * sa, y * sa, interpolation=cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP).astype(_F32)
        sa *= _F32(0.5)
        b = cv2.remap(mips[L + 1], x * sa, y * sa, interpolation=cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP).astype(_F32)
        b -= a
        b *= lod - _F32(L)
        a += b
        if counts[L] == total:
            out = a
        else:
            np.copyto(out, a, where=level == L)
    out *= _F32(1.0 / 255.0)
    return out


_BANK_SIZE = 1 << 22
_bank: np.ndarray | None = None


def _normals(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` standard normal float32 samples: a window of a fixed bank at an offset drawn
    from ``rng`` (as random as fresh draws for sensor noise, ~50x cheaper)."""
    global _bank
    if _bank is None:
        _bank = np.random.default_rng(20240611).standard_normal(_BANK_SIZE, dtype=np.float32)
    if n > _BANK_SIZE // 2:
        return rng.standard_normal(n, dtype=np.float32)
    start = int(rng.integers(0, _BANK_SIZE - n))
    return _bank[start : start + n]


def _remap(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear lookup of ``img`` at float coordinates (wrapping around), as float32."""
    n = x.shape[0]
    cols = 1024
    rows = -(-n // cols)
    pad = rows * cols - n
    mx = np.empty(rows * cols, dtype=_F32)
    my = np.empty(rows * cols, dtype=_F32)
    mx[:n] = x
    my[:n] = y
    if pad:
        mx[n:] = 0.0
        my[n:] = 0.0
    res = cv2.remap(img, mx.reshape(rows, cols), my.reshape(rows, cols),
                    interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return res.reshape(-1)[:n].astype(_F32)
