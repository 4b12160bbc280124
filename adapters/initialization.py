"""Visual-inertial initialisation shared by the reference estimators.

From the first second or so of data the initialiser finds the gravity direction, the gyro
bias and the velocity of the body, in a world frame W whose z axis is up (gravity
``GRAVITY_W`` along -z), whose origin is the body position at the first frame of the
window and whose yaw is that of the first body frame (yaw is unobservable).

Two ways, tried in this order:

- **static** (every frame): the rig stands still over the last ``window`` seconds. The
  image decides where it can (median feature motion below ``static_max_flow`` px), and
  then the IMU may vibrate up to ``vibration_*`` (rotors or motors turning, as on the
  EuRoC MAV at rest); with nothing to look at, the IMU alone must be still to the
  ``static_*`` spreads (:func:`static_imu_estimate`). Gravity is the mean specific force,
  the gyro bias the mean rate, the velocity zero. (OpenVINS ``StaticInitializer``, whose
  disparity test is the decisive one too.)
- **moving** (stereo): linear visual-inertial alignment with the gyro rotations
  (Kaiser, Martinelli et al. 2017, the closed form behind OpenVINS's dynamic
  initialiser): camera centres are linear in the velocity and gravity of the first body
  frame given the integrals of :mod:`vio_gym.imu`; every feature seen in three or more
  frames (and at least once by both cameras, whose known baseline sets the metric scale)
  adds the ray constraint ``[b]x (L - c_k) = 0``; landmarks are eliminated per track
  (Schur complement) and the 6x6 system in ``theta = (v0, g0)`` is solved.

The moving alignment is **robust**: a feature on something that moves with the camera
(an occluder, a person walking alongside) is a track no single ``theta`` explains
together with the static scene, even when such features are the majority. Hypotheses are
solved from random samples of a few tracks (RANSAC); those whose free gravity norm is far
from ``GRAVITY_MAGNITUDE`` are dropped at once, the others scored by the reprojection
error of every track (MSAC), one candidate consensus per threshold of
``ransac_thresholds``. Each candidate is refined by Gauss-Newton on the normalised
reprojection error over ``(v0, g0, b_g)`` (an uncompensated gyro bias rotates every
bearing; the rotations are re-integrated with the estimate), and the candidate with the
most tracks consistent at ``inlier_threshold`` wins; then ``|g|`` is fixed to
``GRAVITY_MAGNITUDE`` and the velocity re-solved. A window whose gravity norm is still off
by more than ``max_gravity_error``, or whose consistent tracks are too few, is refused.
The accelerometer bias starts at zero (the estimator refines it).

**Cost while failing**: a moving attempt that fails is followed by an exponential
back-off in data time (``retry_interval`` doubling up to ``max_retry_interval``), so a run
that never initialises (an accelerometer bias of 10 m/s^2 makes every window's gravity
wrong) spends a bounded, small share of its time aligning. The static test is cheap and
runs on every frame. ``attempts`` and ``frames`` count the moving alignments and frames.

All calibration values (``T_B_C``, ``T_C0_C1``, ``time_offset``) come from the
Calibration given, so belief perturbations reach the initialisation too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.geometry import GRAVITY_MAGNITUDE, GRAVITY_W, make_T, nearest_rotation, skew, so3_exp
from vio_gym.imu import ImuState, integrate_states


@dataclass(frozen=True)
class InitializerConfig:
    """Initialiser settings.

    Args:
        window: seconds of data used [s].
        static_accel_std: max spread (norm of per-axis std) of the specific force for a
            standstill [m/s^2].
        static_gyro_std: max spread of the angular rate for a standstill [rad/s].
        static_max_flow: max median feature motion over the window for a standstill [px].
        vibration_accel_std, vibration_gyro_std: max spreads of the IMU at a standstill
            the image confirms (a vibrating rig at rest) [m/s^2], [rad/s].
        static_gravity_error: max relative error of the mean specific force's norm
            against ``GRAVITY_MAGNITUDE`` at a standstill.
        min_frames: frames needed in the window for a moving initialisation.
        min_points: consistent features (seen in >= 3 frames, once in stereo) needed.
        min_inlier_ratio: smallest share of the usable tracks that must be consistent.
        max_gravity_error: max relative error of the unconstrained gravity norm.
        refine_iterations: Gauss-Newton steps on the reprojection error of the final
            consensus.
        candidate_iterations: Gauss-Newton steps on each candidate consensus before they
            are compared.
        ransac_iterations: hypotheses drawn per moving attempt.
        ransac_sample: tracks per hypothesis.
        hypothesis_gravity_error: hypotheses whose gravity norm is off by more than this
            share are not scored.
        ransac_thresholds: RMS reprojection errors of a track below which it is
            consistent with a hypothesis of the first stage, at zero gyro bias; one
            candidate per threshold [px].
        inlier_threshold: the same for the final consensus, after the gyro bias is
            estimated [px].
        retry_interval: data time before the next moving attempt after a first failure
            [s]; doubled after each further failure.
        max_retry_interval: cap of the back-off [s].
        moving: allow the moving initialisation (else wait for a standstill).
    """

    window: float = 1.0
    static_accel_std: float = 0.15
    static_gyro_std: float = 0.02
    static_max_flow: float = 0.5
    vibration_accel_std: float = 2.0
    vibration_gyro_std: float = 0.3
    static_gravity_error: float = 0.05
    min_frames: int = 10
    min_points: int = 15
    min_inlier_ratio: float = 0.1
    max_gravity_error: float = 0.05
    refine_iterations: int = 3
    candidate_iterations: int = 2
    ransac_iterations: int = 48
    ransac_sample: int = 4
    hypothesis_gravity_error: float = 0.3
    ransac_thresholds: tuple[float, ...] = (2.0, 5.0, 10.0)
    inlier_threshold: float = 2.0
    retry_interval: float = 0.05
    max_retry_interval: float = 1.0
    moving: bool = True


@dataclass(frozen=True, eq=False)
class InitialState:
    """The body state at frame time ``t`` (camera clock) in the initialiser's world frame."""

    t: float
    R_W_B: np.ndarray
    p_W_B: np.ndarray
    v_W_B: np.ndarray
    bias_gyro: np.ndarray
    bias_accel: np.ndarray
    static: bool

    @property
    def T_W_B(self) -> np.ndarray:
        return make_T(self.R_W_B, self.p_W_B)


