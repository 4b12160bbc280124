"""The occluder as an actor: where a person or a machine stands, how d moves it, and how
it is drawn on a sequence that has no geometry.

Placement. The actor stands centred in front of camera 0 at the horizontal distance
``Z`` that makes it cover the requested fraction ``p`` of the image (found by bisection
on the rendered silhouette at the reference pose, averaged over four gait phases). With
geometry (the synthetic drift) it stands on the floor, facing away, and keeps its
distance: it follows the robot along the drift (its frame is camera 0's smoothed pose
-- averaged over +-0.5 s, so the robot's gait does not shake it -- projected onto the
floor and moved ``Z`` ahead along the optical axis). Without geometry (bags, EuRoC) it
is centred on the optical axis at ``Z`` from camera 0, upright in the image.

Dynamics, ``d = F_mask / F_dataset``. The actor has its own clock: at camera frame ``k``
(0 at reset) it has made ``m_k = floor(d k)`` updates of one dataset frame each, so its
own time is ``tau_k = m_k / F_dataset`` (s). Below d = 1 it holds each state for ``1/d``
frames (d = 0.05: frozen for 20 frames, then one step); above, it advances ``d`` frames
of its motion per camera frame. Its own motion at ``tau`` is

- a gait (or, for the machine, turning wheels) of a walk at the pace ``v``: it has walked
  ``v * tau`` metres, so its stance foot moves backward relative to its hips at exactly
  ``d * v`` (m/s of camera time, on average over the frames of a hold below d = 1);
- a lateral wander ``y(tau) = A sin(2 pi tau / 6 s + phase)`` (A = 0.15 m for a person,
  0.10 m for a machine; peak speed ``2 pi A / 6 s * d``).

``v`` is the robot's mean speed over the sequence's ground truth, so at d = 1 the actor
walks at the pace it keeps (a person leading the robot), or :data:`WALKING_PACE` (1.4 m/s,
a person's preferred walking speed) when the ground truth moves less than
:data:`MIN_PACE` on average (a person walking about in front of a standing camera).
Never aliasing: the gait and the wander are band-limited against the camera rate, as
the cut-outs' sway is (:data:`~vio_gym.wrappers.occlusion.MIN_PERIOD_FRAMES`): where d
would make a gait cycle (a stride, or the machine's shortest rocking period) five camera
frames or shorter, the gait's cadence is capped instead: its phase advances by at most
a fifth of a cycle per frame (at d = 20 a person walking 0.75 m/s would make 0.58 strides
per frame, which the camera sees as a slow backward gait; capped, its limbs move as at
5.2 m/s, four strides a second), while
the metres it walks (:meth:`ActorMotion.distance`, ``d v`` per second) are not capped;
likewise the wander's period never drops below five frames (d > 24 at 20 Hz).
Its distance to the robot is not scaled by d: the actor keeps station, as the paper's
centred masks keep their size, so its speed over the floor is the robot's plus its own
motion times d.

Drawn in the drift (styles ``rendered``, ``hivis``) from key views (:class:`ActorSprites`):
the exact caster renders the whole actor at the placement's reference pose for
:data:`SPRITE_PHASES` phases of its gait cycle (a stride; for the machine a turn of its
wheels, its body level) and :data:`SPRITE_WANDERS` offsets across its wander -- lazily, the
first time a frame needs one, kept for the run -- lit by the headlamp and with each pixel's
distance and material. A frame takes the nearest key view (phase within 1/64 of a cycle,
wander within half a step: 2.5 cm) and warps it into each camera by the rigid motion left
(the robot's gait about the smoothed frame the actor follows, the wander's remainder, the
machine's body rock) through a plane fitted to the key view's depth, each pixel's own
ray through the calibration's distortion, taking the key's nearest pixel; then depth-tests
it against the drift, exactly where the drift comes near, and applies vignetting and the
scene's sensor (shot and read noise from the sequence's noise bank: same seed, same bytes).
The actor's clock is the one above; between key phases the gait steps by at most 1/32 of
a cycle (at d = 1 the person makes a stride in about 34 frames). ``Occlusion.exact_actor``
casts every frame exactly instead (what the key views are checked against:
``tests/test_occluder_sprites.py``). :data:`ACTOR_VERSION` is recorded with each run.

Drawn without geometry (style ``matched``): the actor is ray-cast into both cameras of
the true calibration (so camera 1 sees it at the disparity of its depth), shaded by a
light at the camera, and its grey levels are mapped per frame to the mean and the
fine-scale contrast (standard deviation of the image minus its Gaussian blur, sigma 2 px:
what a corner detector responds to) of the image region it covers in camera 0, with
sensor noise of the level measured in that region (a robust Laplacian estimate). The
same mapping is applied in both cameras.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass

import cv2
import numpy as np

from vio_gym.calibration import CameraCalibration
from vio_gym.data.synthetic.actors import (
    STRIDE,
    ActorHits,
    Machine,
    Materials,
    Person,
    View,
    cast_actor,
    coarse_camera,
)
from vio_gym.data.synthetic.render import _camera_rays, level_of_detail, sample_albedo
from vio_gym.errors import PerturbationError
from vio_gym.geometry import inv_T, make_T

#: Pace of the actor's own motion at d = 1 when the sequence's ground truth barely moves (m/s).
WALKING_PACE = 1.4
#: Below this mean ground-truth speed (m/s) the sequence counts as standing still.
MIN_PACE = 0.2
#: Lateral wander amplitude (m) and period (s of the actor's own time).
WANDER_AMPLITUDE = {"person": 0.15, "machine": 0.10}
WANDER_PERIOD = 6.0
#: The shortest period (camera frames) of any periodic motion of the actor.
MIN_PERIOD_FRAMES = 4
#: Half width (s) of the window camera 0's pose is averaged over to place the actor.
FOLLOW_HALF_WINDOW = 0.5
_F32 = np.float32
# camera frame <- actor frame when the actor is upright, centred and faces away
_R_C_A_UPRIGHT = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def own_updates(frame: int, dynamics: float) -> int:
    """Updates of the occluder made by camera frame ``frame``: ``floor(d * frame)``."""
    return int(math.floor(dynamics * frame + 1e-9))


def hold_frames(dynamics: float) -> int:
    """Camera frames the occluder holds each state for at ``d < 1`` (1 at d >= 1): at
    d = 0.05 it stays frozen for 20 frames."""
    if dynamics <= 0:
        raise ValueError("a static occluder (d = 0) holds for ever")
    return max(1, round(1.0 / dynamics)) if dynamics < 1 else 1


@dataclass(frozen=True)
class ActorMotion:
    """The actor's own motion against camera frames (see the module docstring).

    Args:
        dynamics: ``d``, updates per camera frame.
        frame_rate: the dataset's camera rate ``F_dataset`` (Hz).
        pace: ``v``, metres walked per second of the actor's own time.
        wander: lateral amplitude ``A`` (m); ``phase`` its phase (rad).
        cycle: metres walked per gait cycle (:data:`STRIDE`; the machine's shortest
            rocking period) -- the band limit of the gait.
    """

    dynamics: float
    frame_rate: float
    pace: float
    wander: float
    phase: float = 0.0
    cycle: float = STRIDE

    def _limit(self, cycles_per_update: float) -> float:
        """Factor (>= 1) by which a motion of ``cycles_per_update`` is slowed so that it
        advances at most 1 / (MIN_PERIOD_FRAMES + 1) cycle per camera frame (a period of
        five frames or more)."""
        per_frame = cycles_per_update * max(self.dynamics, 1.0)
        return max(1.0, per_frame * (MIN_PERIOD_FRAMES + 1))

    def gait_distance(self, frame: int) -> float:
        """The gait's own distance (m, what drives its phase) at camera frame ``frame``:
        :meth:`distance`, divided by the band limit (the cadence is capped beyond it)."""
        return self.distance(frame) / self._limit(self.pace / (self.frame_rate * self.cycle))

    def tau(self, frame: int) -> float:
        """The actor's own time (s) at camera frame ``frame``."""
        return own_updates(frame, self.dynamics) / self.frame_rate

    def distance(self, frame: int) -> float:
        """Metres walked (gait, wheels) by camera frame ``frame``."""
        return self.pace * self.tau(frame)

    def lateral(self, frame: int) -> float:
        """Offset (m, +y of the actor frame: left) of the wander at camera frame ``frame``."""
        slow = self._limit(1.0 / (self.frame_rate * WANDER_PERIOD))
        return self.wander * math.sin(2.0 * math.pi * self.tau(frame) / (WANDER_PERIOD * slow) + self.phase)


