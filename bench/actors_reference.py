"""The actor renderer as it was before it was made fast (issue 30): kept, outside the
package, only as the reference that ``tests/test_occluder_actor_fast.py`` compares the fast
path with, and the "before" of ``bench/bench_occlusion.py cost``. Not used by anything else.

:func:`render_actor` is the old :meth:`Renderer.render_actor` (with its
:meth:`Renderer.actor_hits`): the same lighting, texture and sensor calls, on the hits of
the old :func:`cast_actor` (each primitive's surfaces selected pixel by pixel, the interior
and the edges merged by a sort).
"""

from __future__ import annotations

import cv2
import numpy as np

from vio_gym.data.synthetic.actors import (
    BOX,
    CAPSULE,
    ELLIPSOID,
    RETRO,
    RETRO_GAIN,
    ActorHits,
    Primitives,
    View,
    _boxes,
    _halved,
)

_F32 = np.float32

def intersect(prims: Primitives, i: int, o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance (float32 (N,), inf where missed) along unit rays ``d`` (3, N) from ``o`` (3,)
    to primitive ``i``; rays start outside every primitive."""
    R, c, s, kind = prims.R[i], prims.c[i], prims.size[i], int(prims.kind[i])
    ol = (R.T @ (np.asarray(o, float) - c)).astype(_F32)
    dl = R.T.astype(_F32) @ d
    inf = _F32(np.inf)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if kind == ELLIPSOID:
            inv = (1.0 / s).astype(_F32)
            os_ = ol * inv
            ds = dl * inv[:, None]
            a = np.einsum("ij,ij->j", ds, ds)
            bq = os_ @ ds
            cq = _F32(os_ @ os_ - 1.0)
            disc = bq * bq - a * cq
            t = (-bq - np.sqrt(np.maximum(disc, 0.0))) / a
            return np.where((disc > 0) & (t > 0), t, inf).astype(_F32)
        if kind == BOX:
            inv = 1.0 / dl
            t1 = (-s[:, None].astype(_F32) - ol[:, None]) * inv
            t2 = (s[:, None].astype(_F32) - ol[:, None]) * inv
            near = np.minimum(t1, t2).max(axis=0)
            far = np.maximum(t1, t2).min(axis=0)
            return np.where((near <= far) & (near > 0), near, inf).astype(_F32)
        h, r = _F32(s[0]), _F32(s[1])
        dx, dy, dz = dl
        a = dx * dx + dy * dy
        bq = ol[0] * dx + ol[1] * dy
        cq = _F32(ol[0] ** 2 + ol[1] ** 2 - r * r)
        disc = bq * bq - a * cq
        t = (-bq - np.sqrt(np.maximum(disc, 0.0))) / a
        z = ol[2] + t * dz
        best = np.where((disc > 0) & (t > 0) & (np.abs(z) <= h), t, inf)
        for end in (-h, h):
            if kind == CAPSULE:  # spherical caps
                oc = ol - np.array([0.0, 0.0, end], _F32)
                b2 = oc @ dl
                c2 = _F32(oc @ oc - r * r)
                disc2 = b2 * b2 - c2
                t2 = -b2 - np.sqrt(np.maximum(disc2, 0.0))
                ok = (disc2 > 0) & (t2 > 0)
            else:  # flat caps
                t2 = (end - ol[2]) / dz
                px, py = ol[0] + t2 * dx, ol[1] + t2 * dy
                ok = (t2 > 0) & (px * px + py * py <= r * r)
            best = np.where(ok & (t2 < best), t2, best)
        return best.astype(_F32)


def surface(prims: Primitives, i: int, o: np.ndarray, d: np.ndarray, t: np.ndarray):
    """Unit normal (3, N) in the rays' frame, and texture coordinates (s, u) in metres, of
    the hits at distances ``t`` along rays ``d`` on primitive ``i``."""
    R, c, s, kind = prims.R[i], prims.c[i], prims.size[i], int(prims.kind[i])
    ol = (R.T @ (np.asarray(o, float) - c)).astype(_F32)
    p = ol[:, None] + (R.T.astype(_F32) @ d) * t
    x, y, z = p
    if kind == ELLIPSOID:
        n = p / (s**2).astype(_F32)[:, None]
        lon = np.arctan2(y / _F32(s[1]), x / _F32(s[0]))
        tu = lon * _F32(0.5 * (s[0] + s[1]))
        tv = np.arcsin(np.clip(z / _F32(s[2]), -1.0, 1.0)) * _F32(s[2])
    elif kind == BOX:
        q = np.abs(p) / s.astype(_F32)[:, None]
        face = np.argmax(q, axis=0)
        n = np.zeros_like(p)
        n[face, np.arange(p.shape[1])] = np.sign(p[face, np.arange(p.shape[1])])
        # coordinates in the face: the two other axes (x on the y/z faces, y on the x face)
        tu = np.where(face == 0, y, x)
        tv = np.where(face == 2, y, z)
    else:
        h, r = _F32(s[0]), _F32(s[1])
        side = np.abs(z) <= h - 1e-5
        tu = np.arctan2(y, x) * r
        tv = z.copy()
        if kind == CAPSULE:
            zc = np.where(side, z, np.sign(z) * h)
            n = np.stack([x, y, z - zc])
            cap = ~side
            tv[cap] = z[cap] + np.sign(z[cap]) * (np.abs(z[cap]) - h) * _F32(0.6)  # stretch over the cap
        else:
            n = np.where(side, np.stack([x, y, np.zeros_like(z)]), np.stack([np.zeros_like(x), np.zeros_like(y), np.sign(z)]))
            cap = ~side
            tu[cap] = x[cap] + _F32(3.0 * r)  # the hub: another part of the texture
            tv[cap] = y[cap]
    n = R.astype(_F32) @ n
    n /= np.sqrt(np.einsum("ij,ij->j", n, n))[None, :]
    return n, tu + _F32(prims.tex[i, 0]), tv + _F32(prims.tex[i, 1])



def _dense(prims: Primitives, rays: np.ndarray, boxes: list) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance (H, W) (inf: none) and primitive (H, W) (-1: none) of every ray
    (primitive ``i`` is tested on the rays of ``boxes[i]`` only)."""
    H, W = rays.shape[1:]
    t_best = np.full((H, W), np.inf, dtype=_F32)
    who = np.full((H, W), -1, dtype=np.int16)
    origin = np.zeros(3)
    for i, box in enumerate(boxes):
        if box is None:
            continue
        y0, y1, x0, x1 = box
        t = intersect(prims, i, origin, np.ascontiguousarray(rays[:, y0:y1, x0:x1]).reshape(3, -1))
        t = t.reshape(y1 - y0, x1 - x0)
        view = t_best[y0:y1, x0:x1]
        better = t < view
        view[better] = t[better]
        who[y0:y1, x0:x1][better] = i
    return t_best, who


def _sparse(prims: Primitives, rays: np.ndarray, pixels: np.ndarray, boxes: list) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance and primitive of the rays of the flat ``pixels`` only."""
    H, W = rays.shape[1:]
    flat = rays.reshape(3, -1)
    rows, cols = pixels // W, pixels % W
    t_best = np.full(pixels.size, np.inf, dtype=_F32)
    who = np.full(pixels.size, -1, dtype=np.int16)
    origin = np.zeros(3)
    for i, box in enumerate(boxes):
        if box is None:
            continue
        y0, y1, x0, x1 = box
        sel = np.flatnonzero((rows >= y0) & (rows < y1) & (cols >= x0) & (cols < x1))
        if sel.size == 0:
            continue
        t = intersect(prims, i, origin, flat[:, pixels[sel]])
        better = t < t_best[sel]
        t_best[sel[better]] = t[better]
        who[sel[better]] = i
    return t_best, who


def _surfaces(prims: Primitives, d: np.ndarray, t: np.ndarray, who: np.ndarray):
    """Normals (3, N), texture coordinates and materials of hits ``t`` on primitives ``who``."""
    normal = np.empty((3, t.size), _F32)
    tu = np.empty(t.size, _F32)
    tv = np.empty(t.size, _F32)
    origin = np.zeros(3)
    for i in np.unique(who):
        sel = np.flatnonzero(who == i)
        normal[:, sel], tu[sel], tv[sel] = surface(prims, int(i), origin, d[:, sel], t[sel])
    return normal, tu, tv, prims.material[who]


#: Bounding-box area (full-resolution pixels) below which an actor is cast exactly per pixel
#: (below it the exact cast is the cheaper one).
_EXACT_AREA = 150_000
#: Margin by which the scene must lie beyond the actor at a half-resolution sample for its
#: neighbourhood to count as in front without an exact per-pixel test.
_DEPTH_MARGIN = 1.1


def cast_actor(prims_C: Primitives, view: View, farther=None, attributes=None,
               n_attributes: int = 0) -> ActorHits:
    """The pixels of a camera where an actor is seen, with its distance, normal, texture
    coordinates and material there.

    ``prims_C``: the actor's primitives in the camera frame; ``view``: the camera's rays;
    ``farther(d, t)``: optionally, whether the scene along camera-frame unit rays ``d``
    (3, N) lies beyond distances ``t`` (N,) (exactly), so the actor is seen only in front
    of it; ``attributes(d, t, normal, material)``: optionally, ``n_attributes`` smooth
    per-pixel float32 values (lighting, level of detail) returned in ``extra``.

    With a half-resolution grid in ``view`` and an actor whose parts span more than 150,000
    pixels, the actor is cast on the half-resolution grid and its distance, normal, texture
    coordinates and attributes interpolated bilinearly, as the scene's are; every
    full-resolution pixel next to a silhouette, a boundary between two parts, a crease, a
    texture seam, or a sample where the scene is not beyond 1.1 times the actor's
    distance is cast exactly from its own ray (and depth-tested exactly).
    """
    boxes = _boxes(prims_C, view.cam, view.rays)
    area = sum((b[1] - b[0]) * (b[3] - b[2]) for b in boxes if b is not None)
    if area == 0:
        return ActorHits.empty(n_attributes)
    if view.coarse is None or area < _EXACT_AREA:
        t, who = _dense(prims_C, view.rays, boxes)
        index = np.flatnonzero(who.ravel() >= 0)
        return _exact(prims_C, view.rays, index, t.ravel()[index], who.ravel()[index], farther, attributes,
                      n_attributes)
    return _coarse_to_fine(prims_C, view, boxes, farther, attributes, n_attributes)


def _exact(prims, rays, index, t, who, farther, attributes, n_attributes) -> ActorHits:
    if index.size == 0:
        return ActorHits.empty(n_attributes)
    d = rays.reshape(3, -1)[:, index]
    if farther is not None:
        keep = np.flatnonzero(farther(d, t))
        index, t, who, d = index[keep], t[keep], who[keep], d[:, keep]
    normal, tu, tv, material = _surfaces(prims, d, t, who)
    extra = tuple(attributes(d, t, normal, material)) if attributes is not None else ()
    return ActorHits(index, t, normal, tu, tv, material, extra)


def _coarse_to_fine(prims, view: View, boxes: list, farther, attributes, n_attributes) -> ActorHits:
    rays, coarse = view.rays, view.coarse
    H, W = rays.shape[1:]
    Hc, Wc = coarse.shape[1:]
    tc, wc = _dense(prims, coarse, _halved(boxes, Hc, Wc))
    hit = wc >= 0
    ci = np.flatnonzero(hit.ravel())
    dc = coarse.reshape(3, -1)[:, ci]
    n_fields = 6 + n_attributes
    fields = np.zeros((n_fields, Hc * Wc), _F32)  # t, normal (3), tu, tv, attributes
    t_ci = tc.ravel()[ci]
    fields[0, ci] = t_ci
    n, tu, tv, mat = _surfaces(prims, dc, t_ci, wc.ravel()[ci])
    fields[1:4, ci], fields[4, ci], fields[5, ci] = n, tu, tv
    if attributes is not None:
        for k, a in enumerate(attributes(dc, t_ci, n, mat)):
            fields[6 + k, ci] = a
    safe = np.zeros(Hc * Wc, bool)
    safe[ci] = True if farther is None else farther(dc, t_ci * _F32(_DEPTH_MARGIN))
    f = fields.reshape(n_fields, Hc, Wc)
    bad = (hit & ~safe.reshape(Hc, Wc)).astype(np.uint8)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(1, None), slice(None, -1)
        a, b = tuple(a), tuple(b)
        jump = wc[a] != wc[b]
        both = hit[a] & hit[b]
        t1, t0 = f[0][a], f[0][b]
        jump |= both & (np.abs(t1 - t0) > 0.03 * np.minimum(t1, t0))
        jump |= both & ((f[1:4][(slice(None), *a)] * f[1:4][(slice(None), *b)]).sum(axis=0) < 0.95)
        jump |= both & ((np.abs(f[4][a] - f[4][b]) > 0.04) | (np.abs(f[5][a] - f[5][b]) > 0.04))
        bad[a] |= jump
        bad[b] |= jump
    bad = cv2.dilate(bad, np.ones((3, 3), np.uint8))
    size = (2 * Wc, 2 * Hc)
    bad_full = cv2.resize(bad, size, interpolation=cv2.INTER_NEAREST)[:H, :W]
    hit_full = cv2.resize(hit.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)[:H, :W]
    who_full = cv2.resize(wc, size, interpolation=cv2.INTER_NEAREST)[:H, :W]
    smooth = np.flatnonzero((hit_full & ~bad_full).ravel())
    # interior: attributes interpolated from the half-resolution grid
    up = [cv2.resize(np.ascontiguousarray(f[k]), size, interpolation=cv2.INTER_LINEAR)[:H, :W].ravel()[smooth]
          for k in range(n_fields)]
    normal = np.stack(up[1:4])
    normal /= np.sqrt((normal * normal).sum(axis=0))[None, :]
    who_s = who_full.ravel()[smooth]
    inner = ActorHits(smooth, up[0], normal, up[4], up[5], prims.material[who_s], tuple(up[6:]))
    # edges: exact, from each pixel's own ray
    edge = np.flatnonzero(bad_full.ravel())
    te, we = _sparse(prims, rays, edge, boxes)
    keep = np.flatnonzero(we >= 0)
    outer = _exact(prims, rays, edge[keep], te[keep], we[keep], farther, attributes, n_attributes)
    order = np.argsort(np.concatenate([inner.index, outer.index]), kind="stable")

    def cat(x, y):
        return np.concatenate([x, y], axis=-1)[..., order]

    return ActorHits(cat(inner.index, outer.index), cat(inner.t, outer.t), cat(inner.normal, outer.normal),
                     cat(inner.tu, outer.tu), cat(inner.tv, outer.tv), cat(inner.material, outer.material),
                     tuple(cat(x, y) for x, y in zip(inner.extra, outer.extra)))


def actor_hits(renderer, T_W_B: np.ndarray, prims_W: Primitives) -> ActorHits:
    """The old :meth:`Renderer.actor_hits` of ``renderer``."""
    self = renderer
    T_C_W = np.linalg.inv(T_W_B @ self.cam.T_B_C)
    o, R = self._camera(T_W_B)
    retro_ids = np.array(sorted(RETRO))

    def farther(d_C: np.ndarray, t: np.ndarray) -> np.ndarray:
        d = R @ d_C
        front = t < self.tunnel.cast(o, d[0], d[1], d[2], max_steps=1).t
        unsure = np.flatnonzero(~front)
        if unsure.size:
            du = np.ascontiguousarray(d[:, unsure])
            front[unsure] = t[unsure] < self.tunnel.cast(o, du[0], du[1], du[2]).t
        return front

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

    return cast_actor(prims_W.transformed(T_C_W), self.actor_view(), farther, lighting, 2)


def render_actor(renderer, T_W_B: np.ndarray, prims_W, materials, rng) -> tuple[ActorHits, np.ndarray]:
    """The old :meth:`Renderer.render_actor` of ``renderer``."""
    from vio_gym.data.synthetic.render import sample_albedo

    hits = actor_hits(renderer, T_W_B, prims_W)
    if hits.index.size == 0:
        return hits, np.zeros(0, np.uint8)
    irr, lod = hits.extra
    x, y = materials.texel_coords(hits.material, hits.tu, hits.tv)
    signal = sample_albedo(materials.mips, x, y, lod)
    signal *= irr
    signal *= renderer.vignette.ravel()[hits.index]
    return hits, renderer._expose(signal, rng)