@dataclass(frozen=True, eq=False)
class StaticImuEstimate:
    """What a still IMU window tells: gravity in B, the biases it can see.

    Attributes:
        gravity_B: mean specific force (3,) [m/s^2]; at rest it is ``-R_W_B^T g_W`` plus
            the accelerometer bias.
        bias_gyro: mean angular rate (3,) [rad/s] (the truth is still).
        bias_accel_along_gravity: the accelerometer bias component along the measured
            gravity direction (3,) [m/s^2], from ``|f| - GRAVITY_MAGNITUDE``; the
            horizontal components are indistinguishable from a tilt.
        samples: rows used.
    """

    gravity_B: np.ndarray
    bias_gyro: np.ndarray
    bias_accel_along_gravity: np.ndarray
    samples: int

    def R_W_B(self) -> np.ndarray:
        """The level attitude of least angle (zero yaw convention of
        :func:`gravity_aligned_rotation`)."""
        return gravity_aligned_rotation(-self.gravity_B)


def static_imu_estimate(rows: np.ndarray, accel_std: float, gyro_std: float,
                        min_samples: int = 10) -> StaticImuEstimate | None:
    """Gravity and biases from IMU rows ``[t, w, a]`` if they are still, else None.

    Still: the norm of the per-axis standard deviation is below ``accel_std`` [m/s^2]
    and ``gyro_std`` [rad/s].
    """
    rows = np.asarray(rows, dtype=np.float64)
    if rows.shape[0] < min_samples:
        return None
    gyro, acc = rows[:, 1:4], rows[:, 4:7]
    if np.linalg.norm(acc.std(axis=0)) > accel_std or np.linalg.norm(gyro.std(axis=0)) > gyro_std:
        return None
    f = acc.mean(axis=0)
    n = float(np.linalg.norm(f))
    if n < 1e-6:
        return None
    return StaticImuEstimate(f, gyro.mean(axis=0), (n - GRAVITY_MAGNITUDE) * f / n, int(rows.shape[0]))


