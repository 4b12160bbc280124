"""Keyframe-based sliding-window visual-inertial odometry.

Per frame (see :meth:`SlidingWindow.process`):

1. **preintegrate** the IMU samples since the last keyframe (:mod:`.preintegration`);
2. **track** features with the shared KLT front-end on the left camera and estimate the
   frame's state by a motion-only solve (IMU factor from the last keyframe +
   reprojections of the window's landmarks, held fixed);
3. **select keyframe** by time, parallax and the number of tracked landmarks;
4. at a keyframe, match its features into cam1 (``stereo_on_keyframes``; before
   initialisation every frame is matched), **triangulate** new landmarks from stereo,
   **optimise** the window
   (all keyframe states and landmarks, Levenberg-Marquardt with a Schur complement,
   :mod:`.solver`), reject outliers;
5. **marginalise** the oldest keyframe into a prior when the window is full
   (:mod:`.marginalization`).

Every calibration value (intrinsics through the front-end's undistortion and the
reprojection whitening, extrinsics ``T_B_C``, IMU noise densities, time offset) comes
from the :class:`~vio_gym.calibration.Calibration` given to :meth:`reset`, so belief
perturbations reach the estimator.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass

import numpy as np
from threadpoolctl import ThreadpoolController
from vio_gym_adapters.frontend import FrameFeatures, StereoTracker
from vio_gym_adapters.initialization import Initializer

from vio_gym.calibration import Calibration
from vio_gym.errors import CalibrationError, EstimatorError
from vio_gym.estimator import Estimate, Status
from vio_gym.geometry import so3_exp
from vio_gym.trajectory import Trajectory

from .config import SlidingWindowConfig
from .factors import KeyframeState, Observations, Prior, StereoRig, reprojection
from .marginalization import marginalize_oldest
from .preintegration import STATE_DIM, ImuNoise, Preintegration, imu_segment
from .solver import Graph, SolverOptions, solve


@dataclass
class _Landmark:
    P_W: np.ndarray
    birth_key: int  # first keyframe whose observations belong to this landmark


def hessian_diagnostics(S: np.ndarray, rank_tolerance: float = 1e-10) -> dict[str, float]:
    """Observability numbers of a (reduced) Hessian.

    ``S`` is equilibrated by its diagonal first (``D^-1/2 S D^-1/2``) so units of
    different state blocks (rad, m, m/s) do not decide the numbers; a direction the
    data does not constrain stays (near) singular after scaling.

    Returns:
        ``info_dim`` (size), ``info_rank`` (eigenvalues above ``rank_tolerance`` times
        the largest, scaled), ``jacobian_cond`` (sqrt of the scaled Hessian's condition
        number = condition of the column-equilibrated Jacobian), ``hessian_min_eig``
        (smallest eigenvalue of ``S`` itself).
    """
    S = 0.5 * (S + S.T)
    diag = np.diag(S)
    # a state with (numerically) no information at all stays a zero row after scaling
    d = np.where(diag > 1e-14 * max(float(diag.max()), 1e-300), np.sqrt(np.abs(diag)), np.inf)
    w = np.linalg.eigvalsh(S / d[:, None] / d[None, :])
    w_max = max(float(w.max()), 1e-300)
    w_min = float(w.min())
    return {
        "info_dim": int(S.shape[0]),
        "info_rank": int(np.sum(w > rank_tolerance * w_max)),
        "jacobian_cond": float(np.sqrt(w_max / max(w_min, 1e-300 * w_max))) if w_min > 0 else float("inf"),
        "hessian_min_eig": float(np.linalg.eigvalsh(S).min()),
    }


class SlidingWindow:
    """Sliding-window visual-inertial optimiser (the ``sliding_window`` estimator).

    Args:
        config: a :class:`SlidingWindowConfig`; keyword arguments override its fields
            (``SlidingWindow(window_size=8)``), as the estimator registry passes them.
    """

    #: Behaviour version: bumped whenever a change moves the numbers this estimator
    #: produces (``bench/sections.py`` records it; the staleness test compares).
    version = "5"

    def __init__(self, config: SlidingWindowConfig | None = None, **overrides) -> None:
        config = config or SlidingWindowConfig()
        if overrides:
            try:
                # nested settings given as mappings (a scenario's YAML) change only the
                # keys they name, on top of this estimator's own defaults
                for name in ("tracker", "initializer", "window_solver"):
                    if isinstance(overrides.get(name), dict):
                        overrides[name] = dataclasses.replace(getattr(config, name), **overrides[name])
                config = dataclasses.replace(config, **overrides)
            except TypeError as exc:
                raise EstimatorError(f"unknown sliding_window setting: {exc}", field="config") from None
        self.config = config
        self._calibration: Calibration | None = None

    # -- protocol ------------------------------------------------------------------------
    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        if not calibration.stereo:
            raise CalibrationError("sliding_window needs a stereo calibration", field="cameras")
        c = self.config
        self._calibration = calibration
        imu = calibration.imu
        self._noise = ImuNoise(
            imu.gyro_noise_density, imu.accel_noise_density, imu.gyro_random_walk, imu.accel_random_walk
        )
        self._rig = StereoRig.from_calibration(calibration, c.pixel_sigma)
        self._R_C0_B = calibration.cameras[0].T_C_B[:3, :3]
        self._time_offset = calibration.time_offset
        self._tracker = StereoTracker(calibration, c.tracker)
        self._initializer = Initializer(calibration, c.initializer)
        self._threads = ThreadpoolController() if c.single_thread else None
        self._imu = np.zeros((0, 7))
        self._t_prev: float | None = None
        self._initialized = False
        self._window_start = 0.0
        self._keys: list[int] = []
        self._states: list[KeyframeState] = []
        self._features: list[FrameFeatures] = []
        self._imu_factors: list[Preintegration] = []  # factor k links states k and k+1
        self._prior: Prior | None = None
        self._landmarks: dict[int, _Landmark] = {}
        self._rejected: dict[int, set[int]] = {}  # keyframe id -> features left out there
        self._next_key = 0
        self._pre: Preintegration | None = None
        self._current: KeyframeState | None = None
        self._last_visual_ok = 0.0
        self._status = Status.NOT_INITIALIZED
        self._diag: dict[str, float] = {}
        self._hessian: np.ndarray | None = None
        self._gated: set[int] = set()
        self._anchor: KeyframeState | None = None
        self._history: dict[int, tuple[float, np.ndarray]] = {}
        self._structure = 0  # bumped when keyframes, landmarks or rejections change (graph cache)
        self._graph_cache: tuple | None = None
        self._solve_left = 0  # LM iterations left of the window solve under way
        self._marginalize_due = False
        self._imu_version = 0  # bumped when a window IMU factor is re-integrated
        self._carry: tuple | None = None  # the last window solve's linearisation, and its key
        self._stereo_pending = False  # this frame's features still lack their cam1 matches

    def step(self, observation) -> Estimate:
        if self._calibration is None:
            raise EstimatorError("step() before reset()", field="calibration")
        with self._one_thread():
            t = float(observation["t"])
            imu = np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7)
            R_prev_cur = self._gyro_rotation(imu, t)
            R_C = None if R_prev_cur is None else self._R_C0_B @ R_prev_cur @ self._R_C0_B.T
            # once initialised, cam1 is matched only when the frame turns out a keyframe
            # (after its motion-only solve, on the left camera): no other frame uses it
            defer = self.config.stereo_on_keyframes and self._initialized
            feats = self._tracker.track(t, observation["cam0"], observation["cam1"], R_C0prev_C0=R_C,
                                        stereo=not defer)
            self._stereo_pending = defer
            try:
                return self._process(t, imu, feats)
            finally:
                self._stereo_pending = False

    def close(self) -> None:
        self._calibration = None

    def diagnostics(self) -> dict[str, float]:
        """Numbers of the latest window solve's Hessian (landmarks eliminated, prior
        included; see :func:`hessian_diagnostics`), plus ``keyframes``, ``landmarks``,
        ``cost`` of that solve and ``tracked_landmarks`` of the latest frame.

        The eigen-decompositions run here, on request, once per solve: they describe the
        estimate, they are not part of making it (``step`` does not pay for them)."""
        if self._hessian is not None:
            # on one BLAS thread too: a threaded eigen-decomposition leaves BLAS threads
            # spinning on the other core into the next frame (they cost more than it)
            with self._one_thread():
                self._diag.update(hessian_diagnostics(self._hessian))
            self._hessian = None
        return dict(self._diag)

    @property
    def initializer(self) -> Initializer:
        """The shared initialiser of the current episode (its ``attempts``, ``frames``)."""
        return self._initializer

    def final_trajectory(self) -> Trajectory | None:
        """Keyframe poses after their last window solve (marginalised ones included)."""
        for key, st in zip(self._keys, self._states):
            self._history[key] = (st.t, st.T_W_B)
        if len(self._history) < 2:
            return None
        items = sorted(self._history.values(), key=lambda x: x[0])
        return Trajectory(np.array([x[0] for x in items]), np.array([x[1] for x in items]))

    # -- the algorithm -------------------------------------------------------------------
    def process(self, t: float, imu: np.ndarray, feats: FrameFeatures) -> Estimate:
        """One frame given its features: IMU samples in ``(t_prev, t]`` and the output of
        a :class:`~vio_gym_adapters.frontend.StereoTracker` (or features from elsewhere)."""
        with self._one_thread():
            return self._process(t, imu, feats)

    def _one_thread(self):
        if self._threads is None:
            return contextlib.nullcontext()
        return self._threads.limit(limits=1, user_api="blas")

    def _process(self, t: float, imu: np.ndarray, feats: FrameFeatures) -> Estimate:
        imu = imu[np.all(np.isfinite(imu), axis=1)]  # a corrupt sample carries nothing
        self._append_imu(imu)
        if not self._initialized:
            self._initializer.add_imu(imu)
        t_prev, self._t_prev = self._t_prev, t
        if not self._initialized:
            return self._initialize(t, feats)
        self._preintegrate(t_prev, t)
        predicted = self._predict()
        if not _plausible(predicted, self.config.max_speed):
            return self._diverged()
        state, inliers = self._track(predicted, feats)
        if self._stereo_pending and inliers < self.config.keyframe_min_tracked:
            # the left camera alone holds too few inliers (an IMU believed too precise
            # keeps the solve near a wrong prediction): match cam1 now and solve again
            feats = self._with_stereo(feats)
            state, inliers = self._track(predicted, feats)
        if inliers < self.config.min_tracked:
            return self._visual_failure(t, predicted, feats)
        self._last_visual_ok = t
        self._current = state
        if self._is_keyframe(t, feats):
            feats = self._with_stereo(feats)
            self._finish_window()
            self._add_keyframe(state, feats)
            self._rejected.setdefault(self._keys[-1], set()).update(self._gated)
            self._structure += 1
            self._solve_left = self.config.window_solver.max_iterations
            # bootstrap keyframes (every frame, just after initialisation) are solved in
            # full: velocity, gravity and biases settle there, and the next frame is a
            # keyframe again, with no frame in between to finish the solve on
            bootstrap = t - self._window_start < self.config.bootstrap_duration
            self._optimize_window(self._solve_left if bootstrap else self.config.keyframe_iterations)
            self._marginalize_due = len(self._states) > self.config.window_size
            self._current = self._states[-1]
        else:
            self._continue_window()
        if not _plausible(self._current, self.config.max_speed):
            return self._diverged()
        self._status = Status.OK
        return Estimate(self._current.T_W_B, Status.OK)

    def _with_stereo(self, feats: FrameFeatures) -> FrameFeatures:
        """The frame's features with their cam1 matches (made now if ``step`` deferred them)."""
        if not self._stereo_pending:
            return feats
        self._stereo_pending = False
        return self._tracker.match_stereo()

    def _diverged(self) -> Estimate:
        """A non-finite or implausible state: LOST, and a fresh start (new world frame)."""
        self._imu = np.zeros((0, 7))
        return self._lost(anchor=None)

    # -- initialisation -------------------------------------------------------------------
    def _initialize(self, t: float, feats: FrameFeatures) -> Estimate:
        """Feed the shared initialiser until it gives a state, then start the window.

        The initialiser (:mod:`vio_gym_adapters.initialization`) finds gravity, gyro bias
        and velocity from a standstill or a moving stereo window. After it, every frame
        is a keyframe for ``bootstrap_duration`` so the window refines velocity, gravity
        direction and biases jointly before keyframes thin out.
        """
        init = self._initializer.add_frame(t, feats)
        if init is None or np.count_nonzero(feats.stereo) < 3 * self.config.min_tracked:
            # once tracking has been lost, say so until the estimator is back
            return Estimate.lost() if self._status == Status.LOST else Estimate.not_initialized()
        R, p, v = init.R_W_B.copy(), init.p_W_B.copy(), init.v_W_B.copy()
        if self._anchor is not None:
            # after a loss: continue the old world frame from the anchor (yaw and position)
            yaw = np.arctan2(self._anchor.R[1, 0], self._anchor.R[0, 0]) - np.arctan2(R[1, 0], R[0, 0])
            Rz = so3_exp(np.array([0.0, 0.0, yaw]))
            R, p, v = Rz @ R, self._anchor.p + Rz @ p, Rz @ v
            self._anchor = None
        state = KeyframeState(t, R, p, v, init.bias_gyro.copy(), init.bias_accel.copy())
        self._prior = self._gauge_prior(state, init.static)
        self._start_window(state, feats)
        self._initialized = True
        self._last_visual_ok = t
        self._status = Status.OK
        return Estimate(state.T_W_B, Status.OK)

    def _gauge_prior(self, state: KeyframeState, still: bool) -> Prior:
        """Prior on the first keyframe: fixes position and yaw (the unobservable gauge)."""
        c = self.config
        info_theta_W = np.diag(
            [c.prior_tilt_sigma**-2, c.prior_tilt_sigma**-2, c.prior_yaw_sigma**-2]
        )
        # body-frame perturbation dtheta rotates the world frame by R dtheta
        H = np.zeros((STATE_DIM, STATE_DIM))
        H[0:3, 0:3] = state.R.T @ info_theta_W @ state.R
        H[3:6, 3:6] = np.eye(3) * c.prior_position_sigma**-2
        sv = c.prior_velocity_sigma_still if still else c.prior_velocity_sigma_moving
        H[6:9, 6:9] = np.eye(3) * sv**-2
        H[9:12, 9:12] = np.eye(3) * c.prior_gyro_bias_sigma**-2
        H[12:15, 12:15] = np.eye(3) * c.prior_accel_bias_sigma**-2
        return Prior.from_information([self._next_key], [state], H, np.zeros(STATE_DIM), eps=0.0)

    def _start_window(self, state: KeyframeState, feats: FrameFeatures) -> None:
        self._structure += 1
        self._keys, self._states, self._features, self._imu_factors = [], [], [], []
        self._landmarks, self._rejected = {}, {}
        self._window_start = state.t
        self._add_keyframe(state, feats)
        self._current = state

    # -- IMU ---------------------------------------------------------------------------------
    def _append_imu(self, imu: np.ndarray) -> None:
        if len(imu):
            self._imu = np.concatenate([self._imu, imu])
        if self._states:
            keep = self._imu[:, 0] > self._states[-1].t + self._time_offset - 1.0
            keep[-2:] = True
            self._imu = self._imu[keep]

    def _gyro_rotation(self, imu: np.ndarray, t: float) -> np.ndarray | None:
        """Rotation of the body at ``t`` in the body at the previous frame, from the gyro."""
        if self._t_prev is None or len(imu) == 0:
            return None
        bg = self._current.bg if self._current is not None else np.zeros(3)
        samples = np.concatenate([self._imu[-1:], imu]) if len(self._imu) else imu
        dt, w, _ = imu_segment(samples, self._t_prev + self._time_offset, t + self._time_offset)
        R = np.eye(3)
        for h, wk in zip(dt, w):
            R = R @ so3_exp((wk - bg) * h)
        return R

    def _preintegrate(self, t0: float, t1: float) -> None:
        off = self._time_offset
        self._pre.integrate(*imu_segment(self._imu, t0 + off, t1 + off))

    def _predict(self) -> KeyframeState:
        kf = self._states[-1]
        R, p, v = self._pre.predict(kf.R, kf.p, kf.v, kf.bg, kf.ba)
        return KeyframeState(self._t_prev, R, p, v, kf.bg.copy(), kf.ba.copy())

    # -- tracking ------------------------------------------------------------------------------
    def _frame_observations(self, feats: FrameFeatures, fids: np.ndarray, state: int, key: int,
                            birth: np.ndarray | None = None):
        """Observations of known landmarks in one frame (left always, right if matched).

        ``fids``: the landmarks' feature ids, sorted (a landmark's index is its position);
        ``birth``: their first keyframes, to leave out observations older than a landmark.
        Observations rejected at keyframe ``key`` stay out. Returns ``(state, landmark,
        camera, xy)`` arrays, a feature's left row before its right one.
        """
        ids = feats.ids
        if len(fids) == 0 or len(ids) == 0:
            return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
        pos = np.minimum(np.searchsorted(fids, ids), len(fids) - 1)
        found = fids[pos] == ids
        if birth is not None:
            found &= birth[pos] <= key
        rejected = self._rejected.get(key)
        if rejected:
            found &= ~np.isin(ids, np.fromiter(rejected, np.int64, len(rejected)))
        n = np.flatnonzero(found)
        r = n[feats.stereo[n]]
        order = np.argsort(np.concatenate([2 * n, 2 * r + 1]), kind="stable")
        lm = np.concatenate([pos[n], pos[r]])[order]
        cam = np.concatenate([np.zeros(len(n), np.int64), np.ones(len(r), np.int64)])[order]
        xy = np.concatenate([feats.xy0[n], feats.xy1[r]])[order]
        return np.full(len(lm), state, np.int64), lm, cam, xy

    def _track(self, predicted: KeyframeState, feats: FrameFeatures) -> tuple[KeyframeState, int]:
        """Motion-only solve of the current frame; returns the state and its inlier count.

        Observations far from where the IMU prediction projects their landmark
        (``prediction_gate`` sigmas) are set aside first: over one frame the IMU is
        precise to about a pixel, while structured outliers (features on a moving
        occluder) agree with each other but not with the IMU, and a robust loss alone
        would follow them once they are the majority. Rejected observations of a frame
        that becomes a keyframe stay out of the window too.
        """
        c = self.config
        self._gated = set()
        landmarks = self._landmarks
        fids = sorted(f for f in feats.ids.tolist() if f in landmarks)  # the ones seen here
        P = np.array([landmarks[f].P_W for f in fids]).reshape(-1, 3)
        s, lm, cam, xy = self._frame_observations(feats, np.array(fids, np.int64), 1, -1)
        if len(np.unique(lm)) < c.min_tracked:
            return predicted, len(np.unique(lm))
        obs = Observations(s, lm, cam, xy)
        states = [self._states[-1], predicted]
        R, p = np.array([s_.R for s_ in states]), np.array([s_.p for s_ in states])
        r, valid, _, _ = reprojection(R, p, P, obs, self._rig, jacobians=False)
        near = valid & (np.linalg.norm(r, axis=1) < c.prediction_gate)
        self._gated = {fids[i] for i in obs.landmark[~near].tolist()}
        obs = obs.select(near)
        if len(set(obs.landmark.tolist())) < c.min_tracked:
            return predicted, len(set(obs.landmark.tolist()))
        graph = Graph([self._keys[-1], -1], states, P, obs, [(0, 1, self._pre)], None, self._rig)
        opts = SolverOptions(max_iterations=c.tracking_iterations, huber=c.huber)
        result = solve(graph, opts, fixed=(0,), optimize_landmarks=False, linearize_result=False)
        state = result.states[1]
        R, p = np.array([s_.R for s_ in result.states]), np.array([s_.p for s_ in result.states])
        r, valid, _, _ = reprojection(R, p, P, obs, self._rig, jacobians=False)
        good = valid & (np.linalg.norm(r, axis=1) < c.outlier_gate)
        self._gated |= {fids[i] for i in obs.landmark[~good].tolist()}
        inliers = len(set(obs.landmark[good].tolist()))
        self._diag["tracked_landmarks"] = inliers
        return state, inliers

    def _visual_failure(self, t: float, predicted: KeyframeState, feats: FrameFeatures) -> Estimate:
        """Too few landmarks: coast on the IMU briefly, then report LOST and restart."""
        if not _plausible(predicted, self.config.max_speed):
            return self._diverged()
        self._current = predicted
        if t - self._last_visual_ok <= self.config.lost_after and self._status == Status.OK:
            if t - self._states[-1].t >= self.config.keyframe_max_interval:
                # keep the IMU factor short: the coasting state becomes a keyframe
                feats = self._with_stereo(feats)
                self._finish_window()
                self._add_keyframe(predicted, feats)
                self._solve_left = self.config.window_solver.max_iterations
                self._optimize_window(self._solve_left)
                if len(self._states) > self.config.window_size:
                    self._marginalize()
                self._current = self._states[-1]
            return Estimate(self._current.T_W_B, Status.OK)
        return self._lost(anchor=predicted)

    def _lost(self, anchor: KeyframeState | None) -> Estimate:
        """Report LOST and initialise again with the shared initialiser.

        With an ``anchor`` (the IMU-propagated state when tracking was lost) the new
        window continues in the same world frame: position and yaw follow on from the
        anchor. Without one (divergence) the new window starts a new world frame.
        """
        for key, st in zip(self._keys, self._states):
            self._history[key] = (st.t, st.T_W_B)
        self._status = Status.LOST
        self._initialized = False
        self._initializer.reset()
        self._anchor = anchor.copy() if anchor is not None else None
        self._states, self._keys, self._features, self._imu_factors = [], [], [], []
        self._landmarks, self._prior, self._current = {}, None, None
        self._solve_left, self._marginalize_due = 0, False
        self._structure += 1
        return Estimate.lost()

    # -- keyframes -------------------------------------------------------------------------------
    def _is_keyframe(self, t: float, feats: FrameFeatures) -> bool:
        c = self.config
        if t - self._window_start < c.bootstrap_duration:
            return True  # bootstrap: every frame, until velocity and tilt are known
        dt = t - self._states[-1].t
        if dt >= c.keyframe_max_interval:
            return True
        if dt < c.keyframe_min_interval:
            return False
        tracked = sum(1 for f in feats.ids.tolist() if f in self._landmarks)
        if tracked < c.keyframe_min_tracked:
            return True
        last = self._features[-1]
        common, i_last, i_cur = np.intersect1d(last.ids, feats.ids, return_indices=True)
        if len(common) == 0:
            return True
        fx = self._calibration.cameras[0].intrinsics[0]
        parallax = np.median(np.linalg.norm(feats.xy0[i_cur] - last.xy0[i_last], axis=1)) * fx
        return bool(parallax > c.keyframe_parallax)

    def _add_keyframe(self, state: KeyframeState, feats: FrameFeatures) -> None:
        self._structure += 1
        key = self._next_key
        self._next_key += 1
        if self._states:
            self._imu_factors.append(self._pre)
        self._keys.append(key)
        self._states.append(state.copy())
        self._features.append(feats)
        self._triangulate(state, feats, key)
        self._pre = Preintegration(state.bg, state.ba, self._noise)

    def _triangulate(self, state: KeyframeState, feats: FrameFeatures, key: int) -> None:
        """New landmarks from the stereo matches of features not yet in the window."""
        c = self.config
        new = np.array([bool(s) and f not in self._landmarks for f, s in zip(feats.ids.tolist(), feats.stereo)], bool)
        if not np.any(new):
            return
        T_C0_C1 = self._calibration.T_C0_C1
        R01, t01 = T_C0_C1[:3, :3], T_C0_C1[:3, 3]
        f0 = np.column_stack([feats.xy0[new], np.ones(np.count_nonzero(new))])
        f1 = np.column_stack([feats.xy1[new], np.ones(np.count_nonzero(new))]) @ R01.T
        # midpoint of the two rays: d0 f0 - d1 f1 = t01 (least squares)
        a = np.einsum("ij,ij->i", f0, f0)
        b = np.einsum("ij,ij->i", f0, f1)
        cc = np.einsum("ij,ij->i", f1, f1)
        e = f0 @ t01
        g = f1 @ t01
        den = a * cc - b * b
        ok = np.abs(den) > 1e-12
        den = np.where(ok, den, 1.0)
        d0 = (cc * e - b * g) / den
        d1 = (b * e - a * g) / den
        P_C0 = f0 * d0[:, None]
        depth = P_C0[:, 2]
        ok &= (depth > c.min_depth) & (depth < c.max_depth) & (d1 > c.min_depth)
        T_W_C0 = state.T_W_B @ self._calibration.cameras[0].T_B_C
        P_W = P_C0 @ T_W_C0[:3, :3].T + T_W_C0[:3, 3]
        for fid, P, good in zip(feats.ids[new].tolist(), P_W, ok):
            if good:
                self._landmarks[fid] = _Landmark(P, key)

    # -- window optimisation -------------------------------------------------------------------
    def _graph(self) -> tuple[Graph, list[int]]:
        """The window's graph; landmarks seen from a single keyframe are left out (their
        stereo observations say nothing about the states and would only cost time).

        Its structure (observations, landmark ids) is kept while no keyframe, landmark or
        rejection changes, as between the iterations of one solve spread over frames;
        states and landmark positions are always the current ones."""
        imu = [(k, k + 1, pre) for k, pre in enumerate(self._imu_factors)]
        if self._graph_cache is not None and self._graph_cache[0] == self._structure:
            _, obs, fids = self._graph_cache
            P = np.array([self._landmarks[f].P_W for f in fids]).reshape(-1, 3)
            return Graph(list(self._keys), list(self._states), P, obs, imu, self._prior, self._rig), list(fids)
        graph, fids = self._build_graph(imu)
        self._graph_cache = (self._structure, graph.obs, tuple(fids))
        return graph, fids

    def _build_graph(self, imu) -> tuple[Graph, list[int]]:
        fids = sorted(self._landmarks)
        fid_arr = np.array(fids, np.int64)
        birth = np.array([self._landmarks[f].birth_key for f in fids], dtype=np.int64)
        parts = [self._frame_observations(feats, fid_arr, s, key, birth)
                 for s, (key, feats) in enumerate(zip(self._keys, self._features))]
        S = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        if not len(S):
            P = np.zeros((0, 3))
            return Graph(list(self._keys), list(self._states), P, Observations.empty(), imu, self._prior, self._rig), []
        L = np.concatenate([p[1] for p in parts])
        C = np.concatenate([p[2] for p in parts])
        XY = np.concatenate([p[3] for p in parts])
        n_kf = np.zeros(len(fids), np.int64)
        pairs = np.unique(L * len(self._keys) + S)
        np.add.at(n_kf, pairs // len(self._keys), 1)
        used = np.flatnonzero(n_kf >= 2)
        remap = -np.ones(len(fids), np.int64)
        remap[used] = np.arange(len(used))
        keep = remap[L] >= 0
        obs = Observations(S[keep], remap[L[keep]], C[keep], XY[keep])
        fids = [fids[i] for i in used]
        P = np.array([self._landmarks[f].P_W for f in fids]).reshape(-1, 3)
        return Graph(list(self._keys), list(self._states), P, obs, imu, self._prior, self._rig), fids

    def _optimize_window(self, iterations: int) -> None:
        """Up to ``iterations`` LM iterations of the window solve under way (its budget is
        ``window_solver.max_iterations`` per keyframe). When the solve is done (converged or
        out of budget) its outliers are rejected and its Hessian's diagnostics recorded."""
        c = self.config
        graph, fids = self._graph()
        opts = SolverOptions(
            max_iterations=max(1, min(iterations, self._solve_left)),
            huber=c.huber,
            initial_lambda=c.window_solver.initial_lambda,
            relative_tolerance=c.window_solver.relative_tolerance,
        )
        result = solve(graph, opts, linearization=self._carried_linearization())
        self._states = result.states
        for f, P in zip(fids, result.landmarks):
            self._landmarks[f].P_W = P
        self._carry = (self._structure, self._imu_version, list(self._states), result.linearization)
        self._solve_left = 0 if result.converged else max(self._solve_left - result.iterations, 0)
        if self._solve_left == 0:
            self._complete_solve(graph, result, fids)
        else:
            self._repropagate_if_needed()

    def _carried_linearization(self):
        """The previous window solve's final linearisation, if the window is still exactly
        what it linearised (same structure, IMU factors and state objects): a solve spread
        over frames then does not linearise its start again on each frame."""
        if self._carry is None:
            return None
        structure, imu_version, states, lin = self._carry
        same = (structure == self._structure and imu_version == self._imu_version
                and len(states) == len(self._states) and all(a is b for a, b in zip(states, self._states)))
        return lin if same else None

    def _complete_solve(self, graph: Graph, result, fids: list[int]) -> None:
        tracked = self._diag.get("tracked_landmarks")
        self._diag = {} if tracked is None else {"tracked_landmarks": tracked}
        self._hessian = result.reduced_hessian  # its numbers on request (diagnostics())
        self._diag.update({"keyframes": len(self._states), "landmarks": len(fids), "cost": result.cost_final})
        self._reject_outliers(graph, result, fids)
        self._repropagate_if_needed()

    def _continue_window(self) -> None:
        """Work left from the last keyframe, off its frame's critical path: the
        marginalisation of the oldest keyframe, then ``followup_iterations`` more LM
        iterations of the window solve (state and landmarks move between frames; the
        next frame is predicted from the refined last keyframe), and IMU factors whose
        bias moved are re-integrated a few at a time."""
        if self._marginalize_due:
            self._marginalize()
            self._marginalize_due = False
        if self._solve_left > 0:
            self._optimize_window(self.config.followup_iterations)
        else:
            self._repropagate_if_needed()

    def _finish_window(self) -> None:
        """Before a new keyframe: the marginalisation cannot wait (the window would grow);
        the unfinished solve's iterations are dropped, its work taken over by the new
        keyframe's solve of the same states."""
        if self._marginalize_due:
            self._marginalize()
            self._marginalize_due = False
        self._solve_left = 0

    def _reject_outliers(self, graph: Graph, result, fids: list[int]) -> None:
        self._structure += 1
        obs = graph.obs
        if not len(obs):
            return
        R = np.array([s.R for s in result.states])
        p = np.array([s.p for s in result.states])
        r, valid, _, _ = reprojection(R, p, result.landmarks, obs, self._rig, jacobians=False)
        bad = ~valid | (np.linalg.norm(r, axis=1) > self.config.outlier_gate)
        for s, li in zip(obs.state[bad].tolist(), obs.landmark[bad].tolist()):
            self._rejected.setdefault(self._keys[s], set()).add(fids[li])
        # landmarks behind a camera or left with a single keyframe's worth of support go
        count = np.bincount(obs.landmark[~bad], minlength=len(fids))
        for li in np.flatnonzero(count == 0).tolist():
            self._landmarks.pop(fids[li], None)

    def _repropagate_if_needed(self) -> None:
        """Re-integrate IMU factors whose bias estimate moved far from their linearisation
        (2e-3 rad/s, 5e-2 m/s^2), the farthest first, at most ``repropagations_per_frame``
        of them: the first-order bias correction of the others holds until a later frame."""
        moved = []
        for k, pre in enumerate(self._imu_factors):
            st = self._states[k]
            dev = max(np.linalg.norm(st.bg - pre.bg) / 2e-3, np.linalg.norm(st.ba - pre.ba) / 5e-2)
            if dev > 1.0:
                moved.append((-dev, k))
        for _, k in sorted(moved)[: self.config.repropagations_per_frame]:
            st = self._states[k]
            self._imu_factors[k].repropagate(st.bg, st.ba)
            self._imu_version += 1

    def _marginalize(self) -> None:
        graph, fids = self._graph()  # the window's graph as its last solve had it (cached)
        prior, gone = marginalize_oldest(graph, self.config.huber)
        self._history[self._keys[0]] = (self._states[0].t, self._states[0].T_W_B)
        self._prior = prior
        for li in np.flatnonzero(gone).tolist():
            self._landmarks.pop(fids[li], None)
        old = self._keys[0]
        self._rejected.pop(old, None)
        self._keys.pop(0)
        self._states.pop(0)
        self._features.pop(0)
        self._imu_factors.pop(0)
        self._structure += 1  # the graph above was built (and cached) before these changes


def _plausible(state: KeyframeState, max_speed: float) -> bool:
    arrays = (state.R, state.p, state.v, state.bg, state.ba)
    return all(np.all(np.isfinite(a)) for a in arrays) and float(np.linalg.norm(state.v)) < max_speed


__all__ = ["SlidingWindow", "hessian_diagnostics"]
