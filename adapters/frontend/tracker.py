"""KLT stereo feature tracker: corners on a grid, temporal KLT + RANSAC, stereo KLT + epipolar check."""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from vio_gym_adapters.frontend.illumination import flatten_illumination
from vio_gym_adapters.frontend.rectification import DerotatedCamera, relative_rotation_deg

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.errors import CalibrationError
from vio_gym.geometry import inv_T, skew


def ransac_pairs(n: int, iters: int) -> np.ndarray:
    """``iters`` pairs of distinct indices below ``n``: exactly what ``iters`` calls of
    ``np.random.default_rng(n).choice(n, 2, replace=False)`` return, drawn at once.

    NumPy's ``choice`` takes Floyd's algorithm for two of ``n <= 10000`` (one bounded
    draw on ``[0, n-2]``, one on ``[0, n-1]`` that becomes ``n-1`` on a repeat) and then
    shuffles the pair (one draw on ``[0, 1]``), each draw one 32-bit word mapped by
    Lemire's multiply-shift. The same words come from one ``integers`` call; in the rare
    case that Lemire's method would reject a word (or outside that range of ``n``) the
    draws are made one by one as before. A test holds the two equal.
    """
    rng = np.random.default_rng(n)
    if 3 <= n <= 10000:
        u = rng.integers(0, 2**32, size=(iters, 3), dtype=np.uint32).astype(np.uint64)
        span = np.array([n - 1, n, 2], np.uint64)
        m = u * span
        if not np.any((m & np.uint64(0xFFFFFFFF)) < (np.uint64(2**32) - span) % span):
            v = (m >> np.uint64(32)).astype(np.int64)
            a, b = v[:, 0], np.where(v[:, 1] == v[:, 0], n - 1, v[:, 1])
            swap = v[:, 2] == 0
            return np.stack([np.where(swap, b, a), np.where(swap, a, b)], axis=1)
        rng = np.random.default_rng(n)
    return np.array([rng.choice(n, 2, replace=False) for _ in range(iters)])


@dataclass(frozen=True)
class TrackerConfig:
    """Front-end settings (pixels unless stated).

    Args:
        max_features: target number of tracked features on the left image.
        detector: ``"fast"`` (FAST corners by response, as OpenVINS) or ``"shi-tomasi"``
            (``cv2.goodFeaturesToTrack``).
        fast_threshold: FAST intensity threshold.
        grid_cols, grid_rows: grid that spreads features; each cell holds at most
            ``ceil(max_features / cells)`` features.
        min_distance: minimum distance between corners (px).
        quality_level: Shi-Tomasi quality relative to the best corner of the image.
        opencv_threads: OpenCV threads while tracking (restored afterwards).
        klt_window: KLT window side (px).
        klt_levels: pyramid levels above the base image.
        klt_iterations, klt_epsilon: KLT stopping criteria.
        ransac_threshold: max distance to the epipolar line of the temporal fundamental
            matrix (px, on undistorted points scaled by the focal length).
        ransac_confidence: RANSAC confidence.
        min_parallax_for_ransac: below this median rotation-compensated flow (px) the
            fundamental matrix is degenerate and RANSAC is skipped.
        second_motion_ratio: the tracks consistent with a second epipolar geometry are
            kept when they are at least this share of all tracks (two rigid motions in
            view: the scene and something moving with the camera; 0 keeps only the
            dominant one).
        stereo_epipolar_threshold: max distance of a right match to the epipolar line of
            the believed stereo extrinsic (px).
        stereo_derotate_deg: when the believed rotation between the cameras exceeds this
            (degrees), cam1's image is re-rendered in cam0's orientation and intrinsics
            before the stereo KLT (:mod:`.rectification`), so a rolled or turned camera
            matches; below it the raw pair is matched (KLT copes with a few degrees).
            The default 0 derotates always: the match is then the same computation
            whatever the rig's rotation (a rolled rig gives the unrolled rig's matches),
            for one remap per frame; ``inf`` never derotates.
        border: corners closer than this to the border are not detected (px).
        illumination_sigma: when > 0, both images are divided by their local mean (a
            Gaussian of this many pixels, :mod:`.illumination`) before anything else: a
            light that moves with the camera (a headlamp) biases KLT along the flow; 0
            (the default) tracks the raw images.
    """

    max_features: int = 200
    detector: str = "fast"
    fast_threshold: int = 15
    grid_cols: int = 8
    grid_rows: int = 6
    min_distance: int = 15
    quality_level: float = 0.01
    klt_window: int = 21
    klt_levels: int = 3
    klt_iterations: int = 30
    klt_epsilon: float = 0.01
    ransac_threshold: float = 1.0
    ransac_confidence: float = 0.99
    min_parallax_for_ransac: float = 1.0
    second_motion_ratio: float = 0.2
    stereo_epipolar_threshold: float = 2.0
    stereo_derotate_deg: float = 0.0
    border: int = 8
    opencv_threads: int = 1
    illumination_sigma: float = 0.0