def gait_cycle(actor) -> float:
    """Metres walked per cycle of the actor's fastest periodic motion: a stride for a
    person; for the machine, the period of its fastest body rock (``1.3`` rad per wheel
    radian)."""
    if getattr(actor, "kind", "person") == "machine":
        return 2.0 * math.pi * actor.wheel_radius * (actor.width / 2.5) / 1.3
    return STRIDE


def make_actor(footprint: str, vest: bool) -> Person | Machine:
    """The actor of a footprint: ``person`` (1.75 m) or ``machine`` (2.5 m wide)."""
    return Person(vest=vest) if footprint == "person" else Machine(stripes=vest)


def camera_view(cam: CameraCalibration) -> View:
    """Rays of every pixel of ``cam`` at full and half resolution (cached per process)."""
    full, coarse = _camera_rays(json.dumps(cam.to_dict(), sort_keys=True))
    cc = coarse_camera(cam)
    return View(cam, full.reshape(3, cam.height, cam.width), coarse.reshape(3, cc.height, cc.width), cc)


def camera_from_actor(layout: tuple, distance: float) -> np.ndarray:
    """``T_C_A``: camera 0 from the actor frame (no wander) with the actor's back
    ``distance`` m ahead of camera 0, for a placement ``layout``: ``("floor", T_F_C0,
    back)`` -- standing on the floor of its frame F, camera 0 at ``T_F_C0`` moved to
    ``distance + back`` behind F's origin horizontally -- or ``("upright", height, back)``:
    centred and upright on camera 0's optical axis. ``back`` is the horizontal distance
    (m) from the actor's origin to its back (:attr:`Person.back`)."""
    reach = distance + float(layout[-1])
    if layout[0] == "floor":
        T_F_C = np.array(layout[1], dtype=np.float64).reshape(4, 4).copy()
        T_F_C[0, 3] = -reach
        T_F_C[1, 3] = 0.0
        return inv_T(T_F_C)
    return make_T(_R_C_A_UPRIGHT, np.array([0.0, 0.5 * float(layout[1]), reach]))


def _coverage(actor, view: View, layout: tuple, distance: float) -> float:
    """Mean fraction of the view's pixels the actor covers at ``distance`` (four gait phases)."""
    T = camera_from_actor(layout, distance)
    area = 0.0
    for q in range(4):
        prims = actor.pose(0.0, q * STRIDE / 4.0).transformed(T)
        area += cast_actor(prims, view).index.size
    return area / (4.0 * view.cam.width * view.cam.height)


@functools.lru_cache(maxsize=64)
def _solve(actor, rate: float, cam_json: str, layout: tuple) -> tuple[float, float]:
    cam = CameraCalibration.from_dict(json.loads(cam_json))
    full = camera_view(cam)
    coarse = View(full.cam_coarse, full.coarse)  # the search runs on the half-resolution grid
    lo, hi = 0.05, 40.0
    near = _coverage(actor, coarse, layout, lo)
    if near < rate:
        raise PerturbationError(
            f"a {actor.kind} covers at most {near:.3f} of the image (its back {lo} m from the "
            f"camera); cannot cover {rate:.4f}", field="Occlusion.rate")
    for _ in range(18):
        mid = math.sqrt(lo * hi)
        if _coverage(actor, coarse, layout, mid) >= rate:
            lo = mid
        else:
            hi = mid
    distance = math.sqrt(lo * hi)
    return distance, _coverage(actor, full, layout, distance)


