"""Procedural rock albedo: one texture atlas (walls/roof band + floor band) and its mip pyramid.

Texels are ``TEXEL`` metres. The atlas repeats along the drift every ``width * TEXEL``
metres (about 20 m). Its look, from coarse to fine:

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
ATLAS_WIDTH = 4096  # texels along the drift (20.48 m period)
LEVELS = 6


def _noise(rng: np.random.Generator, shape: tuple[int, int], cell: int) -> np.ndarray:
    """Value noise with feature size ``cell`` texels, periodic along x, float32 ~N(0,1)."""
    h, w = shape
    gh = max(2, int(np.ceil(h / cell)) + 1)
    gw = max(2, w // cell)
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    g = np.concatenate([g[:, -2:], g, g[:, :3]], axis=1)  # wrap padding along x
    big = cv2.resize(g, ((gw + 5) * cell, gh * cell), interpolation=cv2.INTER_CUBIC)
    x0 = 2 * cell + cell // 2
    return big[:h, x0 : x0 + w] if big.shape[1] >= x0 + w else cv2.resize(g, (w, h))


def _fractal(rng, shape, cells, gain=0.55) -> np.ndarray:
    out = np.zeros(shape, dtype=np.float32)
    amp = 1.0
    for c in cells:
        out += amp * _noise(rng, shape, c)
        amp *= gain
    return out / np.float32(np.sqrt(sum(gain ** (2 * i) for i in range(len(cells)))))


def _voronoi(rng, shape, n_points, scale=2, margin=48) -> tuple[np.ndarray, np.ndarray]:
    """Voronoi cell labels (int32) and a crack mask (cell borders), computed at 1/scale.

    Seeds are padded by ``margin`` cells of wrap-around along x so cells continue across
    the atlas period.
    """
    h, w = shape[0] // scale, shape[1] // scale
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
    lab_full = cv2.resize(lab, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    edge_full = cv2.resize(edges, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
    return lab_full, edge_full


def band_heights(params: SynthParams) -> tuple[int, int]:
    """Texel rows of the wall band and of the floor band."""
    from vio_gym.data.synthetic.tunnel import Tunnel  # noqa: F401  (geometry formulas)

    W, Hs, zc = params.half_width, params.arch_height, params.arch_center
    theta_floor = -np.arcsin(min(1.0, zc / Hs))
    arch_len = (np.pi - 2 * theta_floor) * np.sqrt((W**2 + Hs**2) / 2.0)
    wall = int(np.ceil(max(arch_len, zc + Hs) / TEXEL)) + 16
    floor = int(np.ceil(2 * W / TEXEL)) + 16
    return wall, floor


def make_atlas(params: SynthParams, rng: np.random.Generator) -> np.ndarray:
    """The uint8 albedo atlas (rows: wall band then floor band; columns: along the drift)."""
    hw, hf = band_heights(params)
    W = ATLAS_WIDTH
    wall = _rock(rng, (hw, W), params)
    floor = _gravel(rng, (hf, W), params)
    atlas = np.concatenate([wall, floor], axis=0)
    return np.clip(atlas * 255.0, 0, 255).astype(np.uint8)


def _rock(rng, shape, params: SynthParams) -> np.ndarray:
    h, w = shape
    base = _fractal(rng, shape, (160, 64, 24, 8, 3))
    lab, crack = _voronoi(rng, shape, n_points=int(h * w / (70.0**2)), scale=4)
    block = rng.uniform(-1.0, 1.0, size=lab.max() + 1).astype(np.float32)[lab]
    lab2, crack2 = _voronoi(rng, shape, n_points=int(h * w / (22.0**2)), scale=2)
    chip = rng.uniform(-1.0, 1.0, size=lab2.max() + 1).astype(np.float32)[lab2]
    albedo = 0.42 + 0.07 * base + 0.09 * block + 0.04 * chip
    albedo -= 0.22 * np.clip(crack * 1.5, 0, 1) + 0.06 * crack2
    # strata: faint horizontal banding (rows are the arch coordinate)
    rows = np.arange(h, dtype=np.float32)[:, None]
    albedo += 0.03 * np.sin(rows / 37.0 + 0.3 * _noise(rng, shape, 300))
    # low-gradient patches: shotcrete / dust, where contrast nearly vanishes
    smooth = _noise(rng, shape, 700)
    thr = np.quantile(smooth[:: 16, :: 16], 1.0 - params.smooth_fraction) if params.smooth_fraction > 0 else np.inf
    m = np.clip((smooth - thr) * 3.0, 0.0, 1.0)
    flat = 0.50 + 0.015 * _noise(rng, shape, 40)
    albedo = albedo * (1 - m) + flat * m
    # wire mesh and bolt plates over some stretches (repetitive texture)
    if params.mesh_fraction > 0:
        xs = np.arange(w, dtype=np.float32)[None, :]
        pitch = 20.0  # texels (10 cm mesh)
        a = np.abs(((xs + rows) / pitch) % 1.0 - 0.5)
        b = np.abs(((xs - rows) / pitch) % 1.0 - 0.5)
        wire = np.clip(1.0 - np.minimum(a, b) * pitch / 1.2, 0.0, 1.0)
        bolt_x = np.abs(((xs / 240.0) % 1.0) - 0.5) * 240.0
        bolt_y = np.abs(((rows / 240.0) % 1.0) - 0.5) * 240.0
        bolt = ((bolt_x < 18) & (bolt_y < 18)).astype(np.float32)
        col = np.arange(w)
        n_stretch = max(1, int(round(params.mesh_fraction * 6)))
        mask_x = np.zeros(w, dtype=np.float32)
        for _ in range(n_stretch):
            c0 = rng.integers(0, w)
            length = int(w * params.mesh_fraction / n_stretch)
            mask_x[(col - c0) % w < length] = 1.0
        mesh = mask_x[None, :]
        albedo = albedo * (1 - 0.55 * wire * mesh) + 0.25 * bolt * mesh
    return np.clip(albedo, 0.03, 0.95).astype(np.float32)


def _gravel(rng, shape, params: SynthParams) -> np.ndarray:
    h, w = shape
    base = _fractal(rng, shape, (120, 40, 12, 4, 2), gain=0.7)
    lab, crack = _voronoi(rng, shape, n_points=int(h * w / (9.0**2)), scale=2)
    stone = rng.uniform(-1.0, 1.0, size=lab.max() + 1).astype(np.float32)[lab]
    albedo = 0.28 + 0.08 * base + 0.10 * stone - 0.10 * crack
    # two smooth ruts along the drift
    rows = np.arange(h, dtype=np.float32)[:, None]
    for centre in (0.3 * h, 0.7 * h):
        rut = np.exp(-(((rows - centre) / (0.06 * h)) ** 2))
        albedo = albedo * (1 - 0.8 * rut) + (0.27 + 0.01 * base) * 0.8 * rut
    return np.clip(albedo, 0.03, 0.9).astype(np.float32)


def pyramid(atlas: np.ndarray, levels: int = LEVELS) -> list[np.ndarray]:
    """Mip pyramid (level 0 = the atlas); each level halves both sizes."""
    out = [atlas]
    for _ in range(levels - 1):
        out.append(cv2.pyrDown(out[-1]))
    return out


_ATLAS_VERSION = 2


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
    hw, hf = band_heights(params)
    cache = FrameCache("synthetic-texture", key, shape=(hw + hf, ATLAS_WIDTH), dtype=np.uint8,
                       count=1, meta={"seed": int(seed), "fields": fields})
    atlas = cache.get_or_compute(0, lambda _: make_atlas(params, np.random.default_rng([int(seed), 6])))
    return pyramid(np.ascontiguousarray(atlas))


_TEXTURE_FIELDS = ("half_width", "arch_height", "arch_center", "smooth_fraction", "mesh_fraction")
