"""Actors: an articulated person and a mining machine, as shapes a ray can hit.

An actor is a set of primitives -- ellipsoids, capsules, boxes and capped cylinders --
posed in its own frame A (metres; origin on the floor under its centre, x forward (the
way it faces and walks), y left, z up). :meth:`Person.pose` / :meth:`Machine.pose` give
the primitives at the actor's own time ``tau`` (seconds of its own motion), and
:func:`cast` intersects rays with them exactly (closed-form, vectorised), returning per
ray the distance, the surface normal, the material and surface texture coordinates.

Proportions. The person is ``height`` tall (1.75 m by default, helmet included), with
segment lengths as fractions of the height after Drillis and Contini (1966) -- ankle
0.039 H, shank 0.246 H, thigh 0.245 H, shoulder height 0.818 H, upper arm 0.186 H,
forearm 0.146 H, shoulder breadth 0.259 H. The machine is a load-haul-dump loader seen
from behind: ``width`` wide across the tyres (2.5 m by default), 2.45 m to the cab roof,
3 m long, its rear counterweight 0.3 m above the floor.

Gait. The walk is defined by where the feet go, not by joint angles: relative to the
hip, the stance foot moves backward in a straight line along the floor at exactly the
walking speed (so a walker whose hips move at that speed over the floor has its stance
foot still on the ground), and the swing foot returns forward on a raised arc; hip and
knee angles follow by two-link inverse kinematics. ``distance`` (metres walked, a
function of ``tau`` supplied by the caller) drives the gait phase: one stride is
:data:`STRIDE` metres, the duty factor :data:`DUTY`. The pelvis is 3.5 cm lower in
double support than in single support; where a foot is out of the leg's reach its heel
rises; the arms swing opposite to the legs. The machine's wheels turn by ``distance / wheel radius`` and its body rocks
slightly on its tyres.

Materials. :func:`material_atlas` generates the surface albedo of every material from
the same generators as the rock (:mod:`.texture`: fractal value noise, Voronoi cells),
scaled to a reference mean and standard deviation -- the rock's own, measured on the
scene's atlas, for an actor in the synthetic tunnel -- so an actor is as textured as the
scene it stands in. Retro-reflective strips (the ``hivis`` vest) are flagged per
material: the renderer lights them as retro-reflectors.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from threadpoolctl import ThreadpoolController

from vio_gym.data.synthetic.texture import TEXEL, _fractal, _low, _noise, _voronoi, pyramid

#: Primitive kinds.
ELLIPSOID, CAPSULE, BOX, CYLINDER = 0, 1, 2, 3
#: Materials (rows of the material atlas).
FABRIC, HELMET, BOOT, HAIR, VEST, STRIP, PAINT, TYRE, GLASS, STEEL, GRILLE = range(11)
MATERIAL_NAMES = ("fabric", "helmet", "boot", "hair", "vest", "strip", "paint", "tyre", "glass", "steel",
                  "grille")
#: Materials lit as retro-reflectors (their albedo multiplies a light returned to the lamp).
RETRO = frozenset({STRIP})
#: Gait: metres per stride (two steps) and the share of a stride a foot is on the floor.
STRIDE = 1.3
DUTY = 0.6
#: Texels of one material band of the atlas (along x: around a shape; along y: along it).
BAND_W, BAND_H, BAND_MARGIN = 2048, 640, 64
_F32 = np.float32
_BLAS = ThreadpoolController()


@dataclass(frozen=True, eq=False)
class Primitives:
    """Shapes in one frame: per primitive ``kind``, rotation ``R`` (local -> frame),
    centre ``c`` (m), ``size`` (ellipsoid radii; capsule and cylinder (half length along
    local z, radius, radius); box half extents), ``material`` and ``tex`` (an offset in
    metres into the material's texture, so that no two parts look the same)."""

    kind: np.ndarray
    R: np.ndarray
    c: np.ndarray
    size: np.ndarray
    material: np.ndarray
    tex: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    def transformed(self, T: np.ndarray) -> Primitives:
        """The same shapes expressed in another frame: ``T`` maps this frame to it."""
        T = np.asarray(T, dtype=np.float64)
        return Primitives(self.kind, np.einsum("ij,njk->nik", T[:3, :3], self.R),
                          self.c @ T[:3, :3].T + T[:3, 3], self.size, self.material, self.tex)

    def bounding_radius(self) -> np.ndarray:
        """Radius (m) of a sphere about each centre that holds the whole primitive."""
        s = self.size
        r = np.where(self.kind == ELLIPSOID, s.max(axis=1), 0.0)
        r = np.where(self.kind == CAPSULE, s[:, 0] + s[:, 1], r)
        r = np.where(self.kind == CYLINDER, np.hypot(s[:, 0], s[:, 1]), r)
        return np.where(self.kind == BOX, np.linalg.norm(s, axis=1), r)

    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (min, max) of the shapes in this frame (exact for every kind)."""
        lo, hi = [], []
        for i in range(len(self)):
            R, c, s, k = self.R[i], self.c[i], self.size[i], self.kind[i]
            if k == ELLIPSOID:
                half = np.sqrt((R**2) @ (s**2))
            elif k == BOX:
                half = np.abs(R) @ s
            else:  # capsule / cylinder along local z: half length h, radius r
                h, r = s[0], s[1]
                axis = R[:, 2]
                disc = r * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0))
                half = np.abs(axis) * h + (r if k == CAPSULE else disc)
            lo.append(c - half)
            hi.append(c + half)
        return np.min(lo, axis=0), np.max(hi, axis=0)


class _Builder:
    """Collects primitives (in the actor frame) while an actor is posed."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def ellipsoid(self, c, radii, material, R=None) -> None:
        self.rows.append((ELLIPSOID, np.eye(3) if R is None else R, c, radii, material))

    def box(self, c, half, material, R=None) -> None:
        self.rows.append((BOX, np.eye(3) if R is None else R, c, half, material))

    def capsule(self, a, b, radius, material) -> None:
        self._along(CAPSULE, a, b, radius, material)

    def cylinder(self, a, b, radius, material) -> None:
        self._along(CYLINDER, a, b, radius, material)

    def _along(self, kind, a, b, radius, material) -> None:
        a, b = np.asarray(a, float), np.asarray(b, float)
        v = b - a
        h = float(np.linalg.norm(v))
        z = v / max(h, 1e-9)
        ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = _cross(ref, z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, _cross(z, x), z])
        self.rows.append((kind, R, 0.5 * (a + b), (0.5 * h, radius, radius), material))

    def build(self) -> Primitives:
        n = len(self.rows)
        # texture offsets: a fixed, well-spread position per part (golden-ratio sequence)
        phi = (np.sqrt(5.0) - 1.0) / 2.0
        tex = np.column_stack([(np.arange(n) * phi) % 1.0 * BAND_W * TEXEL,
                               (np.arange(n) * phi * phi) % 1.0 * (BAND_H - 2 * BAND_MARGIN) * TEXEL])
        return Primitives(
            kind=np.array([r[0] for r in self.rows], dtype=np.int8),
            R=np.array([r[1] for r in self.rows], dtype=np.float64),
            c=np.array([r[2] for r in self.rows], dtype=np.float64),
            size=np.array([r[3] for r in self.rows], dtype=np.float64),
            material=np.array([r[4] for r in self.rows], dtype=np.int8),
            tex=tex,
        )


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors (the same numbers, without its general-axis machinery)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _two_link(hip: np.ndarray, ankle: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Knee position of a leg from hip to ankle (sagittal plane x-z), bending forward."""
    v = ankle - hip
    d = float(np.linalg.norm(v))
    d = min(max(d, abs(l1 - l2) + 1e-6), l1 + l2 - 1e-6)
    u = v / max(np.linalg.norm(v), 1e-9)
    a = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d)
    h = np.sqrt(max(l1 * l1 - a * a, 0.0))
    fwd = np.array([u[2], 0.0, -u[0]])  # u turned by +90 deg in x-z: forward of a downward leg
    if fwd[0] < 0:
        fwd = -fwd
    return hip + a * u + h * fwd


@dataclass(frozen=True)
class Person:
    """A walking person (hard hat, coveralls, boots; ``vest``: a high-visibility vest with
    retro-reflective bands)."""

    height: float = 1.75
    vest: bool = False
    kind: str = "person"

    @property
    def back(self) -> float:
        """Horizontal distance (m) from the actor's origin to its back (the trunk's)."""
        return 0.075 * self.height

    @property
    def width(self) -> float:
        """Shoulder breadth plus the arms (m)."""
        return 0.259 * self.height + 4 * 0.026 * self.height

    def foot_path(self, phase: float) -> tuple[float, float]:
        """Foot position relative to the hip's floor projection at gait ``phase`` (cycles):
        forward offset (m) and lift above the floor (m). Stance (the first ``DUTY`` of a
        cycle) runs backward in a straight line at one stride per cycle."""
        f = phase % 1.0
        reach = 0.5 * DUTY * STRIDE  # stance runs from +reach to -reach
        if f < DUTY:
            return reach - STRIDE * f, 0.0
        s = (f - DUTY) / (1.0 - DUTY)  # swing: back to the front, smoothly, lifted
        ease = s * s * (3.0 - 2.0 * s)
        return -reach + 2.0 * reach * ease, 0.11 * np.sin(np.pi * s) ** 1.5

    def pose(self, tau: float, distance: float) -> Primitives:
        """Primitives in the actor frame after walking ``distance`` m (``tau`` s of own time)."""
        H = self.height
        b = _Builder()
        phase = distance / STRIDE
        ankle_h, shank, thigh = 0.039 * H, 0.246 * H, 0.245 * H
        hip_half = 0.052 * H
        # the pelvis: 0.52 H up, 3.5 cm lower in double support (both feet on the floor)
        pelvis_z = 0.52 * H - 0.0175 * (1.0 + np.cos(4.0 * np.pi * (phase - 0.5 * (1.0 - DUTY) / 2.0)))
        sway = 0.012 * H * np.sin(2.0 * np.pi * phase)
        pelvis = np.array([0.0, sway, pelvis_z])
        lean = 0.04  # forward lean of the trunk (rad)
        trunk = _rot_y(lean)
        leg = thigh + shank - 1e-3
        for side, off in ((1.0, 0.0), (-1.0, 0.5)):
            fx, lift = self.foot_path(phase + off)
            hip = pelvis + np.array([0.0, side * hip_half, 0.0])
            drop = hip[2] - ankle_h - lift
            if fx * fx + drop * drop > leg * leg:  # out of reach: the heel rises
                drop = np.sqrt(max(leg * leg - fx * fx, 0.0))
            ankle = np.array([fx, hip[1], hip[2] - drop])
            knee = _two_link(hip, ankle, thigh, shank)
            b.capsule(hip, knee, 0.043 * H, FABRIC)
            b.capsule(knee, ankle, 0.032 * H, FABRIC)
            toe_pitch = -0.35 * (ankle[2] - ankle_h) / 0.11
            b.box(ankle + _rot_y(toe_pitch) @ np.array([0.05, 0.0, -0.5 * ankle_h]),
                  np.array([0.075 * H, 0.03 * H, 0.5 * ankle_h]), BOOT, R=_rot_y(toe_pitch))
        b.ellipsoid(pelvis + np.array([0.0, 0.0, 0.02 * H]), np.array([0.06 * H, 0.1 * H, 0.065 * H]), FABRIC)
        chest = pelvis + trunk @ np.array([0.0, 0.0, 0.19 * H])
        torso_mat = VEST if self.vest else FABRIC
        b.ellipsoid(chest, np.array([0.075 * H, 0.115 * H, 0.165 * H]), torso_mat, R=trunk)
        if self.vest:  # two retro-reflective bands round the torso, one over each shoulder
            for dz in (-0.06 * H, 0.02 * H):
                b.ellipsoid(chest + trunk @ np.array([0.0, 0.0, dz]),
                            np.array([0.077 * H, 0.117 * H, 0.012 * H]), STRIP, R=trunk)
        shoulder_z = 0.818 * H + (pelvis_z - 0.52 * H)
        neck = np.array([lean * 0.3 * H, sway, shoulder_z])
        head = neck + np.array([0.01 * H, 0.0, 0.1 * H])
        b.capsule(neck - np.array([0.0, 0.0, 0.02 * H]), head - np.array([0.0, 0.0, 0.03 * H]), 0.03 * H, HAIR)
        b.ellipsoid(head, np.array([0.058 * H, 0.047 * H, 0.064 * H]), HAIR)
        b.ellipsoid(head + np.array([0.0, 0.0, 0.04 * H]), np.array([0.078 * H, 0.065 * H, 0.044 * H]), HELMET)
        upper, fore = 0.186 * H, 0.146 * H
        for side, off in ((1.0, 0.5), (-1.0, 0.0)):  # an arm swings with the other leg
            swing = 0.32 * np.sin(2.0 * np.pi * (phase + off) + 0.5 * np.pi)
            shoulder = np.array([lean * 0.28 * H, sway + side * 0.1295 * H, shoulder_z - 0.02 * H])
            R_arm = _rot_x(side * 0.07) @ _rot_y(-swing)
            elbow = shoulder + R_arm @ np.array([0.0, 0.0, -upper])
            R_fore = R_arm @ _rot_y(-0.25 - 0.2 * max(swing, 0.0))
            wrist = elbow + R_fore @ np.array([0.0, 0.0, -fore])
            b.capsule(shoulder, elbow, 0.026 * H, torso_mat if self.vest else FABRIC)
            b.capsule(elbow, wrist, 0.022 * H, FABRIC)
            b.ellipsoid(wrist + R_fore @ np.array([0.0, 0.0, -0.04 * H]),
                        np.array([0.02 * H, 0.028 * H, 0.045 * H]), BOOT, R=R_fore)
        return b.build()


@dataclass(frozen=True)
class Machine:
    """A load-haul-dump loader, seen from behind (its x points away from the viewer)."""

    width: float = 2.5
    stripes: bool = False  # retro-reflective tape across the rear (the ``hivis`` style)
    kind: str = "machine"
    wheel_radius: float = 0.62

    @property
    def back(self) -> float:
        """Horizontal distance (m) from the actor's origin to its back (the counterweight)."""
        return 1.57 * self.width / 2.5

    @property
    def height(self) -> float:
        """Floor to cab roof (m): 2.45 m at the default width (scales with the width)."""
        return 2.45 * self.width / 2.5

    def body_rock(self, distance: float) -> tuple[np.ndarray, np.ndarray]:
        """The body's rock on its tyres after driving ``distance`` m: its rotation and the
        point it turns about (the axle height under the centre), in the actor frame."""
        r_w = self.wheel_radius * self.width / 2.5
        spin = distance / r_w
        rock = 0.006 * np.sin(spin * 0.5) + 0.003 * np.sin(spin * 1.3 + 1.0)  # tyre compliance
        return _rot_x(rock) @ _rot_y(0.004 * np.sin(spin * 0.7)), np.array([0.0, 0.0, r_w])

    def pose(self, tau: float, distance: float, rock: bool = True) -> Primitives:
        """Primitives in the actor frame after driving ``distance`` m (``tau`` s of own time);
        ``rock=False``: the body level on its tyres (:meth:`body_rock` not applied)."""
        k = self.width / 2.5
        b = _Builder()
        r_w = self.wheel_radius * k
        spin = distance / r_w  # wheel angle (rad)
        R_body, pivot = self.body_rock(distance)  # the body rocks about the axle height
        if not rock:
            R_body = np.eye(3)

        def body(c, half, mat):
            b.box(pivot + R_body @ (np.asarray(c) * k - pivot), np.asarray(half) * k, mat, R=R_body)

        body((0.0, 0.0, 1.05), (1.5, 0.9, 0.6), PAINT)  # frame and engine bay, 0.45-1.65 m
        body((-1.52, 0.0, 0.65), (0.05, 0.85, 0.35), STEEL)  # rear counterweight, down to 0.3 m
        body((-1.515, 0.0, 1.2), (0.02, 0.55, 0.16), GRILLE)  # radiator grille
        body((-0.55, 0.55, 2.05), (0.5, 0.42, 0.4), PAINT)  # cab, to 2.45 m
        body((-1.06, 0.55, 2.08), (0.012, 0.32, 0.25), GLASS)  # cab rear window
        body((0.9, 0.0, 1.73), (0.55, 0.6, 0.08), STEEL)  # boom beam over the front
        if self.stripes:  # reflective tape across the counterweight and the cab
            body((-1.575, 0.0, 0.9), (0.01, 0.8, 0.03), STRIP)
            body((-1.055, 0.55, 2.38), (0.01, 0.4, 0.025), STRIP)
        for x in (-0.95, 0.95):
            for side in (1.0, -1.0):
                y = side * (1.25 - 0.26) * k
                hub = np.array([x * k, y, r_w])
                half = np.array([0.0, side * 0.25 * k, 0.0])
                b.cylinder(hub - half, hub + half, r_w, TYRE)
        prims = b.build()
        # the tyres' texture turns with the wheels: rotate their local frames about the axle
        wheel = prims.kind == CYLINDER
        spin_R = np.array([[np.cos(spin), -np.sin(spin), 0.0], [np.sin(spin), np.cos(spin), 0.0], [0, 0, 1.0]])
        R = prims.R.copy()
        R[wheel] = R[wheel] @ spin_R
        return Primitives(prims.kind, R, prims.c, prims.size, prims.material, prims.tex)


