"""Dynamic occlusion: a person or a machine in front of both cameras, as in a mine.

The occluder is centred in front of camera 0 and covers the fraction ``rate`` (``p``) of
the image; it changes with the dynamic factor ``d = F_mask / F_dataset``. Styles:

- ``rendered`` (on sequences with geometry: the synthetic tunnel): a 3-D person (1.75 m,
  an articulated body with a walking gait) or a machine (a loader 2.5 m wide) stands in
  the drift at the distance that makes it cover ``p``, follows the robot, and is drawn by
  the scene's own renderer: lit by the headlamp with the same fall-off, vignetting and
  sensor noise, textured with materials of the rock's own albedo statistics, hiding only
  what lies behind it (depth-tested per pixel, in both cameras). Each frame is warped
  from key views the scene's caster renders once per run (gait phases x wander offsets,
  :class:`~vio_gym.wrappers.occluder_actor.ActorSprites`): a few ms per stereo frame.
  ``hivis``: the same with retro-reflective strips (a high-visibility vest; reflective
  tape on the machine), which the headlamp lights up.
- ``matched`` (any sequence; the default where there is no geometry): the same actor,
  its silhouette and motion, ray-cast into both cameras of the true calibration at the
  depth its size implies (so camera 1 sees it at the right disparity), its grey levels
  mapped per frame to the mean and contrast of the image region it covers, with that
  region's sensor noise.
- ``paper``: the paper's "centered synthetic masks" that "simulate the spatial footprint of
  personnel and equipment" (its Fig. 2, Sec. IV-B): a centred rectangle of the image's own
  aspect ratio covering ``p`` exactly (to the pixel), so it stays inside the image at every
  ``p < 1`` (at 90 % it leaves 2.6 % of the width on either side), carrying corner-rich
  content that moves rigidly with it -- the "structured motion clusters" of dynamic
  features the paper's text blames for OpenVINS's failure at 30 % -- and swaying sideways
  (below). Footprint ``frame`` by default; ``box``, ``person`` or ``machine`` on request.
- ``textured``, ``black``, ``noise``: the flat cut-out of the paper's centred masks -- a
  silhouette covering ``p`` exactly (to the pixel; clipped by the image border when larger
  than the image), at ``depth`` metres (2 m) in front of camera 0, shifted in camera 1 by
  the stereo disparity of that depth. ``textured`` carries blocky, corner-rich content
  scrolling by ``speed`` pixels per update, ``black`` starves, ``noise`` flickers.
  (``paper`` is the same cut-out with the ``frame`` footprint and content that does not
  scroll within it.)
- ``auto`` (default): ``rendered`` where the sequence has geometry, else ``matched``.

Footprints: ``person``, ``machine``, ``auto`` (a person below 25 %, a machine from 25 %;
``frame`` for ``paper``); ``box`` (a square) and ``frame`` (a rectangle of the image's
aspect ratio) for the cut-outs only.

Dynamics. The occluder makes ``m_k = floor(d k)`` updates by camera frame ``k``: below
d = 1 it holds each state for ``1/d`` frames (quasi-static), above it makes several
updates per frame. For the actor styles an update is one dataset frame of its own
motion (:mod:`vio_gym.wrappers.occluder_actor`: its gait at the robot's mean pace and a
lateral wander, both run d times as fast; it keeps its distance). For the cut-out an
update scrolls its content by ``speed`` pixels along +u (a mean displacement of
``speed * d`` pixels per frame; ``paper``: no scroll) and sways its outline, content and
all, sideways by up to 4 % of the image width (:func:`sway`).

Never aliasing. Every periodic part of the occluder's motion is band-limited against the
camera rate: no component whose period is :data:`MIN_PERIOD_FRAMES` (4) camera frames
or shorter is drawn. The sway is a sum of six sines of periods 20 ... 500 updates
(geometrically spaced, amplitudes proportional to the period, summing to the sway
amplitude); a component of ``f`` cycles per update runs at ``f max(d, 1)`` cycles per
camera frame and is dropped when that reaches 1/4, so as d grows the sway speeds up
(its speed grows as d times the components kept) without ever folding into a jitter.
A cut-out's content wraps with a period of at least four frames of scrolling. The actor's
gait and wander follow the same rule (:mod:`vio_gym.wrappers.occluder_actor`).
Where the outline touches the image border (60 % and 90 % for the person and machine
outlines) it still sways, by as much as keeps the covered fraction within
:data:`AREA_TOLERANCE` of ``p`` at every offset, so d changes the frames at every ``p``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

from vio_gym.errors import PerturbationError
from vio_gym.wrappers.base import PerturbationWrapper, check_choice, check_number

CUTOUT_STYLES = ("paper", "textured", "black", "noise")
ACTOR_STYLES = ("rendered", "hivis", "matched")
STYLES = ("auto", *ACTOR_STYLES, *CUTOUT_STYLES)
FOOTPRINTS = ("auto", "person", "machine", "box", "frame")
#: Footprints that only a cut-out can take.
CUTOUT_FOOTPRINTS = ("box", "frame")
#: Tolerance on the covered fraction of the image by the cut-out (0.5 % of the image area).
AREA_TOLERANCE = 0.005
#: Depth (m) of the cut-out when none is given.
CUTOUT_DEPTH = 2.0
_SWAY_FRACTION = 0.04
#: The shortest period (camera frames) of any periodic motion of the occluder.
MIN_PERIOD_FRAMES = 4
#: Sway components: cycles per update (periods 20 ... 500 updates, geometric).
SWAY_FREQUENCIES = tuple(1.0 / (20.0 * 25.0 ** (j / 5.0)) for j in range(6))

# Outlines in units of the occluder's height (x right, y down, origin inside the shape).
_PERSON = [
    ("ellipse", (0.0, -0.42), (0.065, 0.08)),  # head
    ("poly", [(-0.03, -0.36), (0.03, -0.36), (0.03, -0.31), (-0.03, -0.31)]),  # neck
    ("poly", [(-0.16, -0.32), (0.16, -0.32), (0.13, 0.04), (-0.13, 0.04)]),  # torso
    ("poly", [(-0.16, -0.32), (-0.11, -0.30), (-0.17, 0.06), (-0.22, 0.05)]),  # left arm
    ("poly", [(0.16, -0.32), (0.11, -0.30), (0.17, 0.06), (0.22, 0.05)]),  # right arm
    ("poly", [(-0.13, 0.02), (-0.01, 0.02), (-0.04, 0.5), (-0.12, 0.5)]),  # left leg
    ("poly", [(0.01, 0.02), (0.13, 0.02), (0.12, 0.5), (0.04, 0.5)]),  # right leg
]
_MACHINE = [
    ("poly", [(-0.8, -0.12), (0.75, -0.12), (0.8, 0.3), (-0.8, 0.3)]),  # body
    ("poly", [(-0.55, -0.5), (0.05, -0.5), (0.12, -0.12), (-0.55, -0.12)]),  # cab
    ("poly", [(0.55, -0.3), (0.7, -0.3), (0.72, -0.12), (0.5, -0.12)]),  # exhaust / mast
    ("ellipse", (-0.5, 0.32), (0.18, 0.18)),  # wheels
    ("ellipse", (0.5, 0.32), (0.18, 0.18)),
]
_BOX = [("poly", [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])]
_SHAPES = {"person": _PERSON, "machine": _MACHINE, "box": _BOX}


def sway_components(dynamics: float) -> list[tuple[float, float]]:
    """``(frequency, weight)`` of the sway's components kept at ``d``: frequency in cycles
    per update, weight the share of the sway amplitude (weights of all six sum to 1; those
    whose period would not be longer than :data:`MIN_PERIOD_FRAMES` camera frames are
    dropped: at d = 20 the periods of 138, 263 and 500 updates, 6.9 to 25 frames, remain;
    up to d = 100 the slowest does)."""
    total = sum(1.0 / f for f in SWAY_FREQUENCIES)
    rate = max(float(dynamics), 1.0)
    return [(f, (1.0 / f) / total) for f in SWAY_FREQUENCIES if f * rate * MIN_PERIOD_FRAMES < 1.0 - 1e-9]


def sway(updates: int, dynamics: float, amplitude: float) -> int:
    """Sideways offset (pixels) of a cut-out after ``updates`` updates at ``d``: the kept
    :func:`sway_components`, 0 at update 0, within ``+-amplitude``."""
    if amplitude <= 0:
        return 0
    x = sum(w * np.sin(2.0 * np.pi * f * updates) for f, w in sway_components(dynamics))
    return int(round(amplitude * x))


def _shape(footprint: str, width: int, height: int) -> list:
    if footprint == "frame":
        a = 0.5 * width / height
        return [("poly", [(-a, -0.5), (a, -0.5), (a, 0.5), (-a, 0.5)])]
    return _SHAPES[footprint]


@dataclass(frozen=True)
class Silhouette:
    """A rasterised outline: ``mask`` (bool) of its bounding box placed at ``(x0, y0)``."""

    mask: np.ndarray
    x0: int
    y0: int
    area: int  # pixels of the outline inside the image, centred
    clipped: bool


def _draw(shape: list, scale: float, width: int, height: int) -> np.ndarray:
    """Rasterise ``shape`` at ``scale`` px per unit, centred in a width x height canvas."""
    canvas = np.zeros((height, width), np.uint8)
    shift = 4
    f = float(1 << shift)
    cx, cy = width / 2.0, height / 2.0
    for kind, *geo in shape:
        if kind == "poly":
            pts = np.array([[(cx + x * scale) * f, (cy + y * scale) * f] for x, y in geo[0]])
            cv2.fillPoly(canvas, [np.rint(pts).astype(np.int32)], 1, cv2.LINE_8, shift)
        else:
            (ex, ey), (rx, ry) = geo
            centre = (int(round((cx + ex * scale) * f)), int(round((cy + ey * scale) * f)))
            axes = (max(int(round(rx * scale * f)), 1), max(int(round(ry * scale * f)), 1))
            cv2.ellipse(canvas, centre, axes, 0.0, 0.0, 360.0, 1, -1, cv2.LINE_8, shift)
    return canvas


@lru_cache(maxsize=32)
def silhouette(footprint: str, rate: float, width: int, height: int, margin: int = 0) -> Silhouette:
    """The outline covering ``rate`` of a width x height image, centred (cached).

    The outline is kept ``margin`` pixels beyond the image on every side, so a camera
    that sees it shifted (camera 1, by the disparity) sees the part beyond camera 0's
    border too; ``x0, y0`` are in image coordinates (negative when it extends beyond).
    """
    shape = _shape(footprint, width, height)
    target = rate * width * height
    W, H = width + 2 * margin, height + 2 * margin
    window = (slice(margin, margin + height), slice(margin, margin + width))

    def visible(scale: float) -> int:
        return int(_draw(shape, scale, W, H)[window].sum())

    lo, hi = 0.0, float(max(width, height))
    while visible(hi) < target and hi < 1e6:
        hi *= 2.0
    best, best_err = hi, np.inf
    for _ in range(48):
        mid = 0.5 * (lo + hi)
        area = visible(mid)
        if abs(area - target) < best_err:
            best, best_err = mid, abs(area - target)
        if area < target:
            lo = mid
        else:
            hi = mid
        if best_err < 1.0:
            break
    canvas = _exact_area(_draw(shape, best, W, H).astype(bool), window, int(round(target)))
    area = int(canvas[window].sum())
    if abs(area - target) > AREA_TOLERANCE * width * height:
        raise PerturbationError(
            f"cannot cover {rate:.4f} of a {width}x{height} image with footprint {footprint!r} "
            f"(got {area / (width * height):.4f})",
            field="Occlusion.rate",
        )
    ys, xs = np.nonzero(canvas)
    if ys.size == 0:  # less than half a pixel: nothing to draw
        return Silhouette(mask=np.zeros((0, 0), bool), x0=0, y0=0, area=0, clipped=False)
    y0, y1, x0, x1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
    # clipped: the outline reaches (or passes) an image border, so it cannot sway
    clipped = y0 <= margin or x0 <= margin or y1 >= margin + height or x1 >= margin + width
    mask = np.ascontiguousarray(canvas[y0:y1, x0:x1])
    mask.setflags(write=False)
    return Silhouette(mask=mask, x0=x0 - margin, y0=y0 - margin, area=area, clipped=clipped)


def _exact_area(canvas: np.ndarray, window: tuple[slice, slice], target: int) -> np.ndarray:
    """Grow (shrink) the outline by its nearest (farthest) boundary pixels, measured from
    the centre, until exactly ``target`` pixels are inside ``window``: the raster steps of
    a scaled outline (a whole row or column at a time for a box) become single pixels."""
    if int(canvas[window].sum()) == target:
        return canvas
    height, width = canvas.shape
    yy, xx = np.mgrid[0:height, 0:width]
    dist = (yy - height / 2.0) ** 2 + (xx - width / 2.0) ** 2
    inside = np.zeros_like(canvas)
    inside[window] = True
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(64):
        diff = target - int(canvas[window].sum())
        if diff == 0:
            break
        c8 = canvas.astype(np.uint8)
        if diff > 0:
            ring = (cv2.dilate(c8, kernel) > 0) & ~canvas & inside
            order = np.argsort(dist[ring], kind="stable")[:diff]
        else:
            ring = canvas & ~(cv2.erode(c8, kernel, borderType=cv2.BORDER_REPLICATE) > 0) & inside
            order = np.argsort(-dist[ring], kind="stable")[:-diff]
        ys, xs = np.nonzero(ring)
        if ys.size == 0:
            break
        canvas[ys[order], xs[order]] = diff > 0
    return canvas


class Occlusion(PerturbationWrapper):
    """Cover ``rate`` of both images with a centred, moving occluder (measurement).

    See the module docstring for the styles, footprints and dynamics, and
    :mod:`vio_gym.wrappers.occluder_actor` for where the rendered and matched actors
    stand and how they move.

    Args:
        env: environment whose observations hold ``cam0``/``cam1`` uint8 images.
        rate: covered fraction of the image, within [0, 1] (the paper: 0.0335 ... 0.9).
        dynamics: ``d = F_mask / F_dataset``, updates per frame, within [0, 100]
            (the paper: 0.05 ... 20); 0 is a static occluder.
        style: ``"auto"`` (default), ``"rendered"``, ``"hivis"``, ``"matched"``, or a
            cut-out: ``"paper"`` (the paper's centred mask), ``"textured"``, ``"black"``,
            ``"noise"``.
        depth: metres in front of camera 0 of a cut-out (default 2 m); the actor styles
            stand at the distance their rate implies, so they take no depth.
        footprint: ``"person"``, ``"machine"``, ``"auto"`` (a person below 25 % coverage,
            a machine from 25 %; ``"frame"`` for ``paper``) or, for a cut-out, ``"box"`` or
            ``"frame"`` (a centred rectangle of the image's aspect ratio).
        speed: pixels a cut-out's content scrolls per update, within [0, 200].
        schedule: when the occluder is there (:mod:`vio_gym.wrappers.schedule`; measurement):
            at frame time ``t`` it covers ``rate * factor(t)``, in steps of 2 % of ``rate``
            (each step an occluder of its own coverage, placed and drawn as a constant one,
            from the same random numbers); at factor 0 the frame passes untouched. Its
            motion keeps its own clock (frames since reset), so after a step the frames are
            the constant occluder's: ``{rate: 0.6, at: 8 s, for: 3 s}`` is a burst of 3 s.

    Example:
        >>> from vio_gym.wrappers.testing import tiny_env
        >>> env = Occlusion(tiny_env(), rate=0.3, dynamics=2.0, style="black")
        >>> obs, _ = env.reset(seed=0)
        >>> round(float((obs["cam0"] == 0).mean()), 2)
        0.3
    """

    def __init__(
        self,
        env: gym.Env,
        rate: float = 0.0,
        dynamics: float = 1.0,
        style: str = "auto",
        depth: float | None = None,
        footprint: str = "auto",
        speed: float = 4.0,
        schedule: Any = None,
    ) -> None:
        rate = check_number(rate, "rate", low=0.0, high=1.0)
        dynamics = check_number(dynamics, "dynamics", low=0.0, high=100.0)
        check_choice(style, "style", STYLES)
        depth = check_number(depth, "depth", low=0.0, high=1e4, low_open=True, optional=True)
        check_choice(footprint, "footprint", FOOTPRINTS)
        speed = check_number(speed, "speed", low=0.0, high=200.0)
        if depth is not None and style not in CUTOUT_STYLES:
            raise PerturbationError(
                f"style {style!r} stands where its rate puts it; depth applies to the cut-out "
                f"styles {list(CUTOUT_STYLES)} only", field="depth")
        if footprint in CUTOUT_FOOTPRINTS and style not in CUTOUT_STYLES:
            raise PerturbationError(f"footprint {footprint!r} is a cut-out; style {style!r} draws a "
                                    "person or a machine", field="footprint")
        super().__init__(
            env, rate=rate, dynamics=dynamics, style=style, depth=depth,
            footprint=footprint, speed=speed, schedule=schedule,
        )
        self.rate = rate
        self.dynamics = dynamics
        self.style = style
        self.depth = CUTOUT_DEPTH if depth is None else depth
        if footprint != "auto":
            self.footprint = footprint
        elif style == "paper":
            self.footprint = "frame"
        else:
            self.footprint = "person" if rate < 0.25 else "machine"
        self.speed = speed
        #: the style drawn (``auto`` resolved at reset)
        self.drawn = style if style != "auto" else None
        self.shape: Silhouette | None = None
        self.disparity = (0, 0)
        self._texture: np.ndarray | None = None
        self.actor = None
        self.motion = None
        #: the actor's distance ahead of camera 0 (m) and the fraction it covers there
        self.distance: float | None = None
        self.coverage_reference: float | None = None
        self.layers = None
        self._drawn_at: int | None = None

    # -- episode setup --------------------------------------------------------------
    def _start(self, obs, info) -> None:
        self._drawn_at = None
        if self.rate == 0.0:
            return
        if self.scheduled:  # what a partial coverage's occluder starts from: this one's draws
            self._rng_state = self.rng.bit_generator.state
            self._reset_obs, self._reset_info = obs, info
            self._partial: dict[float, Occlusion] = {}
            self._active: Occlusion | None = None
        seq = self.env.unwrapped.sequence
        geometry = callable(getattr(seq, "render_actor", None))
        self.drawn = self.style if self.style != "auto" else ("rendered" if geometry else "matched")
        if self.drawn in CUTOUT_STYLES:
            self._start_cutout(obs)
            return
        if self.drawn in ("rendered", "hivis") and not geometry:
            raise PerturbationError(
                f"style {self.drawn!r} renders the occluder into the scene, which needs a sequence "
                f"with geometry (the synthetic tunnel); {seq.id!r} has none: use style 'matched'",
                field="Occlusion.style")
        self._start_actor(seq)

    def _start_actor(self, seq) -> None:
        from vio_gym.data.synthetic.actors import material_atlas
        from vio_gym.wrappers.occluder_actor import (
            MIN_PACE,
            WALKING_PACE,
            WANDER_AMPLITUDE,
            ActorMotion,
            camera_in_follow_frame,
            gait_cycle,
            make_actor,
            solve_distance,
        )

        cal = self.true_calibration
        cam0 = cal.cameras[0]
        times = np.asarray(seq.frame_times, dtype=np.float64)
        dts = np.diff(times)
        frame_rate = 1.0 / float(np.median(dts)) if dts.size else 20.0
        gt = seq.ground_truth
        span = float(gt.t[-1] - gt.t[0]) if len(gt) > 1 else 0.0
        pace = gt.path_length() / span if span > 0 else 0.0
        pace = pace if pace >= MIN_PACE else WALKING_PACE
        rng = self.rng
        self.actor = make_actor(self.footprint, vest=self.drawn == "hivis")
        self.motion = ActorMotion(self.dynamics, frame_rate, pace, WANDER_AMPLITUDE[self.footprint],
                                  float(rng.uniform(0.0, 2.0 * np.pi)), gait_cycle(self.actor))
        material_seed = int(rng.integers(0, 2**31 - 1))
        self._t_max = float(times[-1])
        if self.drawn == "matched":
            self._layout = ("upright", self.actor.height, self.actor.back)
            self.materials = material_atlas(material_seed, 0.45, 0.1)
        else:
            self._layout = ("floor", camera_in_follow_frame(seq.pose, cam0.T_B_C, 0.0, self._t_max),
                            self.actor.back)
            self.materials = material_atlas(material_seed, *seq.rock_statistics())
        self.distance, self.coverage_reference = solve_distance(self.actor, self.rate, cam0, self._layout)
        self._layers_at: int | None = None
        self._sprites = None

    def _start_cutout(self, obs) -> None:
        height, width = obs["cam0"].shape
        self.disparity = self._stereo_shift(width, height)
        sway_max = int(_SWAY_FRACTION * width)
        margin = min(abs(self.disparity[0]) + abs(self.disparity[1]) + sway_max + 2, 4 * max(width, height))
        self.shape = silhouette(self.footprint, self.rate, width, height, margin)
        bh, bw = self.shape.mask.shape
        self.sway_amplitude = self._sway_room(width, height, sway_max)
        scroll = 0.0 if self.drawn == "paper" else self.speed
        # the content wraps no sooner than four frames of scrolling: it never aliases
        self._period = max(2 * width, bw + 1, int(np.ceil(MIN_PERIOD_FRAMES * scroll * max(self.dynamics, 1.0))))
        self._texture = self._make_texture(bh, bw)
        self._mask255 = np.where(self.shape.mask, np.uint8(255), np.uint8(0))

    def _sway_room(self, width: int, height: int, sway_max: int) -> int:
        """The largest sway (pixels, at most ``sway_max``) at which camera 0's covered
        area stays what it is centred (exact) for an outline inside the image, or within
        :data:`AREA_TOLERANCE` of ``p`` for one the image border clips."""
        shape = self.shape
        bh, bw = shape.mask.shape
        if shape.area == 0:
            return 0
        r0, r1 = max(-shape.y0, 0), min(height - shape.y0, bh)
        cols = np.concatenate([[0], np.cumsum(shape.mask[r0:r1].sum(axis=0))])
        target = self.rate * width * height
        tol = AREA_TOLERANCE * width * height if shape.clipped else 0.0
        centred = None
        for s in range(0, sway_max + 1):
            ok = True
            for sign in ((1,) if s == 0 else (1, -1)):
                x0 = shape.x0 + sign * s
                lo, hi = min(max(-x0, 0), bw), min(max(width - x0, 0), bw)
                area = int(cols[hi] - cols[lo])
                if centred is None:
                    centred = area
                if (abs(area - target) > tol) if shape.clipped else (area != centred or x0 < 1
                                                                     or x0 + bw > width - 1):
                    ok = False
            if not ok:
                return max(s - 1, 0)
        return sway_max

    def _stereo_shift(self, width: int, height: int) -> tuple[int, int]:
        try:
            cal = self.true_calibration
        except AttributeError:
            return (0, 0)
        if len(cal.cameras) < 2:
            return (0, 0)
        c0, c1 = cal.cameras[0], cal.cameras[1]
        centre = np.array([[width / 2.0, height / 2.0]])
        xy = c0.undistort_points(centre)[0]
        P_C0 = self.depth * np.array([xy[0], xy[1], 1.0, 1.0 / self.depth])
        P_C1 = np.linalg.solve(c1.T_B_C, c0.T_B_C @ P_C0)
        uv1, _ = c1.project(P_C1[None, :3])
        du, dv = uv1[0] - centre[0]
        return (int(round(du)), int(round(dv)))

    def _make_texture(self, bh: int, bw: int) -> np.ndarray:
        """Content of height bh and width period + bw (wrapped, so any window is a view)."""
        rng = self.rng
        period = self._period
        if self.drawn == "black":
            return np.zeros((bh, bw), np.uint8)
        if self.drawn == "noise":
            tex = rng.integers(0, 256, size=(bh, period), dtype=np.uint8)
        elif self.drawn == "paper":  # its own content, rigid: the bounding box's width
            return self._blocks(rng, bh, bw)
        else:
            tex = self._blocks(rng, bh, period)
        return np.ascontiguousarray(np.concatenate([tex, tex[:, :bw]], axis=1))

    @staticmethod
    def _blocks(rng: np.random.Generator, bh: int, bw: int) -> np.ndarray:
        """Blocks of several sizes: strong corners a FAST/ORB detector locks onto."""
        tex = np.zeros((bh, bw), np.float32)
        for block, weight in ((24, 0.5), (9, 0.35), (4, 0.15)):
            small = rng.integers(0, 256, size=(-(-bh // block), -(-bw // block)))
            tex += weight * np.kron(small, np.ones((block, block)))[:bh, :bw]
        return np.ascontiguousarray(np.clip(tex, 0, 255).astype(np.uint8))

    # -- motion ---------------------------------------------------------------------
    def updates(self, frame: int) -> int:
        """Occluder updates made by frame ``frame``: ``floor(d * frame)``."""
        return int(np.floor(self.dynamics * frame + 1e-9))

    def state(self, frame: int) -> tuple[int, int]:
        """Cut-out: ``(content_offset, outline_offset)`` in pixels along +u at frame ``frame``
        (the content scroll within the outline -- 0 for ``paper`` -- and the outline's
        :func:`sway`, which carries the content with it)."""
        m = self.updates(frame)
        offset = sway(m, self.dynamics, getattr(self, "sway_amplitude", 0))
        scroll = 0 if self.drawn == "paper" else int(round(self.speed * m))
        return scroll, offset

    def actor_pose(self, frame: int) -> tuple[np.ndarray, Any]:
        """Actor styles: ``(T, primitives)`` at frame ``frame`` -- the actor frame's pose and
        its :class:`~vio_gym.data.synthetic.actors.Primitives`, both in the world
        (``rendered``, ``hivis``) or in camera 0's frame (``matched``)."""
        from vio_gym.geometry import make_T
        from vio_gym.wrappers.occluder_actor import camera_from_actor, follow_frame

        if self.actor is None:
            raise PerturbationError("no actor: call reset() with a rate above 0 and an actor style",
                                    field="Occlusion.style")
        m = self.motion
        wander = make_T(np.eye(3), np.array([0.0, m.lateral(frame), 0.0]))
        if self.drawn == "matched":
            T = camera_from_actor(self._layout, self.distance) @ wander
        else:
            seq = self.env.unwrapped.sequence
            t = float(seq.frame_times[frame])
            T = follow_frame(seq.pose, self.true_calibration.cameras[0].T_B_C, t,
                             self.distance + self.actor.back, self._t_max) @ wander
        return T, self.actor.pose(m.tau(frame), m.gait_distance(frame)).transformed(T)

    # -- rendering ------------------------------------------------------------------
    #: ``rendered``/``hivis``: draw every frame with the exact caster instead of the key
    #: views (:class:`~vio_gym.wrappers.occluder_actor.ActorSprites`); for benches and tests.
    exact_actor = False
    #: Steps of a partial coverage, per level.
    COVERAGE_STEPS = 50

    def _observe(self, obs):
        if self.scheduled and self.rate != 0.0:
            f = self.factor_at(obs["t"])
            q = 1.0 if f == 1.0 else round(f * self.COVERAGE_STEPS) / self.COVERAGE_STEPS
            if q == 0.0:
                self._active = None
                return obs
            self._active = self if q == 1.0 else self._partial_at(q)
            return self._active.draw(self.frame_index, obs)
        return self.draw(self.frame_index, obs)

    def _partial_at(self, q: float) -> Occlusion:
        """The occluder covering ``q * rate``, started from this one's random numbers."""
        import copy

        from vio_gym.wrappers.schedule import CONSTANT

        clone = self._partial.get(q)
        if clone is None:
            clone = copy.copy(self)
            clone.schedule = CONSTANT
            clone.rate = self.rate * q
            rng = np.random.Generator(type(self.rng.bit_generator)())
            rng.bit_generator.state = self._rng_state
            clone._rng = rng
            clone._start(self._reset_obs, self._reset_info)
            self._partial[q] = clone
        return clone

    def _queried(self) -> Occlusion | None:
        """The occluder whose drawing the queries describe: this one, a partial one, or
        None (scheduled off)."""
        if not self.scheduled or self.rate == 0.0:
            return self
        return getattr(self, "_active", None)

    def draw(self, frame: int, obs: dict[str, Any]) -> dict[str, Any]:
        """``obs`` (the images of camera frame ``frame``) with the occluder of that frame
        drawn in both cameras; :meth:`occluder_mask` then tells where. Source arrays are
        never written; at rate 0 ``obs`` is returned as it is."""
        if self.rate == 0.0:
            return obs
        self._drawn_at = frame
        if self.drawn in ("rendered", "hivis") and not self.exact_actor:
            sprites = self._sprite_layers(frame)
            out = dict(obs)
            for cam, layer in zip(("cam0", "cam1"), sprites):
                img = obs[cam].copy()
                layer.paste(img)
                out[cam] = img
            self.layers = None
            self._sprites_drawn = sprites
            return out
        if self.drawn not in CUTOUT_STYLES:
            self.layers = self.layers_at(frame, obs)
            out = dict(obs)
            for cam, (hits, values) in zip(("cam0", "cam1"), self.layers):
                img = obs[cam].copy()
                img.ravel()[hits.index] = values
                out[cam] = img
            return out
        if self.shape.area == 0:
            return obs
        content, sway = self.state(frame)
        bh, bw = self.shape.mask.shape
        if self.drawn == "black":
            patch = None
        elif self.drawn == "paper":
            patch = self._texture
        elif self.drawn == "noise":
            m = self.updates(frame)
            # a fresh window of the noise bank at every update, reproducible per update
            start = int(np.random.default_rng([self.episode_seed, self._salt, m]).integers(0, self._period))
            patch = self._texture[:, start:start + bw]
        else:
            start = (-content) % self._period
            patch = self._texture[:, start:start + bw]
        out = dict(obs)
        for cam, (x0, y0) in zip(("cam0", "cam1"), self._corners(sway)):
            out[cam] = self._paste(obs[cam], patch, x0, y0)
        return out

    def layers_at(self, k: int, obs: dict[str, Any] | None = None) -> list:
        """Per camera ``(hits, values)`` of the actor at frame ``k`` (actor styles): its
        :class:`~vio_gym.data.synthetic.actors.ActorHits` and uint8 grey levels. The
        ``matched`` style needs ``obs``, the observation it covers."""
        if self.drawn != "matched" and not self.exact_actor:
            return [(layer.hits(), layer.pixel_values()) for layer in self._sprite_layers(k)]
        _, prims = self.actor_pose(k)
        if self.drawn != "matched":
            return self.env.unwrapped.sequence.render_actor(k, prims, self.materials,
                                                            (self.episode_seed, self._salt, k))
        from vio_gym.data.synthetic.actors import cast_actor
        from vio_gym.wrappers.occluder_actor import camera_view, matched_shading, matched_values

        cams = self.true_calibration.cameras[:2]
        T_B_C0 = cams[0].T_B_C
        hits, shades = [], []
        for cam in cams:
            view = camera_view(cam)
            h = cast_actor(prims.transformed(np.linalg.solve(cam.T_B_C, T_B_C0)), view)
            hits.append(h)
            shades.append(matched_shading(h, view, self.materials))
        if hits[0].index.size == 0:
            return [(h, np.zeros(h.index.size, np.uint8)) for h in hits]
        rngs = [np.random.default_rng([self.episode_seed, self._salt, k, c]) for c in range(len(cams))]
        values = matched_values(shades, obs["cam0"], hits[0].index, rngs)
        return list(zip(hits, values))

    @property
    def layers(self) -> list | None:
        """Per camera, ``(ActorHits, uint8 values)`` of the actor in the observation last
        returned (actor styles; made from the drawn key views when first read)."""
        if self._layers is None and getattr(self, "_sprites_drawn", None) is not None:
            self._layers = [(layer.hits(), layer.pixel_values()) for layer in self._sprites_drawn]
        return self._layers

    @layers.setter
    def layers(self, value: list | None) -> None:
        self._layers = value
        self._sprites_drawn = None

    def _sprite_layers(self, k: int, noise: bool = True) -> list:
        """:meth:`layers_at` of ``rendered``/``hivis`` drawn from the actor's key views
        (:class:`~vio_gym.wrappers.occluder_actor.ActorSprites`, made when first needed),
        as :class:`~vio_gym.wrappers.occluder_actor.SpriteLayer` s; ``noise=False``: without
        the sensor's noise."""
        from vio_gym.geometry import inv_T, make_T
        from vio_gym.wrappers.occluder_actor import (
            KEY_MARGIN,
            ActorSprites,
            camera_from_actor,
            follow_frame,
            sprite_state,
        )

        seq = self.env.unwrapped.sequence
        renderers = seq.actor_renderers()
        sprites = getattr(self, "_sprites", None)
        if sprites is None:
            sprites = ActorSprites(self.actor, self.materials, renderers, seq.actor_renderers(KEY_MARGIN),
                                   renderers[0].cam.T_B_C, camera_from_actor(self._layout, self.distance),
                                   self.motion.wander, store=getattr(seq, "actor_key_store", None))
            self._sprites = sprites
        m = self.motion
        phase, T_A_K = sprite_state(self.actor, m.gait_distance(k))
        lateral = m.lateral(k)
        key = sprites.nearest(phase, lateral)
        t = float(seq.frame_times[k])
        T_W_A = (follow_frame(seq.pose, self.true_calibration.cameras[0].T_B_C, t, self.distance + self.actor.back,
                              self._t_max) @ make_T(np.eye(3), np.array([0.0, lateral, 0.0])) @ T_A_K)
        T_W_B = seq.pose(np.array([t]))[0]
        out = []
        for c, r in enumerate(renderers):
            rng = np.random.default_rng([self.episode_seed, self._salt, k, c]) if seq.image_noise and noise else None
            out.append(sprites.draw(c, key, inv_T(T_W_B @ r.cam.T_B_C) @ T_W_A, T_W_B, rng))
        return out

    def occluder_mask(self, camera: int = 0) -> np.ndarray:
        """(H, W) bool: where the occluder was drawn in camera ``camera`` in the observation
        last returned (or last :meth:`draw` n)."""
        active = self._queried()
        if active is not self and active is not None:
            return active.occluder_mask(camera)
        cam = self.true_calibration.cameras[camera]
        if active is None:
            return np.zeros((cam.height, cam.width), bool)
        mask = np.zeros(cam.height * cam.width, bool)
        if self.rate == 0.0 or getattr(self, "_drawn_at", None) is None:
            return mask.reshape(cam.height, cam.width)
        drawn = getattr(self, "_sprites_drawn", None)
        if drawn is not None:
            mask = mask.reshape(cam.height, cam.width)
            layer = drawn[camera]
            if layer.mask.size:
                y0, y1, x0, x1 = layer.crop
                mask[y0:y1, x0:x1] = layer.mask
            return mask
        if self.drawn not in CUTOUT_STYLES:
            mask[self.layers[camera][0].index] = True
            return mask.reshape(cam.height, cam.width)
        mask = mask.reshape(cam.height, cam.width)
        if self.shape.area == 0:
            return mask
        x0, y0 = self._corners(self.state(self._drawn_at)[1])[camera]
        ys, xs = np.nonzero(self.shape.mask)
        ys, xs = ys + y0, xs + x0
        ok = (ys >= 0) & (ys < cam.height) & (xs >= 0) & (xs < cam.width)
        mask[ys[ok], xs[ok]] = True
        return mask

    def occluder_depth(self, camera: int = 0) -> np.ndarray:
        """(H, W) float32 z-depth (m, along the optical axis) of the occluder where drawn in
        camera ``camera`` in the observation last returned, inf elsewhere (actor styles)."""
        from vio_gym.wrappers.occluder_actor import camera_view

        active = self._queried()
        if active is not self and active is not None:
            return active.occluder_depth(camera)
        if active is None:
            cam = self.true_calibration.cameras[camera]
            return np.full((cam.height, cam.width), np.inf, np.float32)
        hits, _ = self.layers[camera]
        cam = self.true_calibration.cameras[camera]
        z = np.full(cam.height * cam.width, np.inf, np.float32)
        z[hits.index] = hits.t * camera_view(cam).rays.reshape(3, -1)[2, hits.index]
        return z.reshape(cam.height, cam.width)

    def _corners(self, sway: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """Top-left image pixel of the outline's box in camera 0 and camera 1."""
        du, dv = self.disparity
        x0, y0 = self.shape.x0 + sway, self.shape.y0
        return (x0, y0), (x0 + du, y0 + dv)

    def outlines(self) -> list:
        """The occluder's outline in both images of the observation last returned."""
        from vio_gym.env.render import Outline

        active = self._queried()
        if active is None:
            return []
        if active is not self:
            return active.outlines()
        if self.rate == 0.0:
            return []
        if self.drawn not in CUTOUT_STYLES:
            if not self.layers:
                return []
            out = []
            for i in range(len(self.layers)):
                mask = self.occluder_mask(i)
                ys, xs = np.nonzero(mask)
                if ys.size:
                    y0, x0 = int(ys.min()), int(xs.min())
                    out.append(Outline(i, mask[y0:ys.max() + 1, x0:xs.max() + 1], x0, y0))
            return out
        if self.shape is None or self.shape.area == 0:
            return []
        _, sway = self.state(self.frame_index)
        return [Outline(i, self.shape.mask, x, y) for i, (x, y) in enumerate(self._corners(sway))]

    def _paste(self, image: np.ndarray, patch: np.ndarray | None, x0: int, y0: int) -> np.ndarray:
        height, width = image.shape
        bh, bw = self.shape.mask.shape
        ix0, iy0 = max(x0, 0), max(y0, 0)
        ix1, iy1 = min(x0 + bw, width), min(y0 + bh, height)
        img = image.copy()
        if ix1 <= ix0 or iy1 <= iy0:
            return img
        py, px = slice(iy0 - y0, iy1 - y0), slice(ix0 - x0, ix1 - x0)
        region = img[iy0:iy1, ix0:ix1]
        m = self._mask255[py, px]
        if patch is None:
            np.bitwise_and(region, ~m, out=region)
        else:
            # region = region where not m, patch where m (branch-free bit blend)
            p = patch[py, px]
            blend = np.bitwise_xor(region, p)
            np.bitwise_and(blend, m, out=blend)
            np.bitwise_xor(region, blend, out=region)
        return img
