"""Dynamic occlusion: a person- or machine-shaped occluder in front of both cameras.

The occluder is centred in the image and covers the fraction ``rate`` of it (exact to a
few pixels, always within 0.5 % of the image area, measured in camera 0; a shape larger
than the image is clipped by the image border, as a person next to the lens would be).
It stands at ``depth`` metres in front of camera 0, so camera 1 sees it shifted by the
stereo disparity of that depth (computed from the true calibration): stereo matching on
it triangulates a real object, not an artefact.

Dynamics follow the paper, ``d = F_mask / F_dataset``: the occluder updates ``d`` times
per camera frame. At frame ``k`` (0 at reset) it has made ``m_k = floor(d k)`` updates;
with ``d < 1`` it changes only every ``1/d`` frames (quasi-static), with ``d > 1`` it
makes several updates per frame and so moves further between frames. Each update
scrolls its content by ``speed`` pixels along +u (the mean displacement of its features
is ``speed * d`` pixels per frame) and sways its outline along u by up to 4 % of the
image width (less when the outline would touch the border, none when it is clipped).

Styles: ``textured`` (default) carries blocky, corner-rich content that moves unlike the
scene (it poisons a tracker, as people do); ``black`` starves (no features); ``noise``
shows fresh random grey levels at every update (flicker without coherent motion).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import gymnasium as gym
import numpy as np

from vio_gym.errors import PerturbationError
from vio_gym.wrappers.base import PerturbationWrapper, check_choice, check_number

STYLES = ("textured", "black", "noise")
FOOTPRINTS = ("auto", "person", "machine", "box")
#: Tolerance on the covered fraction of the image (the issue's 0.5 % of the image area).
AREA_TOLERANCE = 0.005
_SWAY_FRACTION = 0.04
_SWAY_PERIOD = 80  # mask updates per sway cycle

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
    shape = _SHAPES[footprint]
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

    See the module docstring for the footprint, stereo disparity and dynamics model.

    Args:
        env: environment whose observations hold ``cam0``/``cam1`` uint8 images.
        rate: covered fraction of the image, within [0, 1] (the paper: 0.0335 ... 0.9).
        dynamics: ``d = F_mask / F_dataset``, updates per frame, within [0, 100]
            (the paper: 0.05 ... 20); 0 is a static occluder.
        style: ``"textured"`` (default), ``"black"`` or ``"noise"``.
        depth: metres in front of camera 0 (sets the stereo disparity), > 0.
        footprint: ``"person"``, ``"machine"``, ``"box"`` or ``"auto"`` (a person below
            25 % coverage, a machine from 25 %).
        speed: pixels the content scrolls per update, within [0, 200].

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
        style: str = "textured",
        depth: float = 2.0,
        footprint: str = "auto",
        speed: float = 4.0,
    ) -> None:
        rate = check_number(rate, "rate", low=0.0, high=1.0)
        dynamics = check_number(dynamics, "dynamics", low=0.0, high=100.0)
        check_choice(style, "style", STYLES)
        depth = check_number(depth, "depth", low=0.0, high=1e4, low_open=True)
        check_choice(footprint, "footprint", FOOTPRINTS)
        speed = check_number(speed, "speed", low=0.0, high=200.0)
        super().__init__(
            env, rate=rate, dynamics=dynamics, style=style, depth=depth,
            footprint=footprint, speed=speed,
        )
        self.rate = rate
        self.dynamics = dynamics
        self.style = style
        self.depth = depth
        self.footprint = footprint if footprint != "auto" else ("person" if rate < 0.25 else "machine")
        self.speed = speed
        self.shape: Silhouette | None = None
        self.disparity = (0, 0)
        self._texture: np.ndarray | None = None

    # -- episode setup --------------------------------------------------------------
    def _start(self, obs, info) -> None:
        if self.rate == 0.0:
            return
        height, width = obs["cam0"].shape
        self.disparity = self._stereo_shift(width, height)
        sway_max = int(_SWAY_FRACTION * width)
        margin = min(abs(self.disparity[0]) + abs(self.disparity[1]) + sway_max + 2, 4 * max(width, height))
        self.shape = silhouette(self.footprint, self.rate, width, height, margin)
        bh, bw = self.shape.mask.shape
        x0, x1 = self.shape.x0, self.shape.x0 + bw
        room = 0 if self.shape.clipped else min(x0, width - x1)
        self.sway_amplitude = int(min(sway_max, max(room - 1, 0)))
        self._period = max(2 * width, bw + 1)
        self._texture = self._make_texture(bh, bw)
        self._mask255 = np.where(self.shape.mask, np.uint8(255), np.uint8(0))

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
        if self.style == "black":
            return np.zeros((bh, bw), np.uint8)
        if self.style == "noise":
            tex = rng.integers(0, 256, size=(bh, period), dtype=np.uint8)
        else:
            # blocks of several sizes: strong corners a FAST/ORB detector locks onto
            tex = np.zeros((bh, period), np.float32)
            for block, weight in ((24, 0.5), (9, 0.35), (4, 0.15)):
                small = rng.integers(0, 256, size=(-(-bh // block), -(-period // block)))
                tex += weight * np.kron(small, np.ones((block, block)))[:bh, :period]
            tex = np.clip(tex, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(np.concatenate([tex, tex[:, :bw]], axis=1))

    # -- motion ---------------------------------------------------------------------
    def updates(self, frame: int) -> int:
        """Mask updates made by frame ``frame``: ``floor(d * frame)``."""
        return int(np.floor(self.dynamics * frame + 1e-9))

    def state(self, frame: int) -> tuple[int, int]:
        """``(content_offset, outline_offset)`` in pixels along +u at frame ``frame``."""
        m = self.updates(frame)
        sway = int(round(getattr(self, "sway_amplitude", 0) * np.sin(2.0 * np.pi * m / _SWAY_PERIOD)))
        return int(round(self.speed * m)), sway

    # -- rendering ------------------------------------------------------------------
    def _observe(self, obs):
        if self.rate == 0.0 or self.shape.area == 0:
            return obs
        k = self.frame_index
        content, sway = self.state(k)
        bh, bw = self.shape.mask.shape
        if self.style == "black":
            patch = None
        elif self.style == "noise":
            m = self.updates(k)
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

    def _corners(self, sway: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """Top-left image pixel of the outline's box in camera 0 and camera 1."""
        du, dv = self.disparity
        x0, y0 = self.shape.x0 + sway, self.shape.y0
        return (x0, y0), (x0 + du, y0 + dv)

    def outlines(self) -> list:
        """The occluder's outline in both images of the observation last returned."""
        from vio_gym.env.render import Outline

        if self.rate == 0.0 or self.shape is None or self.shape.area == 0:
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