Actor = Person | Machine


# -- ray casting --------------------------------------------------------------------------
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
        # the first axis of the largest q (np.argmax along axis 0, without its slow strided loop)
        face = np.where((q[0] >= q[1]) & (q[0] >= q[2]), 0, np.where(q[1] >= q[2], 1, 2))
        n = np.where(face == np.arange(3)[:, None], np.sign(p), _F32(0.0))  # the face's axis, signed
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


# -- materials ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Materials:
    """Albedo of every material: a mip pyramid of the atlas (one band of rows per
    material, :data:`MATERIAL_NAMES` order), the reference statistics it was scaled to."""

    mips: list
    mean: float
    std: float

    def texel_coords(self, material: np.ndarray, tu: np.ndarray, tv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Atlas texel coordinates (x, y) of surface coordinates (m) on ``material``: x wraps
        round the band, y wraps inside the band's usable rows."""
        x = tu * _F32(1.0 / TEXEL)
        y = _wrap(tv * _F32(1.0 / TEXEL), BAND_H - 2 * BAND_MARGIN)
        y += material.astype(_F32) * _F32(BAND_H) + _F32(BAND_MARGIN)
        return x, y


def _wrap(v: np.ndarray, period: int) -> np.ndarray:
    """``np.mod(v, period)`` of float32 ``v``, the same numbers: for a power-of-two period
    as ``v - floor(v / period) * period`` (every step exact; ~10x cheaper than np.mod)."""
    if period & (period - 1):
        return np.mod(v, _F32(period))
    k = v * _F32(1.0 / period)
    np.floor(k, out=k)
    k *= _F32(period)
    return np.subtract(v, k, out=k)


def _band(rng: np.random.Generator, material: int) -> np.ndarray:
    """Zero-mean albedo variation of one material (float32, unit-ish standard deviation)
    and its mean offset in reference standard deviations."""
    shape = (BAND_H, BAND_W)
    f32 = np.float32
    rows = np.arange(BAND_H, dtype=f32)[:, None]
    cols = np.arange(BAND_W, dtype=f32)[None, :]
    if material in (FABRIC, VEST, HAIR):
        # woven fabric worn in a mine: fine grain, folds, seams, dust and grease patches
        v = _fractal(rng, shape, (64, 24, 8, 3))
        v += f32(0.8) * np.sin(_low(rng, shape, 180) * f32(3.0))  # folds
        seams = (np.abs(((cols + f32(7.0) * _noise(rng, shape, 200)) / f32(160.0)) % f32(1.0) - f32(0.5)) < 0.012)
        v -= f32(2.0) * seams
        patch, edge = _voronoi(rng, shape, n_points=int(BAND_H * BAND_W / (60.0**2)), scale=4)
        v += f32(0.7) * patch - f32(0.6) * edge
    elif material == HELMET:
        v = f32(0.35) * _fractal(rng, shape, (120, 30, 6)) - f32(1.2) * np.clip(_noise(rng, shape, 60), 0.0, None)
    elif material in (BOOT, TYRE):
        v = _fractal(rng, shape, (48, 12, 4))
        if material == TYRE:  # tread blocks across the tyre
            tread = ((cols / f32(28.0)) % f32(1.0) < 0.45) & (np.abs(((rows / f32(90.0)) % f32(1.0)) - 0.5) < 0.35)
            v += f32(2.2) * tread - f32(1.0)
    elif material == STRIP:
        v = f32(0.15) * _fractal(rng, shape, (40, 8))
    elif material in (PAINT, STEEL, GRILLE):
        # painted steel plate: panel seams, bolt heads, scratches, mud over the lower part
        v = f32(0.5) * _fractal(rng, shape, (160, 40, 10, 3))
        seam = (np.abs((cols / f32(220.0)) % f32(1.0) - 0.5) > 0.494) | (np.abs((rows / f32(150.0)) % f32(1.0) - 0.5) > 0.49)
        v -= f32(2.5) * seam
        bolt = (np.abs((cols + f32(110.0)) % f32(55.0) - f32(27.5)) < 3) & (np.abs((rows + f32(20.0)) % f32(150.0) - f32(75.0)) > 68)
        v += f32(2.0) * bolt
        mud, crack = _voronoi(rng, shape, n_points=int(BAND_H * BAND_W / (45.0**2)), scale=4)
        v += f32(0.8) * np.clip(_low(rng, shape, 300), 0.0, None) * (mud - crack)
        if material == GRILLE:  # radiator slats: a repetitive pattern
            v += f32(1.6) * ((rows % f32(24.0)) < 8) - f32(0.5)
    else:  # GLASS: dark, smooth, dusty
        v = f32(0.3) * _fractal(rng, shape, (200, 50))
    v -= v.mean()
    v /= max(float(v.std()), 1e-6)
    return v.astype(np.float32)


#: Mean albedo of each material in reference standard deviations from the reference mean,
#: and its contrast (standard deviation) relative to the reference's.
_MEAN_OFFSET = {FABRIC: 0.0, HELMET: 2.0, BOOT: -2.0, HAIR: -1.5, VEST: 3.0, STRIP: 4.0,
                PAINT: 1.0, TYRE: -2.4, GLASS: -2.0, STEEL: -0.5, GRILLE: -1.0}
_CONTRAST = {FABRIC: 1.0, HELMET: 0.6, BOOT: 0.7, HAIR: 0.8, VEST: 0.8, STRIP: 0.2,
             PAINT: 1.0, TYRE: 0.7, GLASS: 0.4, STEEL: 1.0, GRILLE: 1.0}


@functools.lru_cache(maxsize=8)
def material_atlas(seed: int, mean: float, std: float) -> Materials:
    """The materials of an actor drawn from ``seed``, albedo scaled to ``mean`` and ``std``
    (in [0, 1]; e.g. the rock's, :func:`reference_statistics`). Cached per process."""
    bands = []
    for m in range(len(MATERIAL_NAMES)):
        v = _band(np.random.default_rng([int(seed), 71, m]), m)
        albedo = _F32(mean + _MEAN_OFFSET[m] * std) + v * _F32(_CONTRAST[m] * std)
        bands.append(np.clip(albedo, 0.02, 0.95))
    atlas = np.clip(np.concatenate(bands, axis=0) * 255.0, 0, 255).astype(np.uint8)
    return Materials(mips=pyramid(atlas), mean=float(mean), std=float(std))


def reference_statistics(mips: list, rows: int) -> tuple[float, float]:
    """Mean and standard deviation (albedo in [0, 1]) of the first ``rows`` rows of a scene
    atlas at full resolution: the rock of the walls and roof."""
    wall = mips[0][:rows:4, ::4].astype(np.float64) / 255.0
    return float(wall.mean()), float(wall.std())


#: Retro-reflective tape returns to the lamp ~30x what a white diffuse surface sends back
#: at the 1-2 deg between a headlamp and a camera 7-8 cm apart (EN ISO 20471 minimum
#: coefficients of retro-reflection: 330 cd/(lx m^2) at 0.2 deg, ~10-25 at 1-1.5 deg,
#: against 1/pi ~ 0.32 for a white Lambertian surface).
RETRO_GAIN = 30.0


class ActorHits:
    """Pixels of a camera whose ray hits the actor: flat pixel ``index`` (K,), distance
    ``t`` (m along the unit ray), unit ``normal`` (3, K) in the camera frame, texture
    coordinates ``tu``, ``tv`` (m), ``material`` per pixel, and ``extra``: the per-pixel
    values of the ``attributes`` asked of :func:`cast_actor` (a tuple of (K,) arrays).

    Every field but ``index`` may be given as a function of no argument, called when the
    field is first read (the renderer reads only some of them)."""

    __slots__ = ("index", "_t", "_normal", "_tu", "_tv", "_material", "_extra")
    _LAZY = ("t", "normal", "tu", "tv", "material", "extra")

    def __init__(self, index: np.ndarray, t, normal, tu, tv, material, extra=()) -> None:
        self.index = index
        self._t, self._normal, self._tu, self._tv, self._material, self._extra = t, normal, tu, tv, material, extra

    def _get(self, name: str):
        value = getattr(self, "_" + name)
        if callable(value):
            value = value()
            setattr(self, "_" + name, value)
        return value

    t = property(lambda self: self._get("t"))
    normal = property(lambda self: self._get("normal"))
    tu = property(lambda self: self._get("tu"))
    tv = property(lambda self: self._get("tv"))
    material = property(lambda self: self._get("material"))
    extra = property(lambda self: self._get("extra"))

    def __getstate__(self) -> dict:
        return {"index": self.index, **{name: self._get(name) for name in self._LAZY}}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["index"], *(state[name] for name in self._LAZY))

    @staticmethod
    def empty(n_extra: int = 0) -> ActorHits:
        z = np.zeros(0, _F32)
        return ActorHits(np.zeros(0, np.int64), z, np.zeros((3, 0), _F32), z, z, np.zeros(0, np.int8),
                         tuple(z for _ in range(n_extra)))

    def subset(self, keep: np.ndarray) -> ActorHits:
        return ActorHits(self.index[keep], self.t[keep], self.normal[:, keep], self.tu[keep],
                         self.tv[keep], self.material[keep], tuple(e[keep] for e in self.extra))