def solve_distance(actor, rate: float, cam: CameraCalibration, layout: tuple) -> tuple[float, float]:
    """The distance (m, from camera 0 to the actor's back) at which ``actor`` covers
    ``rate`` of ``cam``'s image on average over its gait, placed by ``layout``
    (:func:`camera_from_actor`), and the fraction it covers there at full resolution.
    Cached per process."""
    if layout[0] == "floor":
        key = ("floor", tuple(np.round(np.asarray(layout[1], dtype=np.float64).ravel(), 9).tolist()),
               float(layout[2]))
    else:
        key = ("upright", round(float(layout[1]), 9), float(layout[2]))
    return _solve(actor, float(rate), json.dumps(cam.to_dict(), sort_keys=True), key)


def _window(t: float, t_max: float) -> np.ndarray:
    """21 times centred on ``t``, +-0.5 s, narrowed near the ends of ``[0, t_max]`` so the
    average stays centred on ``t``."""
    half = max(min(FOLLOW_HALF_WINDOW, t, t_max - t), 0.0)
    return t + np.linspace(-half, half, 21)


def follow_frame(pose_at, T_B_C0: np.ndarray, t: float, distance: float, t_max: float) -> np.ndarray:
    """``T_W_F``: the actor's frame on the floor (z = 0) ``distance`` m ahead of camera 0
    along its optical axis, from camera 0's pose averaged over ``t +- 0.5 s`` (narrower
    within 0.5 s of the ends of ``[0, t_max]``); x along the horizontal optical axis, z up. ``pose_at(times)`` gives
    body poses ``T_W_B`` (N, 4, 4)."""
    T_W_C = pose_at(_window(t, t_max)) @ T_B_C0
    axis = T_W_C[:, :3, 2].mean(axis=0)
    h = axis[:2] / np.linalg.norm(axis[:2])
    centre = T_W_C[:, :3, 3].mean(axis=0)
    R = np.array([[h[0], -h[1], 0.0], [h[1], h[0], 0.0], [0.0, 0.0, 1.0]])
    return make_T(R, np.array([centre[0] + distance * h[0], centre[1] + distance * h[1], 0.0]))


def camera_in_follow_frame(pose_at, T_B_C0: np.ndarray, t: float, t_max: float) -> np.ndarray:
    """``T_F_C0`` at time ``t`` with the averaged camera orientation (for the placement
    search: the camera's height above the floor and its pitch)."""
    T_W_C = pose_at(_window(t, t_max)) @ T_B_C0
    z = T_W_C[:, :3, 2].mean(axis=0)
    x = T_W_C[:, :3, 0].mean(axis=0)
    z /= np.linalg.norm(z)
    x -= z * (x @ z)
    x /= np.linalg.norm(x)
    R_W_C = np.column_stack([x, np.cross(z, x), z])
    T_W_F = follow_frame(pose_at, T_B_C0, t, 0.0, t_max)
    T_W_Cm = make_T(R_W_C, T_W_C[:, :3, 3].mean(axis=0))
    return inv_T(T_W_F) @ T_W_Cm


# -- the 2-D (frame-matched) occluder ------------------------------------------------------
def _noise_sigma(image: np.ndarray, index: np.ndarray) -> float:
    """Sensor noise (grey levels) of ``image`` at pixels ``index``: the median absolute
    response of Immerkaer's 3x3 noise kernel (sum of squares 36), robust to texture."""
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    resp = cv2.filter2D(image.astype(np.float32), cv2.CV_32F, kernel, borderType=cv2.BORDER_REFLECT)
    return float(1.4826 * np.median(np.abs(resp.ravel()[index])) / 6.0)


def matched_shading(hits: ActorHits, view: View, materials: Materials) -> np.ndarray:
    """Albedo times a light at the camera (30 % ambient) at the actor's pixels (float32)."""
    cam = view.cam
    d = view.rays.reshape(3, -1)[:, hits.index]
    n = hits.normal
    lod = level_of_detail(d[0], d[1], d[2], hits.t, n[0], n[1], n[2], 0.5 * (cam.intrinsics[0] + cam.intrinsics[1]))
    x, y = materials.texel_coords(hits.material, hits.tu, hits.tv)
    albedo = sample_albedo(materials.mips, x, y, lod)
    cos = np.maximum(-(d * n).sum(axis=0), 0.0)
    return albedo * (_F32(0.3) + _F32(0.7) * cos)


