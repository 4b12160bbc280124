"""Procedural rock albedo: one texture atlas (walls/roof band + floor band) and its mip pyramid.

Texels are ``TEXEL`` metres. The atlas is ``ATLAS_PERIOD`` (about 82 m) long along the
drift; the segments of a drift are laid one after the other along it, the second lap
mirrored (:meth:`Tunnel.texture_layout`), so wall texture repeats only after 130-150 m
of drift. (The width stays below OpenCV's remap limit of 32767 texels.) Its look, from
coarse to fine:

- rock faces: Voronoi blocks of random albedo separated by dark cracks, over fractal
  value noise (corners and edges for feature trackers);
- smooth patches (shotcrete, dust): low-frequency regions where contrast drops to a few
  percent -- the low-gradient areas where trackers starve;
- wire mesh with rock-bolt plates over some stretches of wall and roof -- a repetitive
  pattern that makes matching ambiguous;
- a darker gravel floor with fine grain and smooth wheel ruts.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from vio_gym.data.synthetic.presets import SynthParams

TEXEL = 0.005  # metres per texel
ATLAS_WIDTH = 16384  # texels along the drift (a power of two)
ATLAS_PERIOD = ATLAS_WIDTH * TEXEL  # metres (81.92)
LEVELS = 6


def _noise(rng: np.random.Generator, shape: tuple[int, int], cell: int) -> np.ndarray:
    """Value noise with feature size ~``cell`` texels, periodic along x, float32 ~N(0,1).

    The width must be a power of two; the cell is rounded so whole cells fit the period.
    """
    h, w = shape
    gw = max(2, 1 << int(round(np.log2(max(w / cell, 2)))))
    c = w // gw
    gh = max(2, -(-h // c) + 1)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    g = np.concatenate([g[:, -2:], g, g[:, :3]], axis=1)  # wrap padding along x
    interp = cv2.INTER_CUBIC if c >= 32 else cv2.INTER_LINEAR
    big = cv2.resize(g, ((gw + 5) * c, gh * c), interpolation=interp)
    return big[:h, 2 * c : 2 * c + w]


def _fractal(rng, shape, cells, gain=0.55) -> np.ndarray:
    out = np.zeros(shape, dtype=np.float32)
    amp = 1.0
    for c in cells:
        n = _noise(rng, shape, c)
        n *= np.float32(amp)
        out += n
        amp *= gain
    out *= np.float32(1.0 / np.sqrt(sum(gain ** (2 * i) for i in range(len(cells)))))
    return out


def _low(rng, shape, cell, q=4) -> np.ndarray:
    """Smooth noise of a large ``cell``, made at 1/q resolution and upsampled."""
    h, w = shape
    small = _noise(rng, (-(-h // q), w // q), max(2, cell // q))
    return cv2.resize(small, (w, small.shape[0] * q), interpolation=cv2.INTER_LINEAR)[:h]


def _voronoi(rng, shape, n_points, scale=2, margin=48) -> tuple[np.ndarray, np.ndarray]:
    """Voronoi cells with a random value in [-1, 1] each, and a crack mask (cell borders),
    computed at 1/scale and upsampled (float32, full size).

    Seeds are padded by ``margin`` cells of wrap-around along x so cells continue across
    the atlas period.
    """
    h, w = -(-shape[0] // scale), shape[1] // scale
    seeds = np.full((h, w), 255, dtype=np.uint8)
    ys = rng.integers(0, h, n_points)
    xs = rng.integers(0, w, n_points)
    seeds[ys, xs] = 0
    padded = np.concatenate([seeds[:, -margin:], seeds, seeds[:, :margin]], axis=1)
    _, labels = cv2.distanceTransformWithLabels(padded, cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
    lab = np.ascontiguousarray(labels[:, margin : margin + w])
    edges = np.zeros((h, w), dtype=np.float32)
    edges[:, :-1] += lab[:, :-1] != lab[:, 1:]
    edges[:-1, :] += lab[:-1, :] != lab[1:, :]
    np.minimum(edges, 1.0, out=edges)
    value = rng.uniform(-1.0, 1.0, size=int(lab.max()) + 1).astype(np.float32)[lab]
    size = (shape[1], h * scale)
    val_full = cv2.resize(value, size, interpolation=cv2.INTER_NEAREST)[: shape[0]]
    edge_full = cv2.resize(edges, size, interpolation=cv2.INTER_LINEAR)[: shape[0]]
    return val_full, edge_full


def band_heights(params: SynthParams) -> tuple[int, int, int]:
    """Texel rows of the wall band, the floor band and the duct band."""
    grow = 1.0 + params.profile_variation  # the largest cross-section of any segment
    W, Hs, zc = params.half_width * grow, params.arch_height * grow, params.arch_center
    theta_floor = -np.arcsin(min(1.0, zc / Hs))
    arch_len = (np.pi - 2 * theta_floor) * np.sqrt((W**2 + Hs**2) / 2.0)
    wall = int(np.ceil(max(arch_len, zc + Hs) / TEXEL)) + 16
    floor = int(np.ceil(2 * W / TEXEL)) + 16
    duct = int(np.ceil(2 * np.pi * params.duct_radius / TEXEL)) + 16
    return wall, floor, duct


def make_atlas(params: SynthParams, rng: np.random.Generator) -> np.ndarray:
    """The uint8 albedo atlas (rows: wall, floor and duct bands; columns: along the drift)."""
    hw, hf, hd = band_heights(params)
    W = ATLAS_WIDTH
    wall = _rock(rng, (hw, W), params)
    floor = _gravel(rng, (hf, W), params)
    duct = _duct(rng, (hd, W))
    atlas = np.concatenate([wall, floor, duct], axis=0)
    return np.clip(atlas * 255.0, 0, 255).astype(np.uint8)


def _duct(rng, shape) -> np.ndarray:
    """Ribbed flexible ventilation duct: rings every 25 cm (a repetitive pattern), a seam,
    dust streaks."""
    h, w = shape
    f32 = np.float32
    xs = np.arange(w, dtype=f32)[None, :]
    rows = np.arange(h, dtype=f32)[:, None]
    rib = np.cos(xs * f32(2 * np.pi / 50.0)) ** 8  # 50 texels = 25 cm
    albedo = f32(0.62) - f32(0.18) * rib + f32(0.0) * rows
    albedo += f32(0.03) * _noise(rng, shape, 24)
    albedo -= f32(0.08) * np.clip(_noise(rng, shape, 200), 0.0, None)
    seam = np.abs(rows - f32(0.8 * h)) < 2
    albedo = np.where(seam, albedo - f32(0.15), albedo)
    np.clip(albedo, 0.05, 0.9, out=albedo)
    return albedo.astype(f32)


def _rock(rng, shape, params: SynthParams) -> np.ndarray:
    h, w = shape
    f32 = np.float32
    albedo = _fractal(rng, shape, (160, 64, 24, 8, 3))
    albedo *= f32(0.07)
    albedo += f32(0.42)
    block, crack = _voronoi(rng, shape, n_points=int(h * w / (70.0**2)), scale=4)
    chip, crack2 = _voronoi(rng, shape, n_points=int(h * w / (22.0**2)), scale=2)
    block *= f32(0.09)
    albedo += block
    chip *= f32(0.04)
    albedo += chip
    crack *= f32(1.5)
    np.minimum(crack, 1.0, out=crack)
    crack *= f32(0.22)
    albedo -= crack
    crack2 *= f32(0.06)
    albedo -= crack2
    # strata: faint banding along the arch coordinate (rows), wavy
    rows = np.arange(h, dtype=f32)[:, None]
    strata = np.sin(rows / f32(37.0) + f32(0.3) * _low(rng, shape, 300))
    strata *= f32(0.03)
    albedo += strata
    # low-gradient patches: shotcrete / dust, where contrast nearly vanishes
    if params.smooth_fraction > 0:
        smooth = _low(rng, shape, 700)
        thr = np.quantile(smooth[::16, ::16], 1.0 - params.smooth_fraction)
        m = (smooth - f32(thr)) * f32(3.0)
        np.clip(m, 0.0, 1.0, out=m)
        flat = _low(rng, shape, 40, q=2)
        flat *= f32(0.015)
        flat += f32(0.50)
        flat -= albedo
        flat *= m
        albedo += flat
    # wire mesh with bolt plates over some stretches of the drift: a repetitive pattern
    if params.mesh_fraction > 0:
        col = np.arange(w)
        n_stretch = max(1, int(round(params.mesh_fraction * 6)))
        mask_x = np.zeros(w, dtype=bool)
        for _ in range(n_stretch):
            c0 = int(rng.integers(0, w))
            mask_x[(col - c0) % w < int(w * params.mesh_fraction / n_stretch)] = True
        cols = np.flatnonzero(mask_x)
        xs = cols.astype(f32)[None, :]
        pitch = f32(20.0)  # texels (10 cm mesh)
        a = np.abs(((xs + rows) / pitch) % f32(1.0) - f32(0.5))
        b = np.abs(((xs - rows) / pitch) % f32(1.0) - f32(0.5))
        wire = np.clip(f32(1.0) - np.minimum(a, b) * (pitch / f32(1.2)), 0.0, 1.0)
        bolt_x = np.abs(((xs / f32(240.0)) % f32(1.0)) - f32(0.5)) * f32(240.0)
        bolt_y = np.abs(((rows / f32(240.0)) % f32(1.0)) - f32(0.5)) * f32(240.0)
        bolt = ((bolt_x < 18) & (bolt_y < 18)).astype(f32)
        sub = albedo[:, cols]
        albedo[:, cols] = sub * (f32(1.0) - f32(0.55) * wire) + f32(0.25) * bolt
    np.clip(albedo, 0.03, 0.95, out=albedo)
    return albedo


def _gravel(rng, shape, params: SynthParams) -> np.ndarray:
    h, w = shape
    f32 = np.float32
    albedo = _fractal(rng, shape, (120, 40, 12, 4, 2), gain=0.7)
    albedo *= f32(0.08)
    albedo += f32(0.28)
    stone, crack = _voronoi(rng, shape, n_points=int(h * w / (9.0**2)), scale=2)
    stone *= f32(0.10)
    albedo += stone
    crack *= f32(0.10)
    albedo -= crack
    # two smooth ruts along the drift
    rows = np.arange(h, dtype=f32)[:, None]
    for centre in (0.3 * h, 0.7 * h):
        rut = np.exp(-(((rows - f32(centre)) / f32(0.06 * h)) ** 2)) * f32(0.8)
        albedo = albedo * (f32(1.0) - rut) + f32(0.27) * rut
    np.clip(albedo, 0.03, 0.9, out=albedo)
    return albedo


def pyramid(atlas: np.ndarray, levels: int = LEVELS) -> list[np.ndarray]:
    """Mip pyramid (level 0 = the atlas); each level halves both sizes."""
    out = [atlas]
    for _ in range(levels - 1):
        out.append(cv2.pyrDown(out[-1]))
    return out


_ATLAS_VERSION = 6


@functools.lru_cache(maxsize=4)
def atlas_pyramid(params: SynthParams, seed: int) -> list[np.ndarray]:
    """The mip pyramid of the atlas of (texture parameters, seed), from the frame cache.

    The atlas is generated once per parameters and seed, kept in the on-disk frame cache
    (namespace ``synthetic-texture``) and in memory for the process.
    """
    from vio_gym.data.frame_cache import FrameCache, cache_key

    fields = {k: getattr(params, k) for k in _TEXTURE_FIELDS}
    key = cache_key({"v": _ATLAS_VERSION, "seed": int(seed), "fields": fields,
                     "width": ATLAS_WIDTH, "texel": TEXEL})
    rows = sum(band_heights(params))

    def make(_: int) -> np.ndarray:
        return make_atlas(params, np.random.default_rng([int(seed), 6]))

    try:
        cache = FrameCache("synthetic-texture", key, shape=(rows, ATLAS_WIDTH), dtype=np.uint8,
                           count=1, meta={"seed": int(seed), "fields": fields})
        atlas = np.array(cache.get_or_compute(0, make))
        cache.close()
    except OSError:  # no usable cache folder: generate in memory
        atlas = make(0)
    return pyramid(atlas)


_TEXTURE_FIELDS = ("half_width", "arch_height", "arch_center", "smooth_fraction", "mesh_fraction",
                   "duct_radius", "profile_variation")