def _half_extents(prims: Primitives, i: int) -> np.ndarray:
    """Half extents of primitive ``i``'s oriented bounding box (local axes)."""
    s, k = prims.size[i], int(prims.kind[i])
    if k == CAPSULE:
        return np.array([s[1], s[1], s[0] + s[1]])
    if k == CYLINDER:
        return np.array([s[1], s[1], s[0]])
    return s


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)


def _pixel_box(prims: Primitives, i: int, cam, r_max: float) -> tuple[int, int, int, int] | None:
    """Rows and columns ``(y0, y1, x0, x1)`` of the image holding every ray that can hit
    primitive ``i`` (camera frame): the projection of its oriented bounding box, 2 px
    wider; the whole image when the box reaches behind the camera; None when no ray can."""
    H, W = cam.height, cam.width
    corners = prims.c[i] + (_CORNERS * _half_extents(prims, i)) @ prims.R[i].T
    z = corners[:, 2]
    if np.all(z <= 0.0):
        return None
    if np.any(z <= 1e-3):
        return (0, H, 0, W)
    xy = corners[:, :2] / z[:, None]
    rad = np.linalg.norm(xy, axis=1)
    xy *= np.minimum(1.0, r_max / np.maximum(rad, 1e-12))[:, None]  # beyond the image: stay beyond
    uv, _ = cam.project(np.column_stack([xy, np.ones(len(xy))]))
    x0, y0 = np.floor(uv.min(axis=0)) - 2
    x1, y1 = np.ceil(uv.max(axis=0)) + 3
    x0, x1 = int(max(x0, 0)), int(min(x1, W))
    y0, y1 = int(max(y0, 0)), int(min(y1, H))
    if x1 <= x0 or y1 <= y0:
        return None
    return y0, y1, x0, x1