def local_contrast(image: np.ndarray, mask: np.ndarray) -> float:
    """Standard deviation (grey levels) of ``image`` minus its Gaussian blur (sigma 2 px)
    on ``mask`` away from its outline: the fine-scale contrast a corner detector sees."""
    img = image.astype(np.float32)
    weight = mask.astype(np.float32)
    blur = cv2.GaussianBlur(img * weight, (0, 0), 2.0)
    norm = cv2.GaussianBlur(weight, (0, 0), 2.0)
    inner = cv2.erode(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    if not inner.any():
        inner = mask
    resid = img - blur / np.maximum(norm, 1e-6)
    return float(resid[inner].std())


def matched_values(shades: list[np.ndarray], covered: np.ndarray, index0: np.ndarray,
                   rngs: list[np.random.Generator]) -> list[np.ndarray]:
    """Grey levels of the actor in each camera: ``shades`` (camera 0's at its pixels
    ``index0``) mapped to the mean and the fine-scale contrast (:func:`local_contrast`) of
    ``covered`` -- camera 0's image -- on those pixels, plus sensor noise of the level
    measured there, drawn from ``rngs`` (one per camera). The region's fine-scale
    contrast includes its noise, so the actor's texture takes the rest."""
    h, w = covered.shape
    rows, cols = index0 // w, index0 % w
    # work on the occluder's bounding box (plus the blur's reach)
    y0, y1 = max(int(rows.min()) - 8, 0), min(int(rows.max()) + 9, h)
    x0, x1 = max(int(cols.min()) - 8, 0), min(int(cols.max()) + 9, w)
    bw = x1 - x0
    local = (rows - y0) * bw + (cols - x0)
    crop = np.ascontiguousarray(covered[y0:y1, x0:x1])
    mask = np.zeros(crop.size, bool)
    mask[local] = True
    mask = mask.reshape(crop.shape)
    region = crop.ravel()[local].astype(np.float64)
    mu_s = float(region.mean())
    sigma = _noise_sigma(crop, local)
    texture = math.sqrt(max(local_contrast(crop, mask) ** 2 - sigma**2, 0.0))
    actor = np.zeros(crop.size, np.float32)
    actor[local] = shades[0]
    own = local_contrast(actor.reshape(crop.shape), mask)
    gain = texture / own if own > 1e-9 else 0.0
    mu_o = float(shades[0].mean())
    out = []
    for shade, rng in zip(shades, rngs):
        v = mu_s + gain * (shade.astype(np.float64) - mu_o)
        if sigma > 0:
            v = v + sigma * rng.standard_normal(v.shape)
        out.append(np.clip(np.rint(v), 0, 255).astype(np.uint8))
    return out


# -- the rendered actor as sprites ---------------------------------------------------------
#: Version of the rendered actor's pixels (recorded by runs and benches; bumped when they change).
ACTOR_VERSION = 2
#: Key views per cycle of the actor's gait (a stride; the machine's wheel turn).
SPRITE_PHASES = 32
#: Key views across the lateral wander (from -A to +A).
SPRITE_WANDERS = {"person": 7, "machine": 5}
#: Spacing (px) of the samples the warp's map is computed at (interpolated between them).
SPRITE_STEP = 8
#: Spacing (px) of the samples the drift is depth-tested at (exactly near it).
DEPTH_STEP = 8
#: Pixels by which a key view's camera extends the frame's on every side (so a frame
#: turned a few degrees from the key's still finds the actor's parts outside the key's image).
KEY_MARGIN = 32
#: Largest signal a key view keeps, in units of the sensor's full well over its gain.
_SIGNAL_SCALE = 4.0
#: Spacing (px) of the key views' coarse grid of the actor's largest nearby distance.
_T_HI_STEP = 4
#: Relative distance by which the drift must lie beyond the actor at the corners of a block of
#: the depth test for the block to be trusted (the drift is smooth, not flat, between them).
_CLEARANCE = 0.015
#: Margin (px) round a key view's warped box.
_MARGIN = 12


def sprite_state(actor, distance: float) -> tuple[float, np.ndarray]:
    """``(phase, T_A_K)`` of an actor that has walked (driven) ``distance`` m: the phase in
    [0, 1) of the cycle its key views sample (:func:`sprite_pose`) and the rigid motion of
    its key pose within its frame (the machine's body rock; identity for a person), so that
    ``actor.pose(tau, distance)`` is ``sprite_pose(actor, phase)`` moved by ``T_A_K``
    (exactly for a person; for the machine its wheels rock with the body, by at most 0.4 deg)."""
    if getattr(actor, "kind", "person") == "machine":
        r_w = actor.wheel_radius * actor.width / 2.5
        R, pivot = actor.body_rock(distance)
        return (distance / (2.0 * math.pi * r_w)) % 1.0, make_T(R, pivot - R @ pivot)
    return (distance / STRIDE) % 1.0, np.eye(4)


def sprite_pose(actor, phase: float):
    """The actor's primitives (its frame) at ``phase`` of its cycle (:func:`sprite_state`)."""
    if getattr(actor, "kind", "person") == "machine":
        r_w = actor.wheel_radius * actor.width / 2.5
        return actor.pose(0.0, 2.0 * math.pi * r_w * phase, rock=False)
    return actor.pose(0.0, phase * STRIDE)


@dataclass
class _Key:
    """One key view in one camera (the frame's camera extended by :data:`KEY_MARGIN`): its
    pixel box ``crop`` and over it the uint16 signal (``65535 signal gain / 4``, at
    least 1 on the actor; 0: none), the uint16 ray distance (mm) and the uint8 material + 1
    (0: none); ``plane``: the plane it is warped on, ``n`` (3,) with ``n . X = 1`` (camera
    frame; fitted to the inverse depth of its pixels); ``t_hi``: every
    :data:`_T_HI_STEP`-th pixel of the box, the actor's largest distance (m, float32)
    within ``DEPTH_STEP + 4`` px (0: none)."""

    crop: tuple
    signal: np.ndarray
    t: np.ndarray
    code: np.ndarray
    plane: np.ndarray
    t_hi: np.ndarray
    #: points (3, 36) of the plane on the outline of the key's box (its camera's frame)
    outline: np.ndarray | None = None


class SpriteLayer:
    """The actor in one camera as drawn from a key view: over the pixel box ``crop``
    (y0, y1, x0, x1) where it is (``mask``, bool) and its grey levels (``values``, uint8,
    meaningful where ``mask``). :meth:`hits` and :meth:`pixel_values` give the
    :class:`ActorHits` of its pixels (their distance and material looked up in the key
    view when first read; no normal or texture coordinates: NaN) and their values."""

    def __init__(self, crop: tuple, mask: np.ndarray, values: np.ndarray, key: _Key | None,
                 mapping: np.ndarray | None, width: int, distance=None) -> None:
        self.crop = crop
        self.mask = mask
        self.values = values
        self._key = key
        self._mapping = mapping
        self._width = width
        self._distance = distance

    @staticmethod
    def empty() -> SpriteLayer:
        return SpriteLayer((0, 0, 0, 0), np.zeros((0, 0), bool), np.zeros((0, 0), np.uint8), None, None, 1)

    def _lookup(self, a: np.ndarray) -> np.ndarray:
        out = cv2.remap(a, self._mapping, None, interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0)
        return out[self.mask]

    def hits(self) -> ActorHits:
        if self._key is None or not self.mask.any():
            return ActorHits.empty()
        y0, _, x0, _ = self.crop
        w = self.mask.shape[1]
        local = np.flatnonzero(self.mask.reshape(-1))
        index = (local // w + y0) * self._width + (local % w + x0)
        n = local.size
        nan = functools.partial(_nan, n)
        return ActorHits(index, lambda: self._distance(self._mapping[self.mask]),
                         lambda: nan(3), nan, nan,
                         lambda: (self._lookup(self._key.code).astype(np.int16) - 1).astype(np.int8), ())

    def pixel_values(self) -> np.ndarray:
        """The uint8 values of the actor's pixels, in the order of :meth:`hits`' index."""
        return self.values[self.mask]

    def paste(self, image: np.ndarray) -> None:
        """Draw the actor into ``image`` (H, W) uint8, in place."""
        if self.mask.size == 0:
            return
        y0, y1, x0, x1 = self.crop
        cv2.copyTo(self.values, self.mask.view(np.uint8), image[y0:y1, x0:x1])


class ActorSprites:
    """The rendered actor drawn from key views (sprites) warped per frame.

    The actor's look in a camera depends on its gait phase and its pose relative to the
    camera. That pose changes from frame to frame only by the robot's own motion about
    the smoothed frame the actor follows (a few centimetres, a few degrees) and by the
    actor's lateral wander. So the exact caster renders, once per run and lazily (when a
    frame first needs it; kept in memory), key views of the whole actor at the reference
    pose (the placement's camera, :func:`camera_from_actor`) for :data:`SPRITE_PHASES`
    phases of its cycle and :data:`SPRITE_WANDERS` offsets across its wander, lit by the
    headlamp as the renderer lights it (before vignetting and the sensor), with the ray
    distance and material per pixel. A frame takes the key view of the nearest phase and
    wander offset and warps it into each camera by the rigid motion between the key's
    camera and the frame's (the residual of the robot's motion, the wander's remainder,
    the machine's body rock), through a plane fitted to the key view's depth: per
    pixel its own ray (the calibration's distortion included) meets the plane and is
    projected into the key view (computed every :data:`SPRITE_STEP` px, interpolated),
    and the key's nearest pixel taken (so the texture keeps its fine-scale contrast).
    Then, per frame, on the pixel box the actor lands in: the drift's depth test (every
    :data:`DEPTH_STEP` px with a 10 % margin, exactly from each pixel's own ray where the
    drift comes near: where the feet meet the floor), the vignetting and the sensor of
    the scene (shot and read noise from the sequence's noise bank, gain, gamma,
    quantisation).
    """

    def __init__(self, actor, materials: Materials, renderers: tuple, key_renderers: tuple, T_B_C0: np.ndarray,
                 T_C0_A: np.ndarray, wander: float, store=None) -> None:
        self.actor = actor
        self.materials = materials
        self.renderers = renderers
        self.key_renderers = key_renderers
        self.T_B_C0 = np.asarray(T_B_C0, dtype=np.float64)
        self.T_C0_A = np.asarray(T_C0_A, dtype=np.float64)
        self.wander = float(wander)
        self.n_phase = SPRITE_PHASES
        self.n_wander = SPRITE_WANDERS.get(getattr(actor, "kind", "person"), 5)
        self._keys: dict = {}
        self._lattice: dict = {}
        self._factor: dict = {}
        #: per (camera, wander offset): the actor's frame in the key view's camera
        self._key_from_actor: dict = {}
        self._offsets: np.ndarray | None = None
        #: key views rendered so far (both cameras count as one)
        self.rendered = 0
        #: key views read from the on-disk store (both cameras count as one)
        self.loaded = 0
        #: ``store(spec, frame_bytes, count)``: the on-disk store of the key views
        #: (:meth:`SyntheticSequence.actor_key_store`), opened when the first key is needed;
        #: None: every key rendered in this process
        self._store_factory = store
        self._store = None

    def __reduce__(self):
        # not pickled (renderers and key views): a copy in another process makes its own
        return _no_sprites, ()

    def offsets(self) -> np.ndarray:
        """The wander offsets (m) of the key views (read-only)."""
        got = self._offsets
        if got is None:
            if self.n_wander == 1 or self.wander == 0.0:
                got = np.zeros(1)
            else:
                got = np.linspace(-self.wander, self.wander, self.n_wander)
            got.flags.writeable = False
            self._offsets = got
        return got

    def nearest(self, phase: float, lateral: float) -> tuple[int, int]:
        """Indices of the key view nearest a phase and a wander offset."""
        offsets = self.offsets()
        j = int(np.argmin(np.abs(offsets - lateral)))
        return int(round(phase * self.n_phase)) % self.n_phase, j

    def key_pose(self, j: int) -> np.ndarray:
        """``T_C0_A`` of the key views of wander offset ``j``."""
        return self.T_C0_A @ make_T(np.eye(3), np.array([0.0, float(self.offsets()[j]), 0.0]))

    def key(self, i: int, j: int, cam: int) -> _Key:
        """The key view of phase ``i``, wander offset ``j`` in camera ``cam`` (rendered, in
        both cameras, when first asked for)."""
        got = self._keys.get((i, j, cam))
        if got is None:
            prims = sprite_pose(self.actor, i / self.n_phase).transformed(self.T_B_C0 @ self.key_pose(j))
            digest = _prims_digest(prims)
            store = self.store()
            index = i * self.n_wander + j
            keys = _read_keys(store.get(index), digest, len(self.key_renderers)) if store and store.has(index) else None
            if keys is None:
                keys = [_pack(r, *r.actor_sprite(np.eye(4), prims, self.materials)) for r in self.key_renderers]
                self.rendered += 1
                if store is not None:
                    store.try_put_prefix(index, _key_record(keys, digest))
            else:
                self.loaded += 1
            for c, k in enumerate(keys):
                self._keys[(i, j, c)] = k
            got = self._keys[(i, j, cam)]
        return got

    def store(self):
        """The on-disk store of these key views (opened when first asked for), or None."""
        if self._store is None and self._store_factory is not None:
            factory, self._store_factory = self._store_factory, None
            self._store = factory(self.store_spec(), _record_bytes(self.key_renderers),
                                  self.n_phase * self.n_wander)
        return self._store

    def store_spec(self) -> dict:
        """What, besides the drift and the sensor, decides these key views' pixels: the
        actor's kind and shape (its primitives at the first key's phase), its materials (a
        digest of their albedo), the key cameras, the placement, the wander and the key
        lattice, and :data:`ACTOR_VERSION` (each stored key also carries a digest of the
        primitives it was rendered from, checked when it is read)."""
        import hashlib

        mats = hashlib.sha256()
        for level in self.materials.mips[:1]:
            mats.update(np.ascontiguousarray(level).tobytes())
        mats.update(repr((float(self.materials.mean), float(self.materials.std))).encode())
        return {"actor_version": ACTOR_VERSION, "kind": getattr(self.actor, "kind", "person"),
                "shape": _prims_digest(sprite_pose(self.actor, 0.0)).hex(), "materials": mats.hexdigest(),
                "cameras": [r.cam.to_dict() for r in self.key_renderers],
                "T_B_C0": self.T_B_C0.tobytes().hex(), "T_C0_A": self.T_C0_A.tobytes().hex(),
                "wander": self.wander, "phases": self.n_phase, "wanders": self.n_wander,
                "record": _RECORD_MAGIC.hex()}

    def _grid_rays(self, cam: int) -> np.ndarray:
        """Rays (3, gh, gw) at the warp's sample lattice of camera ``cam``: pixel
        ``S i + (S - 1) / 2`` for ``i = -1 ... ceil(W / S) + 1`` (and likewise in v)."""
        got = self._lattice.get(cam)
        if got is None:
            from vio_gym.data.synthetic.render import pixel_rays

            c = self.renderers[cam].cam
            S = SPRITE_STEP
            us = S * np.arange(-1, -(-c.width // S) + 2) + 0.5 * (S - 1)
            vs = S * np.arange(-1, -(-c.height // S) + 2) + 0.5 * (S - 1)
            U, V = np.meshgrid(us, vs)
            got = pixel_rays(c, U, V).astype(np.float64).reshape(3, *U.shape)
            self._lattice[cam] = got
        return got

    def draw(self, cam: int, key: tuple[int, int], T_C_A: np.ndarray, T_W_B: np.ndarray,
             rng: np.random.Generator | None) -> SpriteLayer:
        """The actor in camera ``cam`` seen from body pose ``T_W_B``, its frame at ``T_C_A``
        from the camera (the key pose's rigid motion included), drawn from key view ``key``
        (:meth:`nearest`); ``rng`` draws the sensor noise."""
        r = self.renderers[cam]
        c = r.cam
        kr = self.key_renderers[cam]
        k = self.key(key[0], key[1], cam)
        if k.signal.size == 0:
            return SpriteLayer.empty()
        T_K_A = self._key_from_actor.get((cam, key[1]))
        if T_K_A is None:
            T_K_A = np.linalg.solve(c.T_B_C, self.T_B_C0) @ self.key_pose(key[1])
            self._key_from_actor[(cam, key[1])] = T_K_A
        M = T_K_A @ inv_T(T_C_A)  # this camera's frame -> the key view's camera frame
        crop = self._warped_box(c, kr, k, M)
        if crop is None:
            return SpriteLayer.empty()
        mapping = self._mapping(cam, k, M, crop)
        code = cv2.remap(k.signal, mapping, None, interpolation=cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        distance = functools.partial(_distance, k, inv_T(M), kr)
        mask = self._depth_test(r, T_W_B, crop, code > 0, k, distance, mapping, float(np.linalg.norm(M[:3, 3])))
        y0, y1, x0, x1 = crop
        factor = self._factor.get(cam)
        if factor is None:  # code to signal, vignetting included
            factor = (r.vignette * _F32(_SIGNAL_SCALE / (65535.0 * r.params.gain))).astype(_F32)
            self._factor[cam] = factor
        values = r.expose_codes(code, factor[y0:y1, x0:x1], rng)
        return SpriteLayer(crop, mask, values, k, mapping, c.width, distance)

    def _mapping(self, cam: int, k: _Key, M: np.ndarray, crop: tuple) -> np.ndarray:
        """(h, w, 2) float32: per pixel of ``crop`` the key view's pixel (in its box) that
        its ray meets on the key's plane, through the motion ``M`` (this camera -> key)."""
        kc = self.key_renderers[cam].cam
        y0, y1, x0, x1 = crop
        h, w = y1 - y0, x1 - x0
        S = SPRITE_STEP
        rays = self._grid_rays(cam)
        gi0, gj0 = y0 // S, x0 // S  # lattice row gi0 lies at pixel S (gi0 - 1) + (S - 1) / 2
        gi1, gj1 = -(-y1 // S) + 2, -(-x1 // S) + 2
        d = rays[:, gi0:gi1, gj0:gj1].reshape(3, -1)
        R, t = M[:3, :3], M[:3, 3]
        Rd = R @ d
        nRd = k.plane @ Rd
        s = (1.0 - k.plane @ t) / np.where(np.abs(nRd) > 1e-9, nRd, 1e-9)
        P = Rd * s + t[:, None]
        uv, _ = kc.project(P.T)
        uv[~((s > 0) & (P[2] > 1e-3))] = -1e4
        uv -= (k.crop[2], k.crop[0])
        grid = uv.reshape(gi1 - gi0, gj1 - gj0, 2).astype(_F32)
        full = cv2.resize(grid, ((gj1 - gj0) * S, (gi1 - gi0) * S), interpolation=cv2.INTER_LINEAR)
        oy, ox = y0 - (gi0 - 1) * S, x0 - (gj0 - 1) * S
        return full[oy:oy + h, ox:ox + w]  # (a view: OpenCV's maps take a row stride)

    def _warped_box(self, c: CameraCalibration, kr, k: _Key, M: np.ndarray) -> tuple | None:
        """The pixel box of camera ``c`` the key view ``k`` of key renderer ``kr`` lands in
        (its box's outline through the plane, plus :data:`_MARGIN`), or None outside the image."""
        if k.outline is None:
            from vio_gym.data.synthetic.render import pixel_rays

            ky0, ky1, kx0, kx1 = k.crop
            n = 9
            u = np.concatenate([np.linspace(kx0, kx1 - 1, n), np.full(n, kx1 - 1), np.linspace(kx1 - 1, kx0, n),
                                np.full(n, kx0)])
            v = np.concatenate([np.full(n, ky0), np.linspace(ky0, ky1 - 1, n), np.full(n, ky1 - 1),
                                np.linspace(ky1 - 1, ky0, n)])
            d = pixel_rays(kr.cam, u, v).astype(np.float64)
            k.outline = d / np.maximum(k.plane @ d, 1e-6)
        M_inv = inv_T(M)
        P = M_inv[:3, :3] @ k.outline + M_inv[:3, 3:4]
        if np.any(P[2] <= 1e-3):
            return 0, c.height, 0, c.width
        uv, _ = c.project(P.T)
        D = DEPTH_STEP  # on the depth test's blocks
        x0 = max(int(math.floor(uv[:, 0].min())) - _MARGIN, 0) // D * D
        x1 = min(-(-(int(math.ceil(uv[:, 0].max())) + _MARGIN + 1) // D) * D, c.width)
        y0 = max(int(math.floor(uv[:, 1].min())) - _MARGIN, 0) // D * D
        y1 = min(-(-(int(math.ceil(uv[:, 1].max())) + _MARGIN + 1) // D) * D, c.height)
        if x1 <= x0 or y1 <= y0:
            return None
        return y0, y1, x0, x1

    @staticmethod
    def _depth_test(r, T_W_B: np.ndarray, crop: tuple, seen: np.ndarray, k: _Key, distance, mapping: np.ndarray,
                    slack: float) -> np.ndarray:
        """``seen`` (h, w) without the pixels the drift hides. The drift's distance is cast
        at every :data:`DEPTH_STEP`-th pixel near the actor and compared with the largest
        distance of the actor within :data:`DEPTH_STEP` + 2 px of it in the key view
        (:attr:`_Key.t_hi`, plus ``slack``: how far the frame's camera is from the key's); a
        block between four such samples is trusted where the drift lies beyond that by
        :data:`_CLEARANCE` at all four (the drift is smooth: its nearest point over a block
        is one of its corners, to the clearance). Every pixel of the other blocks that holds
        the actor is tested exactly from its own ray (the distance it reports): where the
        feet meet the floor."""
        y0, y1, x0, x1 = crop
        h, w = seen.shape
        W = r.cam.width
        D = DEPTH_STEP
        rays = r.rays
        gy = np.arange(0, h + D, D)
        gx = np.arange(0, w + D, D)
        gh, gw = gy.size, gx.size
        py = np.minimum(gy, h - 1)[:, None].repeat(gw, axis=1).reshape(-1)
        px = np.minimum(gx, w - 1)[None, :].repeat(gh, axis=0).reshape(-1)
        # the key-view position of each sample (the mapping, extended past the box's end)
        pts = mapping[py, px]
        t_hi = _remap_at(k.t_hi, pts * _F32(1.0 / _T_HI_STEP))
        ok = t_hi == 0
        near = np.flatnonzero(~ok)
        farther = r.actor_farther(T_W_B)
        if near.size:
            ok[near] = farther(rays[:, (py[near] + y0) * W + px[near] + x0],
                               (t_hi[near] + _F32(slack)) * _F32(1.0 + _CLEARANCE))
        good = ok.reshape(gh, gw).view(np.uint8)
        trusted = (good[:-1, :-1] & good[1:, :-1] & good[:-1, 1:] & good[1:, 1:]).view(bool)
        # the blocks that may hold a pixel of the actor: those with the actor near a corner
        # (every pixel of a block is within DEPTH_STEP px of each corner)
        by = (t_hi > 0).reshape(gh, gw).view(np.uint8)
        held = (by[:-1, :-1] | by[1:, :-1] | by[:-1, 1:] | by[1:, 1:]).view(bool)
        bi, bj = np.nonzero(held & ~trusted)
        if bi.size:
            dy, dx = np.divmod(np.arange(D * D), D)
            ur = (bi[:, None] * D + dy).reshape(-1)
            uc = (bj[:, None] * D + dx).reshape(-1)
            inside = (ur < h) & (uc < w)
            ur, uc = ur[inside], uc[inside]
            keep = seen[ur, uc]
            ur, uc = ur[keep], uc[keep]
            if ur.size:
                # (the distance reported for the pixel, :meth:`SpriteLayer.hits`: its key pixel's
                # point seen from this camera)
                t = distance(mapping[ur, uc])
                front = farther(rays[:, (ur + y0) * W + uc + x0], t)
                seen[ur[~front], uc[~front]] = False
        return seen


def _no_sprites() -> None:
    """What an :class:`ActorSprites` unpickles to: none (made again when first needed)."""
    return None


def _remap_at(a: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``a``'s nearest values (as :func:`cv2.remap` takes them) at (N, 2) float32 points."""
    n = points.shape[0]
    if n == 0:
        return np.zeros(0, a.dtype)
    cols = min(n, 4096)  # (remap's images are below 32767 pixels a side)
    rows = -(-n // cols)
    grid = np.zeros((rows * cols, 2), _F32)
    grid[:n] = points.reshape(-1, 2)
    out = cv2.remap(a, grid.reshape(rows, cols, 2), None, interpolation=cv2.INTER_NEAREST,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.reshape(-1)[:n]


def _distance(k: _Key, M_inv: np.ndarray, kr, points: np.ndarray) -> np.ndarray:
    """Distance (m, float32) from a frame's camera of the points of key view ``k`` (of key
    renderer ``kr``) nearest (N, 2) key-box positions ``points``, ``M_inv`` mapping the key's
    camera frame to the frame's."""
    t = _remap_at(k.t, points).astype(_F32)
    t *= _F32(0.001)
    y0, _, x0, _ = k.crop
    ix = np.clip(np.rint(points[:, 0]).astype(np.intp), 0, k.t.shape[1] - 1) + x0
    iy = np.clip(np.rint(points[:, 1]).astype(np.intp), 0, k.t.shape[0] - 1) + y0
    P = kr.rays[:, iy * kr.cam.width + ix] * t
    P = M_inv[:3, :3].astype(_F32) @ P + M_inv[:3, 3:4].astype(_F32)
    return np.sqrt((P * P).sum(axis=0))


#: What a stored key view record begins with (:func:`_key_record`).
_RECORD_MAGIC = b"VGKEY\x00\x02\x00"
#: Bytes of a record's header per camera: crop (4 int32), t_hi's shape (2 int32), plane (3 float64).
_RECORD_CAM = 48


def _prims_digest(prims) -> bytes:
    """SHA-256 of an actor's primitives (every field's bytes)."""
    import hashlib

    h = hashlib.sha256()
    for a in (prims.kind, prims.R, prims.c, prims.size, prims.material, prims.tex):
        a = np.ascontiguousarray(a)
        h.update(a.dtype.str.encode())
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


def _pad8(n: int) -> int:
    return -(-n // 8) * 8


def _record_bytes(key_renderers) -> int:
    """The largest record of one key view in these key cameras (:func:`_key_record`)."""
    n = len(_RECORD_MAGIC) + 32
    for r in key_renderers:
        H, W = r.cam.height, r.cam.width
        th, tw = -(-H // _T_HI_STEP), -(-W // _T_HI_STEP)
        n += _RECORD_CAM + 2 * _pad8(2 * H * W) + _pad8(H * W) + _pad8(4 * th * tw)
    return n


def _key_record(keys: list, digest: bytes) -> bytes:
    """One key view in every camera as one record: magic, the primitives' digest, then per
    camera its header and its arrays (each at an 8-byte offset), raw: read back bit for bit
    (:func:`_read_keys`)."""
    parts = [_RECORD_MAGIC, digest]
    for k in keys:
        th, tw = k.t_hi.shape
        parts.append(np.array([*k.crop, th, tw], np.int32).tobytes())
        parts.append(np.asarray(k.plane, np.float64).tobytes())
        for a in (k.signal, k.t, k.code, k.t_hi):
            b = np.ascontiguousarray(a).tobytes()
            parts.append(b + bytes(_pad8(len(b)) - len(b)))
    return b"".join(parts)


def _read_keys(record: np.ndarray, digest: bytes, n_cams: int) -> list | None:
    """The key views of a record (:func:`_key_record`; read-only views of it), or None if it
    is not one of the primitives with ``digest`` (another shape or gait: rendered again)."""
    m = len(_RECORD_MAGIC)
    if bytes(record[:m]) != _RECORD_MAGIC or bytes(record[m:m + 32]) != digest:
        return None
    at = m + 32
    keys = []
    try:
        for _ in range(n_cams):
            y0, y1, x0, x1, th, tw = (int(v) for v in np.frombuffer(record, np.int32, 6, at))
            plane = np.frombuffer(record, np.float64, 3, at + 24).copy()
            at += _RECORD_CAM
            h, w = y1 - y0, x1 - x0
            if min(h, w, th, tw) < 0:
                return None
            arrays = []
            for dtype, n, shape in ((np.uint16, h * w, (h, w)), (np.uint16, h * w, (h, w)), (np.uint8, h * w, (h, w)),
                                    (np.float32, th * tw, (th, tw))):
                arrays.append(np.frombuffer(record, dtype, n, at).reshape(shape))
                at += _pad8(n * np.dtype(dtype).itemsize)
            keys.append(_Key((y0, y1, x0, x1), *arrays[:3], plane, arrays[3]))
    except ValueError:  # a record shorter than its header says
        return None
    return keys


def _nan(n: int, rows: int | None = None) -> np.ndarray:
    """NaN float32 of ``n`` values (``rows`` x ``n``): a field a sprite does not carry."""
    return np.full((rows, n) if rows else n, np.nan, _F32)


def _pack(r, crop: tuple, signal: np.ndarray, t: np.ndarray, material: np.ndarray) -> _Key:
    """A key view as :class:`_Key` (from :meth:`Renderer.actor_sprite` of renderer ``r``)."""
    seen = material >= 0
    if signal.size == 0 or not seen.any():
        z = np.zeros((0, 0), np.uint16)
        return _Key((0, 0, 0, 0), z, z, np.zeros((0, 0), np.uint8), np.array([0.0, 0.0, 1.0]),
                    np.zeros((0, 0), _F32))
    g = np.clip(signal * _F32(r.params.gain / _SIGNAL_SCALE), 0.0, 1.0) * _F32(65535.0)
    code = np.where(seen, np.maximum(np.rint(g), 1.0), 0.0).astype(np.uint16)
    t = np.where(seen, t, _F32(0.0)).astype(_F32)
    t_mm = np.rint(np.clip(t, 0.0, 65.0) * _F32(1000.0)).astype(np.uint16)
    y0, _, x0, _ = crop
    rows, cols = np.nonzero(seen)
    # the plane through the actor: inverse depth fitted linear in the normalised image
    # coordinates (a plane n . X = 1 has 1 / z = n . (x, y, 1)), every 4th pixel
    step = slice(None, None, 4)
    d = r.rays[:, (rows[step] + y0) * r.cam.width + cols[step] + x0].astype(np.float64)
    xn = d / d[2]
    inv_z = 1.0 / (t[seen][step].astype(np.float64) * d[2])
    plane = np.linalg.lstsq(xn.T, inv_z, rcond=None)[0]
    reach = 2 * (DEPTH_STEP + 4) + 1  # (the coarse grid's cells are 2 px from any pixel)
    t_hi = cv2.dilate(t, np.ones((reach, reach), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    t_hi = np.ascontiguousarray(t_hi[::_T_HI_STEP, ::_T_HI_STEP]) * _F32(1.0 + 0.5e-3)  # (t is kept to the mm)
    return _Key(tuple(int(a) for a in crop), code, t_mm, (material.astype(np.int16) + 1).astype(np.uint8),
                plane, t_hi)
