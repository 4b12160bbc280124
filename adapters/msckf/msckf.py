"""The stereo MSCKF estimator: propagate, track, augment, update, marginalise."""

from __future__ import annotations

from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController
from vio_gym_adapters.frontend import FrameFeatures, StereoTracker
from vio_gym_adapters.initialization import Initializer, InitialState
from vio_gym_adapters.msckf.config import MsckfConfig
from vio_gym_adapters.msckf.features import FeatureDatabase
from vio_gym_adapters.msckf.propagator import Propagator
from vio_gym_adapters.msckf.state import BA, BG, IMU_DIM, POS, THETA, VEL, State
from vio_gym_adapters.msckf.updater import FeatureUpdater, UpdateReport

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Status
from vio_gym.geometry import inv_T, make_T, so3_exp


class Msckf:
    """Stereo multi-state-constraint Kalman filter (OpenVINS / S-MSCKF line).

    Implements the :class:`vio_gym.estimator.Estimator` protocol. Every calibration value
    (intrinsics, distortion, ``T_B_C`` of both cameras, IMU noise densities, time offset)
    comes from the Calibration given to :meth:`reset`, so belief perturbations reach it;
    the extrinsics are not estimated online.

    Args:
        config: a :class:`MsckfConfig`, or keyword overrides of its fields.
    """

    #: Behaviour version: bumped whenever a change moves the numbers this estimator
    #: produces (``bench/sections.py`` records it; the staleness test compares).
    version = "4"

    def __init__(self, config: MsckfConfig | None = None, **overrides: Any) -> None:
        if config is not None and overrides:
            raise EstimatorError("give either a config or keyword options, not both", field="msckf")
        self.config = config or MsckfConfig.from_kwargs(**overrides)
        self._calibration: Calibration | None = None
        self.state: State | None = None
        self._diag: dict[str, float] = self._empty_diagnostics()

    # -- Estimator protocol ------------------------------------------------------------
    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        if not calibration.stereo:
            raise EstimatorError("msckf needs a stereo calibration", field="calibration.cameras")
        c = self.config
        self._calibration = calibration
        cams = calibration.cameras[:2]
        self._T_B_C0 = np.array(cams[0].T_B_C)
        self._offset = float(calibration.time_offset)
        self.tracker = StereoTracker(calibration, c.tracker)
        self.initializer = Initializer(calibration, c.initializer)
        self.propagator = Propagator(calibration.imu, fej=c.fej)
        self.updater = FeatureUpdater(
            [inv_T(cam.T_B_C) for cam in cams],
            [c.pixel_noise / cam.intrinsics[0] for cam in cams],
            chi2_multiplier=c.chi2_multiplier, max_reprojection_error=c.max_reprojection_error,
            min_depth=c.min_depth, max_depth=c.max_depth, iterations=c.triangulation_iterations,
            fej=c.fej,
        )
        self.features = FeatureDatabase()
        self.state: State | None = None
        self._imu = np.zeros((0, 7))
        self._frame = -1
        self._weak_frames = 0
        self._prev_feats: FrameFeatures | None = None
        self._last_ok: np.ndarray | None = None
        self._was_lost = False
        self._report = UpdateReport()
        self._diag: dict[str, float] = self._empty_diagnostics()

    def step(self, observation: dict) -> Estimate:
        if self._calibration is None:
            raise EstimatorError("step() before reset()", field="msckf")
        # small dense algebra: BLAS threads only add synchronisation cost (10x here)
        with _BLAS.limit(limits=self.config.blas_threads, user_api="blas"):
            return self._step(observation)

    def _step(self, observation: dict) -> Estimate:
        t_cam = float(np.asarray(observation["t"]))
        imu = np.asarray(observation["imu"], dtype=np.float64)
        self._buffer_imu(imu)
        if self.state is not None:
            self.propagate(t_cam + self._offset)
        feats = self.track(observation)
        return self.step_features(t_cam, imu, feats, buffered=True)

    def step_features(self, t_cam: float, imu: np.ndarray, feats: FrameFeatures, *,
                      buffered: bool = False) -> Estimate:
        """One filter step from features of any front-end (the simulation tests use it).

        ``imu`` are the rows since the previous frame; ``feats`` the frame's features.
        """
        if not buffered:
            with _BLAS.limit(limits=self.config.blas_threads, user_api="blas"):
                return self._step_features(t_cam, imu, feats, buffered)
        return self._step_features(t_cam, imu, feats, buffered)

    def _step_features(self, t_cam: float, imu: np.ndarray, feats: FrameFeatures, buffered: bool) -> Estimate:
        self._frame += 1
        if not buffered:
            self._buffer_imu(np.asarray(imu, dtype=np.float64))
        if self.state is None:
            return self._step_uninitialized(t_cam, imu, feats)
        self.propagate(t_cam + self._offset)  # no-op when step() already propagated
        self.augment()
        self.features.add(self._frame, feats)
        self._zero_velocity_update(feats)
        self.update_and_marginalize(feats)
        self._prev_feats = feats
        return self._estimate(feats)

    def initialize(self, init: InitialState) -> None:
        """Start the filter from a given state (at camera time ``init.t``), e.g. ground truth."""
        self.state = self._state_from(init, init.t + self._offset)
        self._weak_frames = 0

    def close(self) -> None:
        self.state = None

    def diagnostics(self) -> dict[str, float]:
        """Per-step diagnostics of the last feature update.

        - ``info_dim``: dimension of the error state (15 + 6 x clones);
        - ``info_rank``: numerical rank (relative tolerance 1e-8 on singular values) of the
          stacked, whitened, nullspace-projected update Jacobian, i.e. of the information
          the images brought; at most ``6 x clones - 4`` on nominal motion (global
          position and yaw are unobservable);
        - ``jacobian_cond``: condition number of the prior-whitened stacked system
          ``[P^-1/2; H]`` = sqrt(cond of the posterior information P^-1);
        - ``hessian_min_eig``: smallest eigenvalue of the posterior information P^-1
          (the filter's Hessian), = 1 / largest eigenvalue of P; it cannot be negative for
          a positive definite P, so a negative value flags a broken covariance.
        The last two use P without the newest clone, an exact copy of the IMU pose that
        makes P singular by construction (clone augmentation).
        Extra keys: ``features_used``, ``features_rejected``, ``tracked``, ``position_sigma``.
        NaN where no update happened.
        """
        return dict(self._diag)

    # -- the algorithm -----------------------------------------------------------------
    def propagate(self, t: float) -> None:
        """IMU propagation of the mean and covariance to the frame time."""
        self.propagator.propagate(self.state, self._imu, t)

    def track(self, observation: dict) -> FrameFeatures:
        """Front-end (on illumination-flattened images, ``illumination_sigma``) with the
        gyro rotation since the last clone as KLT prior."""
        R_prior = None
        s = self.state
        if s is not None and s.clones:
            R_B = s.clones[-1].R.T @ s.R  # current body in previous body
            R_BC = self._T_B_C0[:3, :3]
            R_prior = R_BC.T @ R_B @ R_BC
        return self.tracker.track(float(np.asarray(observation["t"])), observation["cam0"],
                                  observation["cam1"], R_prior)

    def augment(self) -> None:
        """Clone the current IMU pose into the window."""
        self.state.augment(self._frame)

    def update_and_marginalize(self, feats: FrameFeatures) -> None:
        """MSCKF update with lost features and with the tracks of the clone about to be
        marginalised (S-MSCKF), then drop the oldest clone when the window is full."""
        c, db, s = self.config, self.features, self.state
        use = db.lost(feats.ids)
        marg = len(s.clones) > c.max_clones
        oldest = s.clones[0].frame
        if marg:
            lost = set(use)
            use += [i for i in db.seen_in(oldest) if i not in lost]
        tracks = [db.track(i) for i in use if db.n_frames(i) >= c.min_track_length]
        for i in use:
            db.remove(i)
        self._report = self.updater.update(s, tracks)
        if marg:
            db.drop_frame(oldest)
            s.marginalize(0)
        self._diag = self._diagnostics(feats)

    def _zero_velocity_update(self, feats: FrameFeatures) -> None:
        """ZUPT when the images are still: a v = 0 pseudo-measurement (OpenVINS style)."""
        c, s, prev = self.config, self.state, self._prev_feats
        if not c.zupt or prev is None or len(feats) < c.min_tracked_features:
            return
        _, i0, i1 = np.intersect1d(prev.ids, feats.ids, return_indices=True)
        if len(i0) < c.min_tracked_features:
            return
        flow = np.median(np.linalg.norm(feats.uv0[i1] - prev.uv0[i0], axis=1))
        if flow > c.zupt_max_flow:
            return
        from filterpy.kalman import update

        n = s.dim
        H = np.zeros((3, n))
        H[:, VEL] = np.eye(3)
        dx, s.P = update(np.zeros(n), s.P, -s.v, np.eye(3) * c.zupt_velocity_sigma**2, H)
        s.symmetrize()
        s.correct(dx)

    # -- initialisation and health ----------------------------------------------------------
    def _step_uninitialized(self, t_cam: float, imu: np.ndarray, feats: FrameFeatures) -> Estimate:
        self.initializer.add_imu(imu)
        init = self.initializer.add_frame(t_cam, feats)
        if init is None:
            self._prev_feats = feats
            return Estimate.lost() if self._was_lost else Estimate.not_initialized()
        self.state = self._state_from(init, t_cam + self._offset)
        self.augment()
        self.features.clear()
        self.features.add(self._frame, feats)
        self._prev_feats = feats
        self._weak_frames = 0
        return self._estimate(feats)

    def _state_from(self, init: InitialState, t: float) -> State:
        c = self.config
        R, p = init.R_W_B, init.p_W_B
        if self._last_ok is not None:
            # re-initialisation after LOST: keep the last good position and heading
            yaw_last = _yaw(self._last_ok[:3, :3])
            R = so3_exp([0.0, 0.0, yaw_last - _yaw(R)]) @ R
            p = self._last_ok[:3, 3].copy()
        P = np.zeros((IMU_DIM, IMU_DIM))
        a = c.init_attitude_sigma**2
        # the attitude error is local (body frame): "roll/pitch uncertain, yaw is the gauge"
        # holds in W, so Sigma_B = R^T Sigma_W R
        P[THETA, THETA] = R.T @ np.diag([a, a, 1e-8]) @ R
        P[POS, POS] = np.eye(3) * 1e-8
        sv = c.init_velocity_sigma_static if init.static else c.init_velocity_sigma_moving
        P[VEL, VEL] = np.eye(3) * sv**2
        P[BG, BG] = np.eye(3) * c.init_gyro_bias_sigma**2
        P[BA, BA] = np.eye(3) * c.init_accel_bias_sigma**2
        return State(
            t=t, R=R.copy(), p=np.asarray(p, float).copy(), v=init.v_W_B.copy(),
            bg=init.bias_gyro.copy(), ba=init.bias_accel.copy(), P=P,
        )

    def _estimate(self, feats: FrameFeatures) -> Estimate:
        c, s = self.config, self.state
        self._weak_frames = self._weak_frames + 1 if len(feats) < c.min_tracked_features else 0
        sigma_p = float(np.sqrt(max(np.max(np.diag(s.P)[POS]), 0.0)))
        healthy = (
            self._weak_frames < c.lost_after_frames
            and np.all(np.isfinite(s.P))
            and np.all(np.isfinite(s.p)) and np.all(np.isfinite(s.R))
            and sigma_p < c.max_position_sigma
            and np.linalg.norm(s.v) < c.max_speed
        )
        if not healthy:
            self._lose()
            return Estimate.lost()
        T = make_T(s.R, s.p)
        self._last_ok = T
        self._was_lost = False
        return Estimate(T, Status.OK)

    def _lose(self) -> None:
        """Give up the state; the initialiser starts over (status LOST until it succeeds)."""
        self.state = None
        self._was_lost = True
        self.features.clear()
        self.initializer.reset()

    def _buffer_imu(self, rows: np.ndarray) -> None:
        if rows.size:
            self._imu = np.vstack([self._imu, rows])
        if self._imu.shape[0] > 400:
            self._imu = self._imu[-400:]

    def _empty_diagnostics(self) -> dict[str, float]:
        nan = float("nan")
        return {"info_rank": nan, "info_dim": nan, "jacobian_cond": nan, "hessian_min_eig": nan,
                "features_used": 0.0, "features_rejected": 0.0, "tracked": 0.0, "position_sigma": nan}

    def _diagnostics(self, feats: FrameFeatures) -> dict[str, float]:
        r, s = self._report, self.state
        d = self._empty_diagnostics()
        if r.n_accepted:
            d.update(info_rank=float(r.info_rank), info_dim=float(r.info_dim),
                     jacobian_cond=r.jacobian_cond, hessian_min_eig=r.hessian_min_eig)
        d.update(features_used=float(r.n_accepted), features_rejected=float(r.n_features - r.n_accepted),
                 tracked=float(len(feats)),
                 position_sigma=float(np.sqrt(max(np.max(np.diag(s.P)[POS]), 0.0))))
        return d


_BLAS = ThreadpoolController()


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))