@dataclass(frozen=True, eq=False)
class View:
    """A camera's pixel rays at full and at half resolution, for :func:`cast_actor`.

    ``rays``: (3, H, W) float32 unit rays through the pixels (with the camera's distortion)
    in the camera frame; ``coarse``: (3, (H+1)//2, (W+1)//2) the rays of the half-resolution
    grid, sample (i, j) at full-resolution pixel (2j + 0.5, 2i + 0.5) (None: full
    resolution only); ``cam`` and ``cam_coarse``: the matching
    :class:`~vio_gym.calibration.CameraCalibration` (for each primitive's pixel bounds)."""

    cam: object
    rays: np.ndarray
    coarse: np.ndarray | None = None
    cam_coarse: object = None


def coarse_camera(cam):
    """``cam`` on the half-resolution grid of :class:`View` (same distortion)."""
    fx, fy, cx, cy = cam.intrinsics
    return cam.replace(width=(cam.width + 1) // 2, height=(cam.height + 1) // 2,
                       intrinsics=(0.5 * fx, 0.5 * fy, 0.5 * (cx - 0.5), 0.5 * (cy - 0.5)))


def _r_max(rays: np.ndarray) -> float:
    corner = rays[:, [0, 0, -1, -1], [0, -1, 0, -1]]
    return 1.5 * float(np.max(np.linalg.norm(corner[:2] / corner[2], axis=0)))