def gravity_aligned_rotation(g_B: np.ndarray) -> np.ndarray:
    """The rotation R_W_B of least angle that maps the gravity seen in B onto GRAVITY_W."""
    a = np.asarray(g_B, float) / np.linalg.norm(g_B)
    b = GRAVITY_W / GRAVITY_MAGNITUDE
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return so3_exp(axis / s * np.arctan2(s, c))


class Initializer:
    """Collects IMU rows and tracked frames until it can initialise (see module docstring).

    Attributes:
        attempts: moving alignments attempted so far (the expensive step).
        frames: frames added so far.
        last_inliers: consistent / usable tracks of the last moving attempt.
    """

    def __init__(self, calibration: Calibration, config: InitializerConfig | None = None) -> None:
        self.calibration = calibration
        self.config = config or InitializerConfig()
        self._offset = float(calibration.time_offset)
        self._cams = [(np.array(cam.T_B_C[:3, :3]), np.array(cam.T_B_C[:3, 3]))
                      for cam in calibration.cameras[:2]]
        self._focal = float(np.mean([cam.intrinsics[:2] for cam in calibration.cameras[:2]]))
        self._imu: list[np.ndarray] = []
        self._frames: deque = deque()
        self.attempts = 0
        self.frames = 0
        self.last_inliers: tuple[int, int] = (0, 0)
        self._next_attempt = -np.inf
        self._interval = 0.0

    def reset(self) -> None:
        """Forget the data (after a loss); the back-off starts over too."""
        self._imu.clear()
        self._frames.clear()
        self._next_attempt = -np.inf
        self._interval = 0.0

    def add_imu(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        if rows.size:
            self._imu.append(rows.copy())

    def _imu_rows(self) -> np.ndarray:
        if not self._imu:
            return np.zeros((0, 7))
        rows = np.vstack(self._imu)
        self._imu = [rows]
        return rows

    def add_frame(self, t: float, features) -> InitialState | None:
        """Add a tracked frame at camera time ``t``; returns a state once initialised."""
        c = self.config
        self.frames += 1
        self._frames.append((float(t), features))
        while self._frames and self._frames[0][0] < t - c.window - 1e-6:
            self._frames.popleft()
        imu = self._imu_rows()
        # drop IMU rows older than the window (keep a little margin for interpolation)
        keep = imu[:, 0] > t + self._offset - c.window - 0.5
        self._imu = [imu[keep]]
        imu = imu[keep]
        if len(self._frames) < 2 or self._frames[-1][0] - self._frames[0][0] < c.window - 1e-3:
            return None
        t0 = self._frames[0][0] + self._offset
        win = imu[(imu[:, 0] >= t0 - 1e-9) & (imu[:, 0] <= t + self._offset + 1e-9)]
        if win.shape[0] < 10:
            return None
        state = self._try_static(t, win)
        if state is None and c.moving and t >= self._next_attempt - 1e-9:
            state = self._try_moving(t, imu)
            if state is None:
                self._back_off(t)
        return state

    def _back_off(self, t: float) -> None:
        c = self.config
        self._interval = min(max(2.0 * self._interval, c.retry_interval), c.max_retry_interval)
        self._next_attempt = t + self._interval

    # -- standstill ------------------------------------------------------------------
    def _image_still(self) -> bool | None:
        """Median feature motion over the window below ``static_max_flow``; None when
        there is nothing to look at."""
        (_, first), (_, last) = self._frames[0], self._frames[-1]
        if first is None or last is None or len(first) == 0 or len(last) == 0:
            return None
        _, i0, i1 = np.intersect1d(first.ids, last.ids, return_indices=True)
        if len(i0) < 5:
            return False
        flow = np.linalg.norm(last.uv0[i1] - first.uv0[i0], axis=1)
        return bool(np.median(flow) < self.config.static_max_flow)

    def _try_static(self, t: float, win: np.ndarray) -> InitialState | None:
        """A standstill: the image is still and the IMU agrees.

        Vision decides where it can: with a still image the IMU may vibrate up to the
        ``vibration_*`` spreads (rotors, motors; the EuRoC MAV idles on the ground at
        ~1 m/s^2 and 0.08 rad/s), and the mean rate is the gyro bias since nothing turns.
        Without features to look at, the IMU alone must be still to the ``static_*``
        spreads.
        """
        c = self.config
        still = self._image_still()
        if still is None:
            est = static_imu_estimate(win, c.static_accel_std, c.static_gyro_std)
        elif still:
            est = static_imu_estimate(win, c.vibration_accel_std, c.vibration_gyro_std)
        else:
            return None
        if est is None:
            return None
        if abs(np.linalg.norm(est.gravity_B) / GRAVITY_MAGNITUDE - 1.0) > c.static_gravity_error:
            return None  # not at rest (or a large accelerometer bias): the moving way decides
        # at rest the accelerometer measures -g in B: f = R_W_B^T (0 - g_W)
        return InitialState(
            t=t, R_W_B=est.R_W_B(), p_W_B=np.zeros(3), v_W_B=np.zeros(3),
            bias_gyro=est.bias_gyro, bias_accel=np.zeros(3), static=True,
        )

    # -- moving, stereo ----------------------------------------------------------------
    def _try_moving(self, t: float, imu: np.ndarray) -> InitialState | None:
        """Robust visual-inertial alignment with the gyro rotations (module docstring).

        With the gyro-integrated rotations ``R_k`` (first body frame B0) and the integrals
        ``alpha_k`` of the rotated specific force, the camera centres are linear in the
        unknown velocity ``v0`` and gravity ``g0``: ``c_k = v0 dt + g0 dt^2/2 + alpha_k +
        R_k p_BC``. A landmark ``L`` seen along the unit bearing ``b`` satisfies
        ``[b]x (L - c_k) = 0``; stereo bearings (known baseline) fix the scale.

        Three stages: (1) RANSAC on the linear system with a zero gyro bias, one
        candidate consensus per threshold of ``ransac_thresholds`` (:meth:`_ransac`);
        (2) per candidate, Gauss-Newton on the reprojection error of its tracks over
        ``(v0, g0, b_g)``, the rotations re-integrated with the bias, and the consistent
        tracks at that model with ``inlier_threshold``: the candidate with most wins;
        (3) a last refinement on those tracks.
        """
        c = self.config
        frames = list(self._frames)
        if len(frames) < c.min_frames:
            return None
        tk = np.array([f[0] for f in frames]) + self._offset
        rows = imu[(imu[:, 0] > tk[0] + 1e-9) & (imu[:, 0] < tk[-1] - 1e-9)]
        if rows.shape[0] < 5:
            return None
        self.attempts += 1
        chunk = np.vstack([_row_at(imu, tk[0]), rows, _row_at(imu, tk[-1])])
        obs = _Observations.gather(frames)
        if obs is None or obs.n < c.min_points:
            self.last_inliers = (0, 0 if obs is None else obs.n)
            return None
        motion = _Motion(chunk, tk, self._cams)
        strict = c.inlier_threshold / self._focal
        best = None
        for theta, consensus in self._ransac(_Tracks.build(obs, motion.at(np.zeros(3)))):
            x = self._refine(obs, motion, np.concatenate([theta, np.zeros(3)]), consensus,
                             iterations=c.candidate_iterations)
            if x is None:
                continue
            inliers = _Tracks.build(obs, motion.at(x[6:])).rms(x[None, :6])[0] < strict
            if best is None or inliers.sum() > best[1].sum():
                best = (x, inliers)
        if best is None:
            return None
        x, inliers = best
        self.last_inliers = (int(inliers.sum()), obs.n)
        if inliers.sum() < max(c.min_points, c.min_inlier_ratio * obs.n):
            return None
        refined = self._refine(obs, motion, x, inliers, with_model=True)
        if refined is None:
            return None
        x, S, g = refined
        g0 = x[3:6]
        if abs(np.linalg.norm(g0) / GRAVITY_MAGNITUDE - 1.0) > c.max_gravity_error:
            return None
        g_fixed = g0 / np.linalg.norm(g0) * GRAVITY_MAGNITUDE
        # velocity again with the gravity norm fixed, on the last quadratic model
        # (S (x - x*) = 0 at the minimiser x*; fixing g moves v by -S_vv^-1 S_vg dg)
        try:
            v0 = x[:3] - np.linalg.solve(S[:3, :3], S[:3, 3:6] @ (g_fixed - g0))
        except np.linalg.LinAlgError:
            return None
        bg = x[6:]
        _, R_end, p_end_B0, v_end_B0 = motion.end(bg)
        dt_end = tk[-1] - tk[0]
        R_W_B0 = gravity_aligned_rotation(g_fixed)
        v_end = v0 + g_fixed * dt_end + v_end_B0
        p_end = v0 * dt_end + 0.5 * g_fixed * dt_end**2 + p_end_B0
        return InitialState(
            t=t, R_W_B=nearest_rotation(R_W_B0 @ R_end), p_W_B=R_W_B0 @ p_end, v_W_B=R_W_B0 @ v_end,
            bias_gyro=bg.copy(), bias_accel=np.zeros(3), static=False,
        )

    def _ransac(self, tracks: _Tracks) -> list[tuple[np.ndarray, np.ndarray]]:
        """RANSAC over samples of tracks at zero gyro bias: for each threshold of
        ``ransac_thresholds`` the best hypothesis by MSAC score, re-solved on its
        consistent tracks; returns the distinct ``(theta, consensus)`` candidates.

        Several scales because an uncompensated gyro bias rotates every bearing a little
        (the static scene is then consistent only at a coarse threshold), while at a
        coarse threshold a large object moving with the camera (an occluder whose
        features scroll) can pass for the world: each candidate is refined with the bias
        and judged at the strict threshold by the caller.
        """
        c = self.config
        usable = np.flatnonzero(tracks.usable)
        n = len(usable)
        if n < c.min_points:
            self.last_inliers = (0, n)
            return []
        rng = np.random.default_rng(self.attempts)  # deterministic per attempt
        k = min(c.ransac_sample, n)
        hyps = [tracks.solve(tracks.usable)]  # all tracks: the answer when there are no outliers
        for _ in range(c.ransac_iterations):
            mask = np.zeros(tracks.n, bool)
            mask[rng.choice(usable, k, replace=False)] = True
            hyps.append(tracks.solve(mask))
        theta = np.array([h for h in hyps if h is not None]).reshape(-1, 6)
        gnorm = np.linalg.norm(theta[:, 3:], axis=1)
        theta = theta[np.abs(gnorm / GRAVITY_MAGNITUDE - 1.0) <= c.hypothesis_gravity_error]
        if len(theta) == 0:
            return []
        rms = tracks.rms(theta)  # (H, n)
        out: list[tuple[np.ndarray, np.ndarray]] = []
        for px in c.ransac_thresholds:
            thr = px / self._focal
            best = int(np.argmin((np.minimum(rms, thr) ** 2).sum(axis=1)))
            consensus = rms[best] < thr
            # a consensus (nearly) the same as one found at a finer scale adds nothing
            if consensus.sum() < c.min_points or any(
                    np.count_nonzero(consensus != o[1]) <= 0.05 * max(consensus.sum(), 1) for o in out):
                continue
            refit = tracks.solve(consensus)
            out.append((theta[best] if refit is None else refit, consensus))
        return out

    def _refine(self, obs: _Observations, motion: _Motion, x: np.ndarray, mask: np.ndarray,
                with_model: bool = False, iterations: int | None = None):
        """Gauss-Newton over ``x = (v0, g0, b_g)`` on the normalised reprojection error of the
        tracks in ``mask`` (landmarks eliminated per track). Returns ``x``, or with
        ``with_model`` ``(x, S, g)`` with the reduced normal equations of the last step."""
        S = g = None
        n = self.config.refine_iterations if iterations is None else iterations
        for _ in range(max(n, 1)):
            step = _gauss_newton(obs, motion, x, mask)
            if step is None:
                return None
            dx, S, g = step
            x = x + dx
            if not np.all(np.isfinite(x)):
                return None
        return (x, S, g) if with_model else x


class _Motion:
    """The window's IMU motion in the first body frame B0 (zero gravity), for a gyro bias.

    ``at(bg)`` gives ``(R_k, alpha_k, dt_k)`` at the frame times; ``end(bg)`` the last
    row's ``(t, R, p, v)``. The camera extrinsics ride along for :class:`_Tracks`.
    """

    def __init__(self, chunk: np.ndarray, tk: np.ndarray, cams) -> None:
        self.chunk, self.tk, self.cams = chunk, tk, cams
        self._cache: dict[tuple[float, ...], tuple] = {}

    def _integrate(self, bg: np.ndarray):
        key = tuple(np.round(bg, 15))
        if key not in self._cache:
            start = ImuState(self.tk[0], np.eye(3), np.zeros(3), np.zeros(3))
            # midpoint: the window is short (1 s at the IMU rate) and this runs ~10 times
            self._cache[key] = integrate_states(start, self.chunk, gravity=np.zeros(3), bias_gyro=bg,
                                                method="midpoint")
        return self._cache[key]

    def at(self, bg: np.ndarray):
        ts, Rs, ps, _ = self._integrate(bg)
        idx = np.clip(np.searchsorted(ts, self.tk - 1e-9), 0, len(ts) - 1)
        return Rs[idx], ps[idx], self.tk - self.tk[0], self.cams

    def end(self, bg: np.ndarray):
        ts, Rs, ps, vs = self._integrate(bg)
        return ts[-1], Rs[-1], ps[-1], vs[-1]


@dataclass(frozen=True, eq=False)
class _Observations:
    """Tracks of the window usable for the alignment (>= 3 frames, once in stereo), flat:
    one row per observation, observations of a track contiguous."""

    track: np.ndarray  # (K,)
    starts: np.ndarray  # (n,)
    frame: np.ndarray  # (K,) index of the frame in the window
    cam: np.ndarray  # (K,)
    z: np.ndarray  # (K,2) undistorted normalised coordinates

    @property
    def n(self) -> int:
        return int(self.starts.shape[0])

    @classmethod
    def gather(cls, frames) -> _Observations | None:
        obs: dict[int, list[tuple[int, int, np.ndarray]]] = {}
        for k, (_, f) in enumerate(frames):
            if f is None or len(f) == 0:
                continue
            ids, xy0, xy1, stereo = f.ids.tolist(), f.xy0, f.xy1, f.stereo
            for j, fid in enumerate(ids):
                lst = obs.setdefault(fid, [])
                lst.append((k, 0, xy0[j]))
                if stereo[j]:
                    lst.append((k, 1, xy1[j]))
        tracks = [lst for lst in obs.values()
                  if len({o[0] for o in lst}) >= 3 and any(o[1] == 1 for o in lst)]
        if not tracks:
            return None
        counts = np.array([len(t) for t in tracks])
        flat = [o for t in tracks for o in t]
        return cls(np.repeat(np.arange(len(tracks)), counts), np.concatenate([[0], np.cumsum(counts)[:-1]]),
                   np.array([o[0] for o in flat]), np.array([o[1] for o in flat]),
                   np.array([o[2] for o in flat]))


@dataclass(frozen=True, eq=False)
class _Tracks:
    """The linear alignment of every track at one motion (batched).

    Per observation: camera rotation ``R_WC`` (in the first body frame), camera-centre
    offset ``off`` (``c = off + D theta``), ``dt``, measurement ``z``. Per track, the
    linear ray system reduced to ``theta = (v0, g0)`` (``S_j``, ``s_j``), the linear
    triangulation ``L_j(theta) = l0_j - M_j theta``, and whether its rays place the
    landmark at all (``usable``: not (nearly) parallel).
    """

    obs: _Observations
    R_WC: np.ndarray  # (K,3,3)
    off: np.ndarray  # (K,3)
    dt: np.ndarray  # (K,)
    S: np.ndarray  # (n,6,6)
    s: np.ndarray  # (n,6)
    l0: np.ndarray  # (n,3)
    M: np.ndarray  # (n,3,6)
    usable: np.ndarray  # (n,)

    @property
    def n(self) -> int:
        return self.obs.n

    @classmethod
    def build(cls, obs: _Observations, motion) -> _Tracks:
        R_k, alpha_k, dt, cams = motion
        R_WC, off = _cameras(obs, R_k, alpha_k, cams)
        d = dt[obs.frame]
        st = obs.starts
        b = np.einsum("kij,kj->ki", R_WC, np.column_stack([obs.z, np.ones(len(obs.z))]))
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        Bx = skew(b)  # (K,3,3): rows [b]x L + Bm theta = [b]x off
        Bm = -(Bx @ _design(d))
        y = np.einsum("kij,kj->ki", Bx, off)
        BxT = np.swapaxes(Bx, 1, 2)
        AtA = np.add.reduceat(BxT @ Bx, st)  # (n,3,3)
        AtB = np.add.reduceat(BxT @ Bm, st)  # (n,3,6)
        Aty = np.add.reduceat(np.einsum("kji,kj->ki", Bx, y), st)  # (n,3)
        BtB = np.add.reduceat(np.swapaxes(Bm, 1, 2) @ Bm, st)  # (n,6,6)
        Bty = np.add.reduceat(np.einsum("kji,kj->ki", Bm, y), st)  # (n,6)
        usable = np.linalg.cond(AtA) < 1e8
        Ainv = np.linalg.inv(AtA + (~usable)[:, None, None] * np.eye(3))
        M = Ainv @ AtB  # L = Ainv (Aty - AtB theta)
        l0 = np.einsum("nij,nj->ni", Ainv, Aty)
        S = BtB - np.swapaxes(AtB, 1, 2) @ M
        s = Bty - np.einsum("nji,nj->ni", AtB, l0)
        return cls(obs, R_WC, off, d, S, s, l0, M, usable)

    def solve(self, mask: np.ndarray) -> np.ndarray | None:
        """theta of the linear system of the usable tracks in ``mask``."""
        mask = mask & self.usable
        try:
            theta = np.linalg.solve(self.S[mask].sum(axis=0), self.s[mask].sum(axis=0))
        except np.linalg.LinAlgError:
            return None
        return theta if np.all(np.isfinite(theta)) else None

    def rms(self, theta: np.ndarray) -> np.ndarray:
        """RMS normalised reprojection error of every track (H, n) under each hypothesis
        ``theta`` (H, 6), landmarks linearly triangulated at it; inf for a track behind a
        camera or not usable."""
        L = self.l0[None] - np.einsum("nij,hj->hni", self.M, theta)
        c = self.off[None] + np.einsum("kij,hj->hki", _design(self.dt), theta)
        P = np.einsum("kji,hkj->hki", self.R_WC, L[:, self.obs.track] - c)
        Z = P[..., 2]
        st = self.obs.starts
        behind = np.add.reduceat((Z < 0.05).astype(np.int64), st, axis=1) > 0
        e = P[..., :2] / np.where(np.abs(Z) < 1e-9, 1e-9, Z)[..., None] - self.obs.z[None]
        counts = np.diff(np.append(st, len(self.obs.track)))
        ms = np.add.reduceat(np.sum(e * e, axis=2), st, axis=1) / counts
        return np.where(behind | ~self.usable[None], np.inf, np.sqrt(ms))


def _cameras(obs: _Observations, R_k: np.ndarray, alpha_k: np.ndarray, cams):
    """Rotation (K,3,3) and centre offset (K,3) of each observation's camera in B0."""
    R_BC = np.array([cam[0] for cam in cams])[obs.cam]
    p_BC = np.array([cam[1] for cam in cams])[obs.cam]
    Rk = R_k[obs.frame]
    return Rk @ R_BC, alpha_k[obs.frame] + np.einsum("kij,kj->ki", Rk, p_BC)


def _residuals(obs: _Observations, R_WC, off, dt, theta, L):
    """Normalised reprojection errors (K,2) and points in the cameras (K,3)."""
    c = off + np.einsum("kij,j->ki", _design(dt), theta)
    P = np.einsum("kji,kj->ki", R_WC, L[obs.track] - c)
    Z = np.where(np.abs(P[:, 2]) < 1e-9, 1e-9, P[:, 2])
    return P[:, :2] / Z[:, None] - obs.z, P


def _gauss_newton(obs: _Observations, motion: _Motion, x: np.ndarray, mask: np.ndarray,
                  h: float = 1e-6):
    """One Gauss-Newton step over ``x = (v0, g0, b_g)`` with the landmarks of the tracks in
    ``mask`` eliminated (each first triangulated linearly at ``x``). The Jacobian in
    ``theta`` is analytic, in ``b_g`` by forward differences of re-integrated rotations.
    Returns ``(dx, S, g)`` (``S dx = -g``, the reduced normal equations) or None."""
    theta, bg = x[:6], x[6:]
    tracks = _Tracks.build(obs, motion.at(bg))
    mask = mask & tracks.usable
    L = tracks.l0 - np.einsum("nij,j->ni", tracks.M, theta)
    e, P = _residuals(obs, tracks.R_WC, tracks.off, tracks.dt, theta, L)
    used = mask[obs.track]
    if np.any(P[used, 2] < 0.05):
        return None
    Zc = P[:, 2]
    Jpi = np.zeros((len(Zc), 2, 3))
    Jpi[:, 0, 0] = Jpi[:, 1, 1] = 1.0 / Zc
    Jpi[:, 0, 2] = -P[:, 0] / Zc**2
    Jpi[:, 1, 2] = -P[:, 1] / Zc**2
    JL = Jpi @ np.swapaxes(tracks.R_WC, 1, 2)  # d e / d L
    Jx = np.zeros((len(Zc), 2, 9))
    Jx[:, :, :6] = -(JL @ _design(tracks.dt))  # d e / d theta
    R_k, alpha_k, dt, cams = motion.at(bg)
    for i in range(3):
        db = np.zeros(3)
        db[i] = h
        R_WC_i, off_i = _cameras(obs, *motion.at(bg + db)[:2], cams)
        e_i, _ = _residuals(obs, R_WC_i, off_i, dt[obs.frame], theta, L)
        Jx[:, :, 6 + i] = (e_i - e) / h
    w = used.astype(np.float64)[:, None, None]
    JL, Jx = JL * w, Jx * w
    st = obs.starts
    C = np.add.reduceat(np.swapaxes(JL, 1, 2) @ JL, st)  # (n,3,3)
    B = np.add.reduceat(np.swapaxes(Jx, 1, 2) @ JL, st)  # (n,9,3)
    A = np.add.reduceat(np.swapaxes(Jx, 1, 2) @ Jx, st)  # (n,9,9)
    gL = np.add.reduceat(np.einsum("kji,kj->ki", JL, e), st)
    gx = np.add.reduceat(np.einsum("kji,kj->ki", Jx, e), st)
    sel = mask & (np.linalg.cond(C) < 1e10)
    if sel.sum() < 6:
        return None
    BC = B[sel] @ np.linalg.inv(C[sel])
    S = (A[sel] - BC @ np.swapaxes(B[sel], 1, 2)).sum(axis=0)
    g = (gx[sel] - np.einsum("nij,nj->ni", BC, gL[sel])).sum(axis=0)
    try:
        dx = np.linalg.solve(S, -g)
    except np.linalg.LinAlgError:
        return None
    return dx, S, g


def _design(dt: np.ndarray) -> np.ndarray:
    """``D`` (K,3,6) with ``c = off + D theta``: ``[dt I, dt^2/2 I]``."""
    D = np.zeros((len(dt), 3, 6))
    D[:, :, :3] = np.eye(3) * dt[:, None, None]
    D[:, :, 3:] = np.eye(3) * (0.5 * dt**2)[:, None, None]
    return D


def _row_at(imu: np.ndarray, t: float) -> np.ndarray:
    """An IMU row at time ``t`` by linear interpolation (held at the ends)."""
    row = np.array([t] + [np.interp(t, imu[:, 0], imu[:, j]) for j in range(1, 7)])
    return row[None]
