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

#: Hit kinds returned by :meth:`Tunnel.cast`.
WALL, FLOOR, CAP = 0, 1, 2
_EPS = 1e-4


@dataclass(frozen=True, eq=False)
class Hits:
    """Ray-cast result per ray: distance ``t`` (m, along the unit ray), segment index,
    kind (WALL / FLOOR / CAP) and the hit point in the segment's local coordinates."""

    t: np.ndarray
    seg: np.ndarray
    kind: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray


class Tunnel:
    """The drift's geometry; build with :meth:`generate`."""

    def __init__(self, A: np.ndarray, heading: np.ndarray, length: np.ndarray,
                 turn: np.ndarray, params: SynthParams) -> None:
        self.params = params
        self.W = float(params.half_width)
        self.Hs = float(params.arch_height)
        self.zc = float(params.arch_center)
        self.A = np.asarray(A, dtype=np.float64)
        self.heading = np.asarray(heading, dtype=np.float64)
        self.length = np.asarray(length, dtype=np.float64)
        self.T = np.stack([np.cos(self.heading), np.sin(self.heading)], axis=1)
        self.N = np.stack([-np.sin(self.heading), np.cos(self.heading)], axis=1)
        n = len(self.length)
        # turn[i] is the heading change at the joint between segment i and i+1 (n-1 values)
        ext = self.W * np.tan(np.abs(np.asarray(turn, dtype=np.float64)) / 2.0) + 0.01
        self.umin = np.zeros(n)
        self.umax = self.length.copy()
        self.umin[1:] -= ext
        self.umax[:-1] += ext
        self.s0 = np.concatenate([[0.0], np.cumsum(self.length)[:-1]])
        # floor half-width (where the arch meets the floor)
        self.floor_half_width = self.W * np.sqrt(max(0.0, 1.0 - (self.zc / self.Hs) ** 2))
        self.theta_floor = -np.arcsin(min(1.0, self.zc / self.Hs))
        self.arch_radius = float(np.sqrt((self.W**2 + self.Hs**2) / 2.0))
        self.arch_length = (np.pi - 2.0 * self.theta_floor) * self.arch_radius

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
            # consume the draws even when unused so presets differ only where they should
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
        return cls(A, h, L, np.array(turns), params)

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
        e = (yl / self.W) ** 2 + ((z - self.zc) / self.Hs) ** 2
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
    def cast(self, origin: np.ndarray, d: np.ndarray, *, max_steps: int = 10,
             max_range: float = 80.0) -> Hits:
        """Cast rays from one ``origin`` (3,) along unit directions ``d`` (N,3) in W."""
        o = np.asarray(origin, dtype=np.float64)
        ox, oy, oz = float(o[0]), float(o[1]), float(o[2])
        n_rays = d.shape[0]
        dt = d.dtype
        t_out = np.empty(n_rays, dtype=dt)
        seg_out = np.empty(n_rays, dtype=np.int32)
        kind_out = np.empty(n_rays, dtype=np.uint8)
        dx = np.ascontiguousarray(d[:, 0])
        dy = np.ascontiguousarray(d[:, 1])
        dz = np.ascontiguousarray(d[:, 2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(dz < -1e-7, -oz / dz, np.inf).astype(dt)
        # origin in every segment's local frame (scalars per segment)
        u0_all, y0_all = self.local(np.arange(len(self)), np.full(len(self), ox), np.full(len(self), oy))
        iW2 = 1.0 / self.W**2
        iH2 = 1.0 / self.Hs**2
        zr = oz - self.zc
        start = self.segment_of(o)
        idx = None  # None: all rays, all in segment `start`
        cur: np.ndarray | int = start
        n_seg = len(self)
        for step in range(max_steps):
            if idx is None:
                Tx, Ty = self.T[start]
                Nx, Ny = self.N[start]
                u0, y0 = u0_all[start], y0_all[start]
                umin, umax = self.umin[start], self.umax[start]
                ax, ay, az, tf = dx, dy, dz, t_floor
            else:
                Tx, Ty = self.T[cur, 0].astype(dt), self.T[cur, 1].astype(dt)
                Nx, Ny = self.N[cur, 0].astype(dt), self.N[cur, 1].astype(dt)
                u0, y0 = u0_all[cur].astype(dt), y0_all[cur].astype(dt)
                umin, umax = self.umin[cur].astype(dt), self.umax[cur].astype(dt)
                ax, ay, az, tf = dx[idx], dy[idx], dz[idx], t_floor[idx]
            du = ax * Tx + ay * Ty
            dl = ax * Nx + ay * Ny
            a = dl * dl * iW2 + az * az * iH2
            b = dl * (y0 * iW2) + az * (zr * iH2)
            c = y0 * y0 * iW2 + zr * zr * iH2 - 1.0
            disc = b * b - a * c
            np.maximum(disc, 0.0, out=disc)
            with np.errstate(divide="ignore", invalid="ignore"):
                t_wall = (np.sqrt(disc) - b) / a
                t_cap = np.where(du > 0, (umax - u0) / du, (umin - u0) / du)
            t_cap = np.where(np.abs(du) > 1e-9, t_cap, np.inf)
            t_exit = np.minimum(t_wall, t_cap)
            kind = np.where(t_cap < t_wall, CAP, WALL).astype(np.uint8)
            floor_hit = tf <= t_exit
            t_exit = np.where(floor_hit, tf, t_exit)
            kind[floor_hit] = FLOOR
            # candidates to continue: wall/cap exits that lie inside a neighbour segment
            go_on = (~floor_hit) & (t_exit < max_range)
            seg_here = np.full(t_exit.shape, start, dtype=np.int32) if idx is None else cur
            nxt = np.full(t_exit.shape, -1, dtype=np.int32)
            if step < max_steps - 1 and np.any(go_on):
                cand = np.flatnonzero(go_on)
                tc = t_exit[cand].astype(np.float64)
                px = ox + tc * ax[cand]
                py = oy + tc * ay[cand]
                pz = oz + tc * az[cand]
                sc = seg_here[cand]
                for delta in (1, -1):
                    j = sc + delta
                    valid = (j >= 0) & (j < n_seg) & (nxt[cand] < 0)
                    if not np.any(valid):
                        continue
                    jj = np.clip(j, 0, n_seg - 1)
                    ins = valid & self.inside(jj, px, py, pz)
                    nxt[cand[ins]] = jj[ins]
            cont = nxt >= 0
            fin = ~cont
            out_idx = np.flatnonzero(fin) if idx is None else idx[fin]
            t_out[out_idx] = t_exit[fin]
            seg_out[out_idx] = seg_here[fin]
            kind_out[out_idx] = kind[fin]
            if not np.any(cont):
                break
            idx = np.flatnonzero(cont) if idx is None else idx[cont]
            cur = nxt[cont]
        # local coordinates of the hit points
        tt = t_out.astype(np.float64)
        px = ox + tt * dx
        py = oy + tt * dy
        pz = oz + tt * dz
        u, yl = self.local(seg_out, px, py)
        return Hits(t_out, seg_out, kind_out, u.astype(dt), yl.astype(dt), pz.astype(dt))

    def normals(self, hits: Hits, d: np.ndarray) -> np.ndarray:
        """Unit surface normals (N,3) at the hits, facing the incoming rays."""
        seg = hits.seg
        gy = hits.y / self.W**2
        gz = (hits.z - self.zc) / self.Hs**2
        nx = self.N[seg, 0] * gy
        ny = self.N[seg, 1] * gy
        nz = gz
        floor = hits.kind == FLOOR
        cap = hits.kind == CAP
        nx = np.where(floor, 0.0, nx)
        ny = np.where(floor, 0.0, ny)
        nz = np.where(floor, 1.0, nz)
        nx = np.where(cap, self.T[seg, 0], nx)
        ny = np.where(cap, self.T[seg, 1], ny)
        nz = np.where(cap, 0.0, nz)
        n = np.stack([nx, ny, nz], axis=1).astype(d.dtype)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        flip = np.einsum("ij,ij->i", n, d) > 0
        n[flip] *= -1.0
        return n