def boxes_per_primitive(prims: Primitives, cam, rays: np.ndarray) -> list:
    """:func:`_pixel_box` of every primitive, one at a time (the reference :func:`_boxes`
    is checked against, and the cost baseline of ``bench/bench_occlusion.py cost``)."""
    r_max = _r_max(rays)
    return [_pixel_box(prims, i, cam, r_max) for i in range(len(prims))]


def _boxes(prims: Primitives, cam, rays: np.ndarray) -> list:
    """:func:`_pixel_box` of every primitive, all their corners projected at once (the
    same boxes as :func:`boxes_per_primitive`)."""
    r_max = _r_max(rays)
    n = len(prims)
    if n == 0:
        return []
    H, W = cam.height, cam.width
    half = np.stack([_half_extents(prims, i) for i in range(n)])
    corners = prims.c[:, None, :] + (_CORNERS[None, :, :] * half[:, None, :]) @ np.swapaxes(prims.R, 1, 2)
    z = corners[..., 2]
    xy = corners[..., :2] / np.where(z > 1e-3, z, 1.0)[..., None]
    rad = np.linalg.norm(xy, axis=-1)
    xy *= np.minimum(1.0, r_max / np.maximum(rad, 1e-12))[..., None]  # beyond the image: stay beyond
    uv, _ = cam.project(np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1))
    lo = np.floor(uv.min(axis=1)) - 2
    hi = np.ceil(uv.max(axis=1)) + 3
    out: list = []
    for i in range(n):
        if np.all(z[i] <= 0.0):
            out.append(None)
            continue
        if np.any(z[i] <= 1e-3):
            out.append((0, H, 0, W))
            continue
        x0, x1 = int(max(lo[i, 0], 0)), int(min(hi[i, 0], W))
        y0, y1 = int(max(lo[i, 1], 0)), int(min(hi[i, 1], H))
        out.append(None if x1 <= x0 or y1 <= y0 else (y0, y1, x0, x1))
    return out


