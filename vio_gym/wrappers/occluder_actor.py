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
