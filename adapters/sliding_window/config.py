"""Settings of the sliding-window optimiser, with their defaults in one place."""

from __future__ import annotations

from dataclasses import dataclass, field

from vio_gym_adapters.frontend import TrackerConfig
from vio_gym_adapters.initialization import InitializerConfig

from .solver import SolverOptions


@dataclass(frozen=True)
class SlidingWindowConfig:
    """Configuration of :class:`~vio_gym_adapters.sliding_window.SlidingWindow`.

    Window and keyframes:
        window_size: keyframes kept in the optimisation window (the oldest is
            marginalised when a new one would exceed it).
        keyframe_min_interval: no new keyframe sooner than this after the last (s).
        keyframe_max_interval: a new keyframe at least this often (s), so the IMU
            factors stay short and biases stay observable when standing still.
        keyframe_parallax: a new keyframe when the median feature displacement since the
            last keyframe exceeds this (px).
        keyframe_min_tracked: a new keyframe when fewer window landmarks than this are
            seen in the current frame.

    Measurements:
        pixel_sigma: reprojection noise (px); whitening uses fx, fy of the believed
            calibration.
        huber: Huber threshold on the whitened reprojection error (sigmas).
        outlier_gate: whitened error beyond which an observation is rejected after a
            window solve (sigmas; 3.03 is the 99 % chi-square bound of 2 dof).
        prediction_gate: before the frame's motion-only solve, observations farther than
            this (sigmas) from the IMU-predicted projection are set aside (structured
            outliers such as features on a moving occluder).
        min_depth, max_depth: accepted stereo triangulation depths (m).

    Solver:
        window_solver: LM settings of the window solve at each keyframe;
            ``max_iterations`` is the solve's whole budget.
        keyframe_iterations: LM iterations of the window solve on the keyframe's own
            frame; the rest of the budget runs ``followup_iterations`` per following
            frame, after the marginalisation (also moved to the next frame), so no frame
            pays for the whole solve (real time per frame, not only on average). Bootstrap
            keyframes are solved in full.
        followup_iterations: see ``keyframe_iterations``.
        repropagations_per_frame: IMU factors re-integrated per frame at most when the
            bias estimate moved far from their linearisation (farthest first).
        tracking_iterations: LM iterations of the motion-only solve on other frames.

    Initialisation and priors (the gauge prior on the first keyframe):
        initializer: settings of the shared initialiser
            (:class:`~vio_gym_adapters.initialization.InitializerConfig`).
        bootstrap_duration: after initialisation every frame is a keyframe for this long
            (s), so the window refines velocity, gravity direction and biases early.
        prior_position_sigma, prior_yaw_sigma: gauge of the world frame (m, rad).
        prior_tilt_sigma: roll/pitch from gravity (rad).
        prior_velocity_sigma_still, prior_velocity_sigma_moving: initial velocity from
            a standstill / a moving initialisation (m/s).
        prior_gyro_bias_sigma, prior_accel_bias_sigma: initial biases (rad/s, m/s^2).
            Large values make a "weak prior" (biases free to be estimated from data).

    Tracking health:
        min_tracked: fewer inlier landmarks than this in a frame is a visual failure.
        lost_after: visual failures for longer than this (s) report LOST; the shared
            initialiser then starts a new window, continuing position and yaw from the
            IMU-propagated state at the loss.
        max_speed: a non-finite state or one faster than this (m/s) is divergence:
            LOST, and the estimator initialises again.

    stereo_on_keyframes: once initialised, match a frame's features into cam1 only when
        it becomes a keyframe (the tracker's ``stereo=False`` / ``match_stereo``): the
        motion-only solve of other frames uses the left camera and the IMU, and the
        keyframes, which carry the window, keep both cameras. A frame whose left-only
        solve keeps fewer than ``keyframe_min_tracked`` inliers is matched and solved
        again with both cameras (an IMU believed far too precise otherwise holds the
        left-only solve at its wrong prediction). ``False`` matches every frame
        (version 3).
    single_thread: run linear algebra on one BLAS thread (the window's matrices are
        small; threaded BLAS is 10-40x slower on them on a loaded machine).
    tracker: front-end settings (:class:`~vio_gym_adapters.frontend.TrackerConfig`);
        150 features and a 15 px KLT window here (the shared default is 200 and 21 px):
        the window's own solves carry its accuracy, and the front end was half of its
        time per frame (``bench/RESULTS.md``, section ``sliding_window``).
    """

    window_size: int = 10
    keyframe_min_interval: float = 0.1
    keyframe_max_interval: float = 0.5
    keyframe_parallax: float = 20.0
    keyframe_min_tracked: int = 40

    pixel_sigma: float = 1.0
    huber: float = 1.5
    outlier_gate: float = 3.03
    prediction_gate: float = 30.0
    min_depth: float = 0.2
    max_depth: float = 40.0

    window_solver: SolverOptions = field(default_factory=lambda: SolverOptions(max_iterations=6))
    keyframe_iterations: int = 1
    followup_iterations: int = 1
    repropagations_per_frame: int = 2
    tracking_iterations: int = 2

    initializer: InitializerConfig = field(default_factory=InitializerConfig)
    bootstrap_duration: float = 0.3
    prior_position_sigma: float = 1e-3
    prior_yaw_sigma: float = 1e-3
    prior_tilt_sigma: float = 0.1
    prior_velocity_sigma_still: float = 0.05
    prior_velocity_sigma_moving: float = 0.5
    prior_gyro_bias_sigma: float = 0.01
    prior_accel_bias_sigma: float = 0.2

    min_tracked: int = 8
    lost_after: float = 0.5
    max_speed: float = 30.0

    stereo_on_keyframes: bool = True
    single_thread: bool = True
    tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(max_features=150, klt_window=15))