def _halved(boxes: list, H: int, W: int) -> list:
    """Full-resolution pixel boxes on the half-resolution grid (one sample wider)."""
    out = []
    for box in boxes:
        if box is None:
            out.append(None)
            continue
        y0, y1, x0, x1 = box
        out.append((max(y0 // 2 - 1, 0), min((y1 + 1) // 2 + 1, H), max(x0 // 2 - 1, 0), min((x1 + 1) // 2 + 1, W)))
    return out


def _union(boxes: list) -> tuple[int, int, int, int]:
    """The smallest ``(y0, y1, x0, x1)`` holding every box of ``boxes`` (at least one not None)."""
    b = np.array([box for box in boxes if box is not None])
    return int(b[:, 0].min()), int(b[:, 1].max()), int(b[:, 2].min()), int(b[:, 3].max())


def _to_image(local: np.ndarray, crop: tuple, W: int) -> np.ndarray:
    """Flat image indices (width ``W``) of flat indices ``local`` inside ``crop`` = (y0, y1, x0, x1)."""
    y0, _, x0, x1 = crop
    w = x1 - x0
    return (local // w + y0) * W + (local % w + x0)


def _near_order(prims: Primitives) -> tuple[np.ndarray, np.ndarray]:
    """Primitives nearest first and, per primitive, a float32 distance below which no ray
    from the camera centre meets it (its bounding sphere's, a little short of it)."""
    near = np.linalg.norm(prims.c, axis=1) - prims.bounding_radius()
    near = np.maximum(near * 0.999 - 1e-4, 0.0).astype(_F32)
    return np.argsort(near, kind="stable"), near


#: Share of a primitive's pixel box still open (no nearer hit known) below which only the
#: open rays are gathered and intersected.
_GATHER_SHARE = 0.5


def _better(t: np.ndarray, best: np.ndarray, who: np.ndarray, i: int) -> np.ndarray:
    """Where primitive ``i``'s hits ``t`` beat the nearest so far (``best``, by ``who``): nearer,
    or as near and ``i`` the lower index (ties go to the first primitive, whatever the order
    they are tested in)."""
    better = t < best
    tie = t == best
    if tie.any():
        better |= tie & (who > i)
    return better


def _nearest(prims: Primitives, rays: np.ndarray, boxes: list, crop: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance (h, w) (inf: none) and primitive (h, w) (-1: none) of the rays
    of ``rays`` (3, H, W) inside ``crop`` = (y0, y1, x0, x1) (which holds every box).
    Primitive ``i`` is tested on the rays of ``boxes[i]`` only, nearest primitive first,
    and not on rays already known to hit something nearer than it can be."""
    W = rays.shape[2]
    Y0, Y1, X0, X1 = crop
    w = X1 - X0
    t_best = np.full((Y1 - Y0, w), np.inf, dtype=_F32)
    who = np.full((Y1 - Y0, w), -1, dtype=np.int16)
    flat, t_flat, who_flat = rays.reshape(3, -1), t_best.reshape(-1), who.reshape(-1)
    origin = np.zeros(3)
    order, near = _near_order(prims)
    for i in order:
        box = boxes[i]
        if box is None:
            continue
        y0, y1, x0, x1 = box
        view_t = t_best[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0]
        view_w = who[y0 - Y0:y1 - Y0, x0 - X0:x1 - X0]
        if near[i] > 0 and np.isfinite(view_t).any():
            open_ = view_t > near[i]
            n_open = int(np.count_nonzero(open_))
            if n_open == 0:
                continue
            if n_open < _GATHER_SHARE * open_.size:
                bw = x1 - x0
                sel = np.flatnonzero(open_)
                r, c = sel // bw, sel % bw
                t = intersect(prims, int(i), origin, flat[:, (r + y0) * W + (c + x0)])
                local = (r + (y0 - Y0)) * w + (c + (x0 - X0))
                better = _better(t, t_flat[local], who_flat[local], i)
                t_flat[local[better]] = t[better]
                who_flat[local[better]] = i
                continue
        t = intersect(prims, int(i), origin, np.ascontiguousarray(rays[:, y0:y1, x0:x1]).reshape(3, -1))
        t = t.reshape(y1 - y0, x1 - x0)
        better = _better(t, view_t, view_w, i)
        np.copyto(view_t, t, where=better)
        np.copyto(view_w, np.int16(i), where=better)
    return t_best, who


def _nearest_at(prims: Primitives, rays: np.ndarray, pixels: np.ndarray, boxes: list) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit distance and primitive of the rays of the flat ``pixels`` (ascending) only."""
    W = rays.shape[2]
    flat = rays.reshape(3, -1)
    rows, cols = pixels // W, pixels % W
    t_best = np.full(pixels.size, np.inf, dtype=_F32)
    who = np.full(pixels.size, -1, dtype=np.int16)
    origin = np.zeros(3)
    order, near = _near_order(prims)
    for i in order:
        box = boxes[i]
        if box is None:
            continue
        y0, y1, x0, x1 = box
        a, b = np.searchsorted(rows, (y0, y1))
        if a == b:
            continue
        c = cols[a:b]
        sel = np.flatnonzero((c >= x0) & (c < x1)) + a
        if near[i] > 0:
            sel = sel[t_best[sel] > near[i]]
        if sel.size == 0:
            continue
        t = intersect(prims, int(i), origin, flat[:, pixels[sel]])
        better = _better(t, t_best[sel], who[sel], i)
        t_best[sel[better]] = t[better]
        who[sel[better]] = i
    return t_best, who


def _surfaces(prims: Primitives, d: np.ndarray, t: np.ndarray, who: np.ndarray):
    """Normals (3, N), texture coordinates and materials of hits ``t`` on primitives ``who``
    (the hits of each primitive taken together: one stable sort, no search per primitive)."""
    n = t.size
    normal = np.empty((3, n), _F32)
    tu = np.empty(n, _F32)
    tv = np.empty(n, _F32)
    origin = np.zeros(3)
    who = who.astype(np.intp)
    counts = np.bincount(who, minlength=len(prims)) if n else np.zeros(len(prims), np.intp)
    present = np.flatnonzero(counts)
    if present.size == 1:
        normal[:], tu[:], tv[:] = surface(prims, int(present[0]), origin, d, t)
        return normal, tu, tv, prims.material[who]
    order = np.argsort(who, kind="stable")
    start = 0
    for i in present:
        sel = order[start:start + counts[i]]
        start += counts[i]
        normal[:, sel], tu[sel], tv[sel] = surface(prims, int(i), origin, d[:, sel], t[sel])
    return normal, tu, tv, prims.material[who]


#: Bounding-box area (full-resolution pixels) below which an actor is cast exactly per pixel
#: (below it the exact cast is the cheaper one).
_EXACT_AREA = 150_000
#: Margin by which the scene must lie beyond the actor at a half-resolution sample for its
#: neighbourhood to count as in front without an exact per-pixel test.
_DEPTH_MARGIN = 1.1


class ActorLayer:
    """An actor cast by :func:`cast_layer` on the half-resolution grid: per pixel of
    ``crop`` = (y0, y1, x0, x1) (full resolution; it holds every pixel of the actor) the
    fields of :class:`ActorHits` as dense (h, w) arrays, valid where ``visible``.

    ``field(k)``: 0 distance, 1-3 normal (unit), 4 tu, 5 tv, 6 on the attributes;
    ``who()``: the primitive per pixel (-1: none); ``local``: flat indices into the crop of
    the visible pixels (ascending); ``hits()``: the :class:`ActorHits` of those pixels."""

    def __init__(self, prims: Primitives, crop: tuple, width: int, visible: np.ndarray, make_field, who: np.ndarray,
                 n_attributes: int) -> None:
        self.prims = prims
        self.crop = crop
        self.visible = visible
        self.local = np.flatnonzero(visible.ravel())
        self.index = _to_image(self.local, crop, width)
        self._make_field = make_field
        self._fields: dict = {}
        self._who = who
        self.n_attributes = n_attributes

    def field(self, k: int) -> np.ndarray:
        if k not in self._fields:
            self._fields[k] = self._make_field(k)
        return self._fields[k]

    def who(self) -> np.ndarray:
        return self._who

    def material(self) -> np.ndarray:
        """Material per pixel of the crop (that of the last primitive where there is none)."""
        return self.prims.material[self._who]

    def hits(self) -> ActorHits:
        local = self.local

        def pick(k):
            return lambda: self.field(k).reshape(-1)[local]

        return ActorHits(self.index, pick(0), lambda: np.stack([self.field(k).reshape(-1)[local] for k in (1, 2, 3)]),
                         pick(4), pick(5), lambda: self.prims.material[self._who.reshape(-1)[local]],
                         lambda: tuple(self.field(6 + k).reshape(-1)[local] for k in range(self.n_attributes)))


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

    Cost: every array spans the box of the actor's pixels only; primitives are tested
    nearest first, each on the rays of its own projected box where nothing nearer is known
    yet; the fields the caller does not read are not computed.
    """
    hits, layer = cast_layer(prims_C, view, farther, attributes, n_attributes)
    return hits if layer is None else layer.hits()


def cast_layer(prims_C: Primitives, view: View, farther=None, attributes=None,
               n_attributes: int = 0) -> tuple[ActorHits | None, ActorLayer | None]:
    """:func:`cast_actor`, returning ``(hits, None)`` where the actor is cast exactly per
    pixel and ``(None, layer)`` -- an :class:`ActorLayer` over the actor's pixel box --
    where it is cast on the half-resolution grid. BLAS runs on one thread meanwhile: its
    3 x 3 by 3 x N products gain nothing from a second one, and a second thread waiting
    for work costs more CPU than the products (the same numbers either way)."""
    with _BLAS.limit(limits=1, user_api="blas"):
        return _cast_layer(prims_C, view, farther, attributes, n_attributes)


def _cast_layer(prims_C, view, farther, attributes, n_attributes):
    boxes = _boxes(prims_C, view.cam, view.rays)
    area = sum((b[1] - b[0]) * (b[3] - b[2]) for b in boxes if b is not None)
    if area == 0:
        return ActorHits.empty(n_attributes), None
    if view.coarse is None or area < _EXACT_AREA:
        crop = _union(boxes)
        t, who = _nearest(prims_C, view.rays, boxes, crop)
        local = np.flatnonzero(who.reshape(-1) >= 0)
        index = _to_image(local, crop, view.rays.shape[2])
        return _exact(prims_C, view.rays, index, t.reshape(-1)[local], who.reshape(-1)[local], farther, attributes,
                      n_attributes), None
    return None, _coarse_to_fine(prims_C, view, boxes, farther, attributes, n_attributes)


def _exact(prims, rays, index, t, who, farther, attributes, n_attributes) -> ActorHits:
    if index.size == 0:
        return ActorHits.empty(n_attributes)
    d = rays.reshape(3, -1)[:, index]
    if farther is not None:
        keep = np.flatnonzero(farther(d, t))
        index, t, who, d = index[keep], t[keep], who[keep], d[:, keep]
    if attributes is None:  # the surfaces when first asked for
        surf = functools.cache(lambda: _surfaces(prims, d, t, who))
        return ActorHits(index, t, lambda: surf()[0], lambda: surf()[1], lambda: surf()[2],
                         prims.material[who], ())
    normal, tu, tv, material = _surfaces(prims, d, t, who)
    extra = tuple(attributes(d, t, normal, material))
    return ActorHits(index, t, normal, tu, tv, material, extra)


def _to_pixels(blocks: np.ndarray, h: int, w: int) -> np.ndarray:
    """Per full-resolution pixel of an (h, w) crop the value of its interpolation block:
    pixel (y, x) is interpolated (``cv2.resize`` by 2, bilinear) from the half-resolution
    samples ``(y - 1) // 2`` and the next (clamped), which is block ``((y + 1) // 2,
    (x + 1) // 2)`` of ``blocks`` ((hc + 1, wc + 1): block ``r`` spans samples ``r - 1, r``)."""
    hb, wb = blocks.shape
    src = blocks.view(np.uint8) if blocks.dtype == bool else blocks
    up = cv2.resize(src, (2 * wb, 2 * hb), interpolation=cv2.INTER_NEAREST)[1:h + 1, 1:w + 1]
    return np.ascontiguousarray(up).view(bool) if blocks.dtype == bool else np.ascontiguousarray(up)


def _interior(f: np.ndarray, who: np.ndarray, good: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Which full-resolution pixels of an (h, w) crop are interpolated from the
    half-resolution fields ``f`` ((6 + a, hc, wc): distance, normal, tu, tv, ...) and which are
    cast exactly: a pixel is interior where the four samples it is interpolated from hit one
    primitive, are ``good`` (hits known to be in front of the scene) and no two of them differ
    across a silhouette, a boundary between parts, a crease or a texture seam (the tests of
    the scene's renderer, on the pairs of the block) and none of the blocks around it holds a
    miss; every other pixel of a block that holds a hit, and of the blocks next to one (a
    corner of a part can reach past the samples), is cast exactly. Returns (interior bool (h, w), exact uint8 (h, w))."""
    def pad(a):
        return np.pad(a, [(0, 0)] * (a.ndim - 2) + [(1, 1), (1, 1)], mode="edge")

    pw, pg, pf = pad(who), pad(good), pad(f[:6])
    # jumps between horizontal pairs (hc + 2, wc + 1) and vertical pairs (hc + 1, wc + 2)
    jumps = []
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        jump = pw[a] != pw[b]
        t1, t0 = pf[0][a], pf[0][b]
        jump |= np.abs(t1 - t0) > 0.03 * np.minimum(t1, t0)
        jump |= (pf[1:4][(slice(None), *a)] * pf[1:4][(slice(None), *b)]).sum(axis=0) < 0.95
        jump |= (np.abs(pf[4][a] - pf[4][b]) > 0.04) | (np.abs(pf[5][a] - pf[5][b]) > 0.04)
        jumps.append(jump)
    jx, jy = jumps
    # blocks (hc + 1, wc + 1): block (r, c) holds padded samples r, r + 1 and c, c + 1
    split = jx[:-1] | jx[1:] | jy[:, :-1] | jy[:, 1:]
    ok = pg[:-1, :-1] & pg[1:, :-1] & pg[:-1, 1:] & pg[1:, 1:]
    hit = pw >= 0
    any_hit = (hit[:-1, :-1] | hit[1:, :-1] | hit[:-1, 1:] | hit[1:, 1:]).astype(np.uint8)
    # and away from the outline by a block (a face seen edge-on can hit a sample and miss
    # the pixel beside it; there the exact cast decides, as it does at the outline)
    whole = (hit[:-1, :-1] & hit[1:, :-1] & hit[:-1, 1:] & hit[1:, 1:]).astype(np.uint8)
    inner = ok & ~split & cv2.erode(whole, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE).astype(bool)
    # the first and last pixel rows and columns lie beyond the outermost samples: cast exactly
    inner[[0, -1], :] = False
    inner[:, [0, -1]] = False
    exact = cv2.dilate(any_hit, np.ones((3, 3), np.uint8)) & ~inner.astype(np.uint8)
    return _to_pixels(inner, h, w), _to_pixels(exact, h, w)


def _coarse_to_fine(prims, view: View, boxes: list, farther, attributes, n_attributes) -> ActorLayer:
    rays, coarse = view.rays, view.coarse
    H, W = rays.shape[1:]
    Hc, Wc = coarse.shape[1:]
    halved = _halved(boxes, Hc, Wc)
    # the coarse crop: two samples beyond every box (so no sample at its border is a hit
    # unless the border is the image's: the interpolation sees what it would on the whole grid)
    cy0, cy1, cx0, cx1 = _union(halved)
    ccrop = (max(cy0 - 2, 0), min(cy1 + 2, Hc), max(cx0 - 2, 0), min(cx1 + 2, Wc))
    tc, wc = _nearest(prims, coarse, halved, ccrop)
    hc, wcc = tc.shape
    hit = wc >= 0
    ci = np.flatnonzero(hit.reshape(-1))
    dc = coarse.reshape(3, -1)[:, _to_image(ci, ccrop, Wc)]
    n_fields = 6 + n_attributes
    fields = np.zeros((n_fields, hc * wcc), _F32)  # t, normal (3), tu, tv, attributes
    t_ci = tc.reshape(-1)[ci]
    fields[0, ci] = t_ci
    n, tu, tv, mat = _surfaces(prims, dc, t_ci, wc.reshape(-1)[ci])
    fields[1:4, ci], fields[4, ci], fields[5, ci] = n, tu, tv
    if attributes is not None:
        for k, a in enumerate(attributes(dc, t_ci, n, mat)):
            fields[6 + k, ci] = a
    safe = np.zeros(hc * wcc, bool)
    safe[ci] = True if farther is None else farther(dc, t_ci * _F32(_DEPTH_MARGIN))
    f = fields.reshape(n_fields, hc, wcc)
    # the full-resolution crop: the coarse crop's pixels (it starts on an even pixel)
    crop = (2 * ccrop[0], min(2 * ccrop[1], H), 2 * ccrop[2], min(2 * ccrop[3], W))
    h, w = crop[1] - crop[0], crop[3] - crop[2]
    size = (2 * wcc, 2 * hc)
    interior, bad_full = _interior(f, wc, hit & safe.reshape(hc, wcc), h, w)
    # the primitive of an interior pixel: that of all four samples it is interpolated from
    who_full = _to_pixels(np.pad(wc, ((1, 0), (1, 0)), mode="edge"), h, w)
    visible = interior  # interior: attributes interpolated
    # edges: exact, from each pixel's own ray
    edge = np.flatnonzero(bad_full.reshape(-1))
    edge_px = _to_image(edge, crop, W)
    te, we = _nearest_at(prims, rays, edge_px, boxes)
    keep = np.flatnonzero(we >= 0)
    outer = _exact(prims, rays, edge_px[keep], te[keep], we[keep], farther, attributes, n_attributes)
    edge_local = (outer.index // W - crop[0]) * w + (outer.index % W - crop[2])
    visible.reshape(-1)[edge_local] = True
    who_full.reshape(-1)[edge_local] = we[keep][np.searchsorted(edge_px[keep], outer.index)]

    def up(k: int) -> np.ndarray:
        return np.ascontiguousarray(cv2.resize(np.ascontiguousarray(f[k]), size, interpolation=cv2.INTER_LINEAR)[:h, :w])

    def make_field(k: int) -> np.ndarray:
        if 1 <= k <= 3:  # the normal: interpolated, renormalised, then the edges' own
            if "normal" not in cache:
                normal = np.stack([up(j) for j in (1, 2, 3)])
                with np.errstate(invalid="ignore", divide="ignore"):
                    normal /= np.sqrt((normal * normal).sum(axis=0))[None]
                normal.reshape(3, -1)[:, edge_local] = outer.normal
                cache["normal"] = normal
            return cache["normal"][k - 1]
        out = up(k)
        exact = outer.t if k == 0 else outer.tu if k == 4 else outer.tv if k == 5 else outer.extra[k - 6]
        out.reshape(-1)[edge_local] = exact
        return out

    cache: dict = {}
    return ActorLayer(prims, crop, W, visible, make_field, who_full, n_attributes)