@dataclass(frozen=True, eq=False)
class FrameFeatures:
    """Features of one stereo frame; arrays are aligned by feature (see package docstring)."""

    t: float
    ids: np.ndarray
    xy0: np.ndarray
    xy1: np.ndarray
    stereo: np.ndarray
    uv0: np.ndarray
    uv1: np.ndarray
    age: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @classmethod
    def empty(cls, t: float) -> FrameFeatures:
        z2 = np.zeros((0, 2))
        return cls(t, np.zeros(0, np.int64), z2, z2, np.zeros(0, bool), z2, z2, np.zeros(0, np.int64))


@dataclass
class _Tracks:
    """Mutable per-tracker state of the live tracks (left pixels are the master copy)."""

    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    uv0: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    uv1: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    stereo: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    age: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    #: left pixel at the track's last stereo match (its right pixel is ``uv1``): on frames
    #: tracked without stereo the next match is seeded by the left flow since then
    uv0_matched: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))

    def keep(self, mask: np.ndarray) -> None:
        self.ids, self.uv0, self.uv1 = self.ids[mask], self.uv0[mask], self.uv1[mask]
        self.stereo, self.age, self.uv0_matched = self.stereo[mask], self.age[mask], self.uv0_matched[mask]


class StereoTracker:
    """Tracks corners over time on cam0 and matches them into cam1.

    Args:
        calibration: the *believed* calibration (cameras[0] left, cameras[1] right).
        config: :class:`TrackerConfig`.
    """

    def __init__(self, calibration: Calibration, config: TrackerConfig | None = None) -> None:
        if not calibration.stereo:
            raise CalibrationError("the stereo tracker needs two cameras", field="cameras")
        self.calibration = calibration
        self.config = config or TrackerConfig()
        self.cam0: CameraCalibration = calibration.cameras[0]
        self.cam1: CameraCalibration = calibration.cameras[1]
        T_C1_C0 = inv_T(calibration.T_C0_C1)
        # Essential matrix of the believed stereo extrinsic: x1^T E x0 = 0.
        self._R_10, self._t_10 = T_C1_C0[:3, :3].copy(), T_C1_C0[:3, 3].copy()
        self._E_10 = skew(self._t_10) @ self._R_10
        c = self.config
        self._klt = {
            "winSize": (c.klt_window, c.klt_window),
            "maxLevel": c.klt_levels,
            "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, c.klt_iterations, c.klt_epsilon),
        }
        if self.config.detector not in ("fast", "shi-tomasi"):
            raise CalibrationError(f"unknown detector {self.config.detector!r}", field="tracker.detector")
        self._fast = cv2.FastFeatureDetector_create(self.config.fast_threshold, True)
        self._derotated: DerotatedCamera | None = None
        if relative_rotation_deg(calibration) > self.config.stereo_derotate_deg:
            self._derotated = DerotatedCamera.from_calibration(calibration)
        self.reset()

    def reset(self) -> None:
        """Forget all tracks; ids restart from 0."""
        self._tracks = _Tracks()
        self._prev_pyr: np.ndarray | None = None
        self._next_id = 0
        self._pending: tuple[float, np.ndarray] | None = None  # (t, cam1) of a frame without stereo yet
        self._stereo_stale = False  # a frame since the last stereo match was tracked without one

    # -- the pipeline -------------------------------------------------------------------
    def track(
        self,
        t: float,
        cam0: np.ndarray,
        cam1: np.ndarray,
        R_C0prev_C0: np.ndarray | None = None,
        stereo: bool = True,
    ) -> FrameFeatures:
        """Process one stereo pair; returns the features visible in it.

        With ``stereo=False`` only the left camera is tracked (temporal KLT, RANSAC, new
        corners): the features come back without right matches (``stereo`` all False),
        and :meth:`match_stereo` can still match this frame into cam1 later (an estimator
        that needs the right camera only on its keyframes decides after its motion-only
        solve). The next stereo match seeds each track with its last disparity.
        """
        threads = cv2.getNumThreads()
        cv2.setNumThreads(self.config.opencv_threads)
        try:
            return self._track(t, cam0, cam1, R_C0prev_C0, stereo)
        finally:
            cv2.setNumThreads(threads)

    def match_stereo(self) -> FrameFeatures:
        """The stereo match of the frame last given to ``track(..., stereo=False)``; its
        features, now with right matches (ids, left pixels and ages as ``track`` gave)."""
        if self._pending is None:
            raise RuntimeError("match_stereo() needs a frame tracked with stereo=False, not matched yet")
        t, cam1 = self._pending
        self._pending = None
        threads = cv2.getNumThreads()
        cv2.setNumThreads(self.config.opencv_threads)
        try:
            self._match_stereo(self._prev_pyr, self._right_view(cam1))
            self._stereo_stale = False
            return self._features(t)
        finally:
            cv2.setNumThreads(threads)

    def _track(self, t: float, cam0: np.ndarray, cam1: np.ndarray, R_C0prev_C0: np.ndarray | None,
               stereo: bool = True) -> FrameFeatures:
        sigma = self.config.illumination_sigma
        if sigma > 0:
            cam0 = flatten_illumination(cam0, sigma)
        pyr0 = self._pyramid(cam0)
        if self._prev_pyr is not None and len(self._tracks.ids):
            self._track_temporal(pyr0, R_C0prev_C0)
        self._detect(cam0)
        self._prev_pyr = pyr0
        if not stereo:
            self._pending = (t, cam1)
            self._stereo_stale = True
            return self._features(t, with_right=False)
        self._pending = None
        self._match_stereo(pyr0, self._right_view(cam1))
        self._stereo_stale = False
        return self._features(t)

    def _right_view(self, cam1: np.ndarray) -> np.ndarray:
        """cam1's image as the stereo KLT reads it (flattened, derotated as configured)."""
        sigma = self.config.illumination_sigma
        if sigma > 0:
            cam1 = flatten_illumination(cam1, sigma)
        return self._pyramid(cam1 if self._derotated is None else self._derotated.warp(cam1))

    @staticmethod
    def _pyramid(img: np.ndarray) -> np.ndarray:
        # OpenCV's Python binding takes images, not prebuilt pyramids: KLT builds its own
        return np.ascontiguousarray(img, dtype=np.uint8)

    def _inside(self, uv: np.ndarray, cam: CameraCalibration) -> np.ndarray:
        return (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] <= cam.width - 1) & (uv[:, 1] <= cam.height - 1)

    def _predict_rotation(self, uv: np.ndarray, R_C0prev_C0: np.ndarray) -> np.ndarray:
        """Where a point at infinity seen at ``uv`` moves under the camera rotation."""
        xy = self.cam0.undistort_points(uv)
        rays = np.column_stack([xy, np.ones(len(xy))]) @ R_C0prev_C0  # R^T x, row-wise
        uv_pred, valid = self.cam0.project(rays)
        uv_pred = np.where(valid[:, None], uv_pred, uv)
        return uv_pred.astype(np.float32)

    def _track_temporal(self, pyr0: np.ndarray, R_C0prev_C0: np.ndarray | None) -> None:
        tr = self._tracks
        prev = tr.uv0.reshape(-1, 1, 2)
        if R_C0prev_C0 is not None:
            guess = self._predict_rotation(tr.uv0.astype(np.float64), np.asarray(R_C0prev_C0)).reshape(-1, 1, 2)
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        else:
            guess, flags = prev.copy(), 0
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(self._prev_pyr, pyr0, prev, guess.copy(), flags=flags, **self._klt)
        nxt = nxt.reshape(-1, 2)
        ok = (status.reshape(-1) == 1) & self._inside(nxt, self.cam0)
        old_uv = tr.uv0
        tr.uv0 = nxt
        tr.keep(ok)
        old_uv = old_uv[ok]
        tr.age = tr.age + 1
        if len(tr.ids) >= 8:
            inl = self._ransac(old_uv, tr.uv0, R_C0prev_C0)
            tr.keep(inl)

    def _ransac(self, uv_prev: np.ndarray, uv_cur: np.ndarray, R_C0prev_C0: np.ndarray | None) -> np.ndarray:
        """Inlier mask of the temporal epipolar geometry.

        With a rotation prior (gyro), S-MSCKF's two-point RANSAC on the translation
        direction: it stays well posed on planar scenes and under pure rotation. Without
        one, a RANSAC fundamental matrix on undistorted, focal-scaled points.
        """
        c = self.config
        f = 0.5 * (self.cam0.intrinsics[0] + self.cam0.intrinsics[1])
        xa = self.cam0.undistort_points(uv_prev)
        xb = self.cam0.undistort_points(uv_cur)
        keep = self._epipolar_inliers(xa, xb, R_C0prev_C0, f)
        # A second motion group as large as ``second_motion_ratio`` of the tracks is kept
        # too: RANSAC is here to drop mismatched tracks, not to decide which of two rigid
        # motions is the world. An object that moves with the camera (an occluder, a
        # vehicle alongside) can outnumber the scene's features; keeping only the larger
        # group would drop the static scene every time the object wins, and the estimator,
        # which has the IMU to tell the two apart, would never see it.
        rest = np.flatnonzero(~keep)
        if c.second_motion_ratio > 0 and len(rest) >= max(8, c.second_motion_ratio * len(xa)):
            second = self._epipolar_inliers(xa[rest], xb[rest], R_C0prev_C0, f)
            if second.sum() >= c.second_motion_ratio * len(xa):
                keep[rest[second]] = True
        return keep

    def _epipolar_inliers(self, xa: np.ndarray, xb: np.ndarray, R_C0prev_C0: np.ndarray | None,
                          f: float) -> np.ndarray:
        """Inliers of the dominant epipolar geometry of normalised points ``xa -> xb``."""
        c = self.config
        if R_C0prev_C0 is not None:
            return self._ransac_two_point(xa, xb, np.asarray(R_C0prev_C0), f)
        if np.median(np.linalg.norm(xb - xa, axis=1)) * f < c.min_parallax_for_ransac:
            return np.ones(len(xa), bool)
        _, mask = cv2.findFundamentalMat(xa * f, xb * f, cv2.FM_RANSAC, c.ransac_threshold, c.ransac_confidence)
        if mask is None:
            return np.ones(len(xa), bool)
        return mask.reshape(-1).astype(bool)

    def _ransac_two_point(self, xa: np.ndarray, xb: np.ndarray, R: np.ndarray, f: float) -> np.ndarray:
        """Two-point RANSAC for the translation t of x_prev ~ R x_cur d + t (R known)."""
        c = self.config
        n = len(xa)
        b_prev = np.column_stack([xa, np.ones(n)])
        b_cur = np.column_stack([xb, np.ones(n)]) @ R.T  # R x_cur, in the previous frame
        m = np.cross(b_prev, b_cur)  # coplanarity: t . m = 0 for every static point
        # no parallax after removing the rotation: translation unobservable, nothing to reject
        parallax = np.linalg.norm(b_prev[:, :2] / b_prev[:, 2:] - b_cur[:, :2] / b_cur[:, 2:3], axis=1)
        if np.median(parallax) * f < c.min_parallax_for_ransac:
            return np.ones(n, bool)
        pairs = ransac_pairs(n, 64)  # deterministic per call
        t = np.cross(m[pairs[:, 0]], m[pairs[:, 1]])
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-18)
        # distance (px) of x_prev to the epipolar line t x (R x_cur), per hypothesis
        lines = np.cross(t[:, None, :], b_cur[None, :, :])
        dist = np.abs(np.einsum("hk,nk->hn", t, m)) / np.maximum(np.linalg.norm(lines[..., :2], axis=2), 1e-12)
        inliers = dist * f < c.ransac_threshold
        best = int(np.argmax(inliers.sum(axis=1)))
        return inliers[best]

    def _detect(self, img0: np.ndarray) -> None:
        """Top up the grid with new corners away from existing tracks."""
        c, tr, cam = self.config, self._tracks, self.cam0
        need = c.max_features - len(tr.ids)
        if need <= max(5, c.max_features // 20):
            return
        cells = c.grid_cols * c.grid_rows
        cap = int(np.ceil(c.max_features / cells))
        cw, ch = cam.width / c.grid_cols, cam.height / c.grid_rows
        occupancy = np.zeros((c.grid_rows, c.grid_cols), np.int64)
        mask = np.zeros((cam.height, cam.width), np.uint8)
        b = c.border
        mask[b : cam.height - b, b : cam.width - b] = 255
        if len(tr.ids):
            # cells as the float32 pixels give them (the loop below draws the same way)
            rows = np.minimum((tr.uv0[:, 1] / ch).astype(np.int64), c.grid_rows - 1)
            cols = np.minimum((tr.uv0[:, 0] / cw).astype(np.int64), c.grid_cols - 1)
            np.add.at(occupancy, (rows, cols), 1)
            centres = np.rint(tr.uv0).astype(np.int64).tolist()  # round half to even, as round()
            for u, v in centres:
                cv2.circle(mask, (u, v), c.min_distance, 0, -1)
        pts = self._corners(img0, mask)  # strongest first
        if len(pts) == 0:
            return
        r = np.minimum((pts[:, 1] / ch).astype(int), c.grid_rows - 1)
        q = np.minimum((pts[:, 0] / cw).astype(int), c.grid_cols - 1)
        cell = r * c.grid_cols + q
        # per cell keep the strongest few (twice the free room: some fall to min_distance)
        order = np.lexsort((np.arange(len(pts)), cell))
        first = np.searchsorted(cell[order], cell[order], side="left")
        rank = np.empty(len(pts), np.int64)
        rank[order] = np.arange(len(pts)) - first
        room = cap - occupancy.reshape(-1)[cell]
        pts = pts[rank < 2 * room]
        new: list[int] = []
        rows = np.minimum((pts[:, 1] / ch).astype(np.int64), c.grid_rows - 1).tolist()
        cols = np.minimum((pts[:, 0] / cw).astype(np.int64), c.grid_cols - 1).tolist()
        pix = pts.astype(np.int64).tolist()
        centres = np.rint(pts).astype(np.int64).tolist()
        occ = occupancy.tolist()
        for i, (rr, qq) in enumerate(zip(rows, cols)):
            if occ[rr][qq] >= cap or mask[pix[i][1], pix[i][0]] == 0:
                continue
            occ[rr][qq] += 1
            new.append(i)
            cv2.circle(mask, tuple(centres[i]), c.min_distance, 0, -1)
            if len(new) >= need:
                break
        if not new:
            return
        n = len(new)
        tr.ids = np.concatenate([tr.ids, np.arange(self._next_id, self._next_id + n, dtype=np.int64)])
        self._next_id += n
        tr.uv0 = np.concatenate([tr.uv0, pts[new].astype(np.float32)])
        tr.uv1 = np.concatenate([tr.uv1, np.full((n, 2), np.nan, np.float32)])
        tr.stereo = np.concatenate([tr.stereo, np.zeros(n, bool)])
        tr.age = np.concatenate([tr.age, np.ones(n, np.int64)])
        tr.uv0_matched = np.concatenate([tr.uv0_matched, np.full((n, 2), np.nan, np.float32)])

    def _corners(self, img: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Candidate corners (K,2), strongest first: FAST (as OpenVINS) or Shi-Tomasi."""
        c = self.config
        if c.detector == "fast":
            kps = self._fast.detect(img, mask)
            if not kps:
                return np.zeros((0, 2), np.float32)
            resp = np.array([k.response for k in kps])
            pts = np.array([k.pt for k in kps], np.float32)
            return pts[np.argsort(-resp, kind="stable")]
        corners = cv2.goodFeaturesToTrack(
            img, maxCorners=4 * c.max_features, qualityLevel=c.quality_level,
            minDistance=c.min_distance, mask=mask, blockSize=5,
        )
        return np.zeros((0, 2), np.float32) if corners is None else corners.reshape(-1, 2)

    def _match_stereo(self, pyr0: np.ndarray, pyr1: np.ndarray) -> None:
        """KLT left -> right, kept only on the believed epipolar line.

        ``pyr1`` is cam1's image, or its derotated view (:mod:`.rectification`) on a rig
        whose cameras are turned against each other; matches found there are mapped back
        to cam1 pixels before the epipolar test.
        """
        tr = self._tracks
        n = len(tr.ids)
        if n == 0:
            return
        had = tr.stereo & np.isfinite(tr.uv1).all(axis=1)
        xy0 = self.cam0.undistort_points(tr.uv0)
        derot = self._derotated
        # seed: last right position where there was one (it holds the disparity), else the
        # left ray mapped at infinity into the right view through the believed calibration
        # (S-MSCKF); in the derotated view that is the left pixel itself
        # (after frames tracked without stereo, the last right position moved on by the
        # left flow since that match)
        flow = (tr.uv0[had] - tr.uv0_matched[had]) if self._stereo_stale else 0.0
        if derot is None:
            uv_inf, valid = self.cam1.project(np.column_stack([xy0, np.ones(n)]) @ self._R_10.T)
            guess = np.where(valid[:, None], uv_inf, tr.uv0).astype(np.float32)
            if had.any():
                guess[had] = tr.uv1[had] + flow
        else:
            guess = tr.uv0.copy()
            if had.any():
                uv_prev, valid = derot.to_virtual(tr.uv1[had])
                guess[had] = np.where(valid[:, None], uv_prev + flow, tr.uv0[had]).astype(np.float32)
        matched, status, _ = cv2.calcOpticalFlowPyrLK(
            pyr0, pyr1, tr.uv0.reshape(-1, 1, 2), guess.reshape(-1, 1, 2).copy(),
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._klt,
        )
        matched = matched.reshape(-1, 2)
        ok = status.reshape(-1) == 1
        if derot is None:
            right = matched
            ok &= self._inside(right, self.cam1)
        else:
            ok &= self._inside(matched, derot.virtual)
            right, inside = derot.to_real(matched)
            ok &= inside
        xy1 = self.cam1.undistort_points(right)
        x0 = np.column_stack([xy0, np.ones(n)])
        x1 = np.column_stack([xy1, np.ones(n)])
        lines = x0 @ self._E_10.T  # epipolar lines in cam1 (normalised)
        dist = np.abs(np.sum(lines * x1, axis=1)) / np.maximum(np.linalg.norm(lines[:, :2], axis=1), 1e-12)
        ok &= dist * self.cam1.intrinsics[0] < self.config.stereo_epipolar_threshold
        # the match must triangulate in front of the rig: x1 x (R x0 d + t) = 0 solved for d
        a = np.cross(x1, x0 @ self._R_10.T)
        b = np.cross(x1, np.broadcast_to(self._t_10, x1.shape))
        depth = -np.sum(a * b, axis=1) / np.maximum(np.sum(a * a, axis=1), 1e-18)
        ok &= depth > 0.05
        tr.uv1 = np.where(ok[:, None], right, np.nan).astype(np.float32)
        tr.stereo = ok
        tr.uv0_matched = tr.uv0.copy()

    def _features(self, t: float, with_right: bool = True) -> FrameFeatures:
        tr = self._tracks
        if len(tr.ids) == 0:
            return FrameFeatures.empty(t)
        uv0 = tr.uv0.astype(np.float64)
        xy0 = self.cam0.undistort_points(uv0)
        xy1 = np.full_like(xy0, np.nan)
        if not with_right:
            return FrameFeatures(
                t=float(t), ids=tr.ids.copy(), xy0=xy0, xy1=xy1, stereo=np.zeros(len(tr.ids), bool),
                uv0=uv0, uv1=np.full_like(uv0, np.nan), age=tr.age.copy(),
            )
        uv1 = tr.uv1.astype(np.float64)
        if tr.stereo.any():
            xy1[tr.stereo] = self.cam1.undistort_points(uv1[tr.stereo])
        return FrameFeatures(
            t=float(t), ids=tr.ids.copy(), xy0=xy0, xy1=xy1, stereo=tr.stereo.copy(),
            uv0=uv0, uv1=uv1, age=tr.age.copy(),
        )
