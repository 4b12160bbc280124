"""Procedural mine drift: a chain of straight tubes, and exact vectorised ray casting.

The drift is a union of straight segments. Segment ``i`` starts at ``A[i]`` (floor level,
world xy), runs along the horizontal unit vector ``T[i]`` and has the left normal ``N[i]``;
points are described in its local coordinates ``u`` (along ``T``), ``y`` (along ``N``) and
world ``z`` (up). Its cross-section is an elliptic arch, ``(y/W)^2 + ((z-zc)/Hs)^2 <= 1``,
cut by the flat floor ``z = 0``; along ``u`` it spans ``[umin, umax]``, slightly past the
joints (by ``W tan(turn/2)``) so that neighbouring segments overlap and the bend's outer
corner is closed. Each segment is convex, so a ray leaves it at the smallest exit time of
three constraints (arch, floor, end plane); if the exit point lies inside a neighbouring
segment, the ray carries on in that one. That walk is exact (no marching, no iteration to
converge) and runs on all rays of an image at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vio_gym.data.synthetic.presets import SynthParams
from vio_gym.data.synthetic.texture import ATLAS_PERIOD

#: Hit kinds returned by :meth:`Tunnel.cast`.
WALL, FLOOR, CAP, DUCT = 0, 1, 2, 3
_EPS = 1e-4


@dataclass(frozen=True, eq=False)
class Hits:
    """Ray-cast result per ray: distance ``t`` (m, along the unit ray), segment index,
    kind (WALL / FLOOR / CAP / DUCT) and the hit point in the segment's local coordinates."""

    t: np.ndarray
    seg: np.ndarray
    kind: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray


class Tunnel:
    """The drift's geometry; build with :meth:`generate`."""

    def __init__(self, A: np.ndarray, heading: np.ndarray, length: np.ndarray,
                 turn: np.ndarray, params: SynthParams, profile: np.ndarray | None = None) -> None:
        self.params = params
        self.W = float(params.half_width)  # nominal values; per segment: Wseg, Hseg
        self.Hs = float(params.arch_height)
        self.zc = float(params.arch_center)
        self.A = np.asarray(A, dtype=np.float64)
        self.heading = np.asarray(heading, dtype=np.float64)
        self.length = np.asarray(length, dtype=np.float64)
        self.T = np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)
        self.N = np.stack([-np.sin(self.heading), np.cos(self.heading)], axis=1)
        n = len(self.length)
        prof = np.ones((n, 2)) if profile is None else np.asarray(profile, dtype=np.float64).reshape(n, 2)
        self.Wseg = self.W * prof[:, 0]
        self.Hseg = self.Hs * prof[:, 1]
        # turn[i] is the heading change at the joint between segment i and i+1 (n-1 values)
        w_joint = np.maximum(self.Wseg[:-1], self.Wseg[1:])
        ext = w_joint * np.tan(np.abs(np.asarray(turn, dtype=np.float64)) / 2.0) + 0.01
        self.umin = np.zeros(n)
        self.umax = self.length.copy()
        self.umin[1:] -= ext
        self.umax[:-1] += ext
        self.s0 = np.concatenate([[0.0], np.cumsum(self.length)[:-1]])
        # per segment: floor half-width (where the arch meets the floor), the arch angle at
        # the floor, and the radius / length used for the texture's arch coordinate
        ratio = np.minimum(1.0, self.zc / self.Hseg)
        self.floor_half_width = self.Wseg * np.sqrt(1.0 - ratio**2)
        self.theta_floor = -np.arcsin(ratio)
        self.arch_radius = np.sqrt((self.Wseg**2 + self.Hseg**2) / 2.0)
        self.arch_length = (np.pi - 2.0 * self.theta_floor) * self.arch_radius
        # texture atlas placement per segment (see texture_layout)
        self.tex_offset = np.zeros(n)
        self.tex_dir = np.ones(n)
        # ventilation duct hanging under the roof (radius 0: none)
        self.duct_r = float(params.duct_radius)
        self.duct_y = float(params.duct_offset)
        self.duct_z = float(params.duct_height)

    # -- construction ---------------------------------------------------------------
    @classmethod
    def generate(cls, params: SynthParams, rng: np.random.Generator, length: float,
                 start_back: float = 8.0) -> Tunnel:
        """A drift of at least ``length`` metres; world origin lies ``start_back`` m into it.

        The first segment is straight and long enough that the robot starts in it.
        """
        lengths = [max(start_back + 6.0, params.segment_max)]
        turns: list[float] = []
        heading = [0.0]
        total = lengths[0]
        max_turn = np.deg2rad(params.max_turn_deg)
        bend_left = 0
        bend_sign = 1.0
        profile = [(1.0, 1.0)]
        while total < length:
            if bend_left > 0:
                angle = bend_sign * max_turn * rng.uniform(0.6, 1.0)
                seg_len = rng.uniform(params.segment_min, 0.5 * (params.segment_min + params.segment_max))
                bend_left -= 1
            elif max_turn > 0 and rng.random() < params.bend_rate:
                bend_left = int(rng.integers(2, 5))
                # turn back toward the initial direction when the drift has wandered off
                bend_sign = -np.sign(heading[-1]) if abs(heading[-1]) > np.deg2rad(50) else rng.choice([-1.0, 1.0])
                angle = bend_sign * max_turn * rng.uniform(0.6, 1.0)
                seg_len = rng.uniform(params.segment_min, 0.5 * (params.segment_min + params.segment_max))
                bend_left -= 1
            else:
                angle = float(np.clip(rng.normal(0.0, max_turn / 5.0), -max_turn, max_turn)) if max_turn > 0 else 0.0
                seg_len = rng.uniform(params.segment_min, params.segment_max)
            # the cross-section varies a little from drift to drift (overbreak)
            v = params.profile_variation
            profile.append((1.0 + v * rng.uniform(-1, 1), 1.0 + v * rng.uniform(-1, 1)))
            turns.append(float(angle))
            heading.append(heading[-1] + float(angle))
            lengths.append(float(seg_len))
            total += seg_len
        h = np.array(heading)
        L = np.array(lengths)
        A = np.zeros((len(L), 2))
        A[0] = (-start_back, 0.0)
        for i in range(1, len(L)):
            A[i] = A[i - 1] + L[i - 1] * np.array([np.cos(h[i - 1]), np.sin(h[i - 1])])
        tunnel = cls(A, h, L, np.array(turns), params, np.array(profile))
        tunnel.tex_offset, tunnel.tex_dir = tunnel.texture_layout(float(rng.uniform(0.0, 1.0)))
        return tunnel

    def texture_layout(self, base: float, gap: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """Where each segment's walls lie in the texture atlas: the atlas x (m) of the
        segment's ``u = 0`` and the direction (+1 / -1) of ``u`` in the atlas.

        Segments are laid one after the other along the atlas from ``base`` (a fraction of
        the period), each on ``[umin, umax]`` plus ``gap`` m, so no two segments share atlas
        columns within a lap of the atlas. A segment that does not fit in what is left of
        the lap starts the next lap, which runs mirrored (``u`` backwards): a mirrored texture
        is not a rotation of the original, so rotation-invariant descriptors (ORB) do not
        match it. Wall texture therefore repeats only after two laps (130-150 m of drift
        with the presets' segment lengths).
        """
        n = len(self)
        offset = np.empty(n)
        direction = np.empty(n)
        lap, cursor = 0, 0.0
        for k in range(n):
            span = float(self.umax[k] - self.umin[k])
            if cursor > 0.0 and cursor + span > ATLAS_PERIOD:
                lap, cursor = lap + 1, 0.0
            sign = 1.0 if lap % 2 == 0 else -1.0
            # direct: u = umin at the cursor; mirrored: u = umax at the cursor
            offset[k] = base * ATLAS_PERIOD + cursor + (-self.umin[k] if sign > 0 else self.umax[k])
            direction[k] = sign
            cursor += span + gap
        return offset, direction

    # -- queries --------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.length)

    @property
    def total_length(self) -> float:
        return float(self.length.sum())

    def local(self, seg: np.ndarray | int, x: np.ndarray, y: np.ndarray):
        """Local (u, y) of world xy in segment(s) ``seg``."""
        dx = x - self.A[seg, 0]
        dy = y - self.A[seg, 1]
        return dx * self.T[seg, 0] + dy * self.T[seg, 1], dx * self.N[seg, 0] + dy * self.N[seg, 1]

    def inside(self, seg, x, y, z, eps: float = _EPS) -> np.ndarray:
        """Whether world points lie strictly inside segment(s) ``seg``."""
        u, yl = self.local(seg, x, y)
        e = (yl / self.Wseg[seg]) ** 2 + ((z - self.zc) / self.Hseg[seg]) ** 2
        return (u > self.umin[seg] + eps) & (u < self.umax[seg] - eps) & (e < 1.0 - eps) & (z > eps)

    def segment_of(self, p: np.ndarray) -> int:
        """Index of a segment that contains the world point ``p`` (ValueError if none)."""
        x, y, z = (np.full(len(self), float(v)) for v in p)
        ok = np.flatnonzero(self.inside(np.arange(len(self)), x, y, z, eps=0.0))
        if ok.size == 0:
            raise ValueError(f"point {p} is outside the tunnel")
        return int(ok[0])

    def centerline(self, ds: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
        """Polyline centreline sampled every ``ds`` m: arc length (K,) and xy (K,2)."""
        s = np.arange(0.0, self.total_length, ds)
        seg = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, len(self) - 1)
        off = s - self.s0[seg]
        return s, self.A[seg] + off[:, None] * self.T[seg]

    # -- ray casting ----------------------------------------------------------------
    def cast(self, origin: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, *,
             max_steps: int = 12, max_range: float = 80.0) -> Hits:
        """Cast rays from one ``origin`` (3,) along unit directions ``(dx, dy, dz)`` (world,
        float32 arrays of one length).

        Rays are processed in groups sharing their current segment, so every group works
        with scalar segment parameters; a group's rays that leave into a neighbour form
        the next step's group of that neighbour.
        """
        o = np.asarray(origin, dtype=np.float64)
        ox, oy, oz = float(o[0]), float(o[1]), float(o[2])
        n_rays = dx.shape[0]
        f32 = np.float32
        t_out = np.empty(n_rays, dtype=f32)
        seg_out = np.empty(n_rays, dtype=np.int32)
        kind_out = np.empty(n_rays, dtype=np.uint8)
        u_out = np.empty(n_rays, dtype=f32)
        y_out = np.empty(n_rays, dtype=f32)
        n_seg = len(self)
        zr = oz - self.zc
        start, u0_all, y0_all, c_all, reach = self._from_origin(ox, oy, oz)
        queue: list[tuple[int, np.ndarray | None]] = [(start, None)]
        for step in range(max_steps):
            nxt: dict[int, list[np.ndarray]] = {}
            for j, idx in queue:
                if idx is None:
                    ax, ay, az = dx, dy, dz
                else:
                    ax, ay, az = dx[idx], dy[idx], dz[idx]
                Tx, Ty = f32(self.T[j, 0]), f32(self.T[j, 1])
                u0, y0, c = f32(u0_all[j]), f32(y0_all[j]), f32(c_all[j])
                iW2, iH2 = f32(1.0 / self.Wseg[j] ** 2), f32(1.0 / self.Hseg[j] ** 2)
                du = ax * Tx
                du += ay * Ty
                dl = ay * Tx
                dl -= ax * Ty  # N = (-Ty, Tx)
                # arch: (y0 + t dl)^2/W^2 + (zr + t dz)^2/Hs^2 = 1, larger root
                a = dl * dl
                a *= iW2
                a += az * az * iH2
                b = dl * f32(y0 * iW2)
                b += az * f32(zr * iH2)
                disc = b * b
                disc -= a * c
                np.maximum(disc, 0.0, out=disc)
                np.sqrt(disc, out=disc)
                disc -= b
                with np.errstate(divide="ignore", invalid="ignore"):
                    t_exit = np.divide(disc, a, out=disc)
                    inv = 1.0 / du
                    t_cap = np.where(inv > 0, f32(self.umax[j]) - u0, f32(self.umin[j]) - u0)
                    t_cap *= inv
                    if idx is not None:
                        t_cap[~(t_cap >= 0)] = np.inf
                    t_floor = np.where(az < -1e-7, f32(-oz) / az, f32(np.inf))
                kind = (t_cap < t_exit).view(np.uint8) * np.uint8(CAP)
                np.minimum(t_exit, t_cap, out=t_exit)
                floor_hit = t_floor <= t_exit
                np.minimum(t_exit, t_floor, out=t_exit)
                kind[floor_hit] = FLOOR
                final = floor_hit
                if self.duct_r > 0:
                    duct = self._duct_hits(j, ox, oy, oz, ax, ay, az, du, dl, t_exit)
                    if duct is not None:
                        sel, t_d = duct
                        t_exit[sel] = t_d
                        kind[sel] = DUCT
                        final = final.copy()
                        final[sel] = True
                u_hit = u0 + t_exit * du
                y_hit = y0 + t_exit * dl
                cont = np.zeros(t_exit.shape, dtype=bool)
                if step < max_steps - 1:
                    live = ~final
                    live &= t_exit < max_range
                    for k, near in ((j + 1, u_hit > f32(self.umax[j] - reach)),
                                    (j - 1, u_hit < f32(self.umin[j] + reach))):
                        if not 0 <= k < n_seg:
                            continue
                        cand = np.flatnonzero(near & live & ~cont)
                        if cand.size == 0:
                            continue
                        ins = self._inside_along(k, ox, oy, oz, ax[cand], ay[cand], az[cand], t_exit[cand])
                        go = cand[ins]
                        if go.size:
                            cont[go] = True
                            nxt.setdefault(k, []).append(go if idx is None else idx[go])
                fin = ~cont
                if idx is None and not cont.any():
                    t_out[:], seg_out[:], kind_out[:] = t_exit, j, kind
                    u_out[:], y_out[:] = u_hit, y_hit
                    continue
                where_ = np.flatnonzero(fin)
                out_idx = where_ if idx is None else idx[where_]
                t_out[out_idx] = t_exit[where_]
                seg_out[out_idx] = j
                kind_out[out_idx] = kind[where_]
                u_out[out_idx] = u_hit[where_]
                y_out[out_idx] = y_hit[where_]
            if not nxt:
                break
            queue = [(k, np.concatenate(v) if len(v) > 1 else v[0]) for k, v in nxt.items()]
        pz = f32(oz) + t_out * dz
        return Hits(t_out, seg_out, kind_out, u_out, y_out, pz)

    def _from_origin(self, ox: float, oy: float, oz: float) -> tuple:
        """What a cast from one origin needs of every segment, kept for the last origin
        (an actor's depth test casts from one camera several times per frame): the
        origin's segment, its local (u, y) in every segment, its arch constant, and how far
        before its end a segment's points can already lie inside the neighbour."""
        memo = getattr(self, "_origin_memo", None)
        if memo is not None and memo[0] == (ox, oy, oz):
            return memo[1]
        n_seg = len(self)
        u0_all, y0_all = self.local(np.arange(n_seg), np.full(n_seg, ox), np.full(n_seg, oy))
        zr = oz - self.zc
        c_all = y0_all**2 / self.Wseg**2 + zr**2 / self.Hseg**2 - 1.0
        reach = float(self.Wseg.max()) + 0.1 + float(np.maximum(self.umax - self.length, -self.umin).max())
        got = (self.segment_of(np.array([ox, oy, oz])), u0_all, y0_all, c_all, reach)
        self._origin_memo = ((ox, oy, oz), got)
        return got

    def _duct_hits(self, j, ox, oy, oz, ax, ay, az, du, dl, t_exit):
        """Rays of a group that hit segment j's duct before leaving the segment: their
        indices and hit distances (or None). The duct is the cylinder
        ``(y - duct_y)^2 + (z - duct_z)^2 = duct_r^2`` along the segment."""
        f32 = np.float32
        Tx, Ty = self.T[j]
        Ax, Ay = self.A[j]
        py = f32((oy - Ay) * Tx - (ox - Ax) * Ty - self.duct_y)
        pz = f32(oz - self.duct_z)
        c = float(py) ** 2 + float(pz) ** 2 - self.duct_r**2
        if c <= 0:  # the camera inside the duct cannot happen; be safe
            return None
        b = dl * py
        b += az * pz
        cand = np.flatnonzero(b < 0)  # moving toward the duct axis
        if cand.size == 0:
            return None
        dlc, azc, bc = dl[cand], az[cand], b[cand]
        a = dlc * dlc + azc * azc
        disc = bc * bc - a * f32(c)
        ok = disc > 0
        t_d = (-bc - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(a, f32(1e-12))
        ok &= t_d < t_exit[cand]
        # the hit must lie on this segment's piece of duct
        u0 = f32((ox - Ax) * Tx + (oy - Ay) * Ty)
        u_d = u0 + t_d * du[cand]
        ok &= (u_d >= f32(self.umin[j])) & (u_d <= f32(self.umax[j]))
        if not ok.any():
            return None
        return cand[ok], t_d[ok]

    def _inside_along(self, k: int, ox: float, oy: float, oz: float, ax, ay, az, t) -> np.ndarray:
        """Whether the points ``origin + t * (ax, ay, az)`` lie strictly inside segment k."""
        f32 = np.float32
        Tx, Ty = self.T[k]
        Ax, Ay = self.A[k]
        u0 = f32((ox - Ax) * Tx + (oy - Ay) * Ty)
        y0 = f32((oy - Ay) * Tx - (ox - Ax) * Ty)
        u = u0 + t * (ax * f32(Tx) + ay * f32(Ty))
        yl = y0 + t * (ay * f32(Tx) - ax * f32(Ty))
        z = f32(oz) + t * az
        e = yl * yl * f32(1.0 / self.Wseg[k] ** 2)
        zz = z - f32(self.zc)
        e += zz * zz * f32(1.0 / self.Hseg[k] ** 2)
        return (u > f32(self.umin[k] + _EPS)) & (u < f32(self.umax[k] - _EPS)) & (e < f32(1.0 - _EPS)) & (z > f32(_EPS))

    def normals(self, hits: Hits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit surface normals at the hits, pointing into the tunnel (toward the viewer),
        as float32 components (nx, ny, nz)."""
        f32 = np.float32
        seg = hits.seg
        gy = hits.y * (-1.0 / self.Wseg[seg] ** 2).astype(f32)
        nz = (hits.z - f32(self.zc)) * (-1.0 / self.Hseg[seg] ** 2).astype(f32)
        Tx = self.T[seg, 0].astype(f32)
        Ty = self.T[seg, 1].astype(f32)
        nx = -Ty * gy  # N = (-Ty, Tx)
        ny = Tx * gy
        floor = hits.kind == FLOOR
        nx[floor] = 0.0
        ny[floor] = 0.0
        nz[floor] = 1.0
        duct = np.flatnonzero(hits.kind == DUCT)
        if duct.size:
            gy = (hits.y[duct] - f32(self.duct_y))
            nx[duct] = -Ty[duct] * gy
            ny[duct] = Tx[duct] * gy
            nz[duct] = hits.z[duct] - f32(self.duct_z)
        cap = np.flatnonzero(hits.kind == CAP)
        if cap.size:
            # an end plane faces back into its segment
            sgn = np.where(hits.u[cap] > 0.5 * self.length[seg[cap]], -1.0, 1.0).astype(f32)
            nx[cap] = sgn * Tx[cap]
            ny[cap] = sgn * Ty[cap]
            nz[cap] = 0.0
        inv = 1.0 / np.sqrt(nx * nx + ny * ny + nz * nz)
        return nx * inv, ny * inv, nz * inv
