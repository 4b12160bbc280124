"""Typed configuration of the MSCKF, with its defaults in one place."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from vio_gym_adapters.frontend import TrackerConfig
from vio_gym_adapters.initialization import InitializerConfig

from vio_gym.errors import EstimatorError


@dataclass(frozen=True)
class MsckfConfig:
    """Settings of :class:`~vio_gym_adapters.msckf.Msckf` (units in brackets).

    Window and features:
        max_clones: camera clones kept in the sliding window (OpenVINS ``max_clones`` 11).
        min_track_length: clones a feature must be seen in before it updates the filter.
        max_features: features the front-end keeps (see :class:`TrackerConfig`).
        illumination_sigma: the front end tracks on images divided by their local mean,
            a Gaussian of this many pixels (``TrackerConfig.illumination_sigma``,
            :mod:`vio_gym_adapters.frontend.illumination`): a headlamp's light moves with
            the camera and biases KLT along the flow; 0 tracks the raw images.

    Measurement model:
        pixel_noise: believed standard deviation of a feature measurement [px]; divided by
            each camera's focal length from the calibration. KLT errors on the synthetic
            tunnel are correlated along a track (a track drifts: ``bench/bench_frontend.py``
            measures the error by track age), which the white-noise model cannot
            represent; 3 px is an inflation that gave the lowest ATE of 1, 2, 3 px when it
            was chosen.
        chi2_multiplier: a feature is rejected when its Mahalanobis distance exceeds this
            times the 95 % chi-square quantile of its dimension (OpenVINS ``chi2_multipler``).
        max_reprojection_error: triangulation is refused above this RMS error [px].
        min_depth, max_depth: accepted triangulated depths [m].
        triangulation_iterations: Gauss-Newton iterations of the triangulation.

    Initial uncertainty (1-sigma):
        init_attitude_sigma: roll/pitch [rad] (yaw and position are the gauge: ~0).
        init_velocity_sigma_static, init_velocity_sigma_moving: [m/s].
        init_gyro_bias_sigma [rad/s], init_accel_bias_sigma [m/s^2].

    Health (status LOST):
        min_tracked_features: fewer stereo-or-mono tracks than this for
            ``lost_after_frames`` consecutive frames is LOST.
        max_position_sigma: LOST when the position 1-sigma exceeds this [m].
        max_speed: LOST when the estimated speed exceeds this [m/s] (divergence).

    Zero-velocity update:
        zupt: apply a zero-velocity pseudo-measurement when the image is still and the IMU
            agrees (OpenVINS ``try_zupt``).
        zupt_max_flow: median feature motion below which the image counts as still [px].
        zupt_velocity_sigma: [m/s] noise of the zero-velocity measurement.

    Consistency:
        fej: first-estimate Jacobians in propagation and update (OpenVINS ``do_fej``),
            so the unobservable yaw and position gain no information and the covariance
            stays consistent over long runs.

    Compute:
        blas_threads: BLAS threads while the filter steps (the matrices are small: more
            threads only add synchronisation; one core is the benchmark's setting).
    """

    max_clones: int = 11
    min_track_length: int = 3
    max_features: int = 150
    illumination_sigma: float = 20.0
    pixel_noise: float = 3.0
    chi2_multiplier: float = 1.0
    max_reprojection_error: float = 3.0
    min_depth: float = 0.2
    max_depth: float = 60.0
    triangulation_iterations: int = 4
    init_attitude_sigma: float = 0.01
    init_velocity_sigma_static: float = 0.01
    init_velocity_sigma_moving: float = 0.05
    init_gyro_bias_sigma: float = 0.005
    init_accel_bias_sigma: float = 0.05
    min_tracked_features: int = 10
    lost_after_frames: int = 5
    max_position_sigma: float = 10.0
    max_speed: float = 20.0
    zupt: bool = True
    zupt_max_flow: float = 0.3
    zupt_velocity_sigma: float = 0.005
    fej: bool = True
    blas_threads: int = 1
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    initializer: InitializerConfig = field(default_factory=InitializerConfig)

    def __post_init__(self) -> None:
        if self.max_clones < 3:
            raise EstimatorError(f"must be >= 3, got {self.max_clones}", field="msckf.max_clones")
        if not 2 <= self.min_track_length <= self.max_clones:
            raise EstimatorError(
                f"must be in [2, max_clones], got {self.min_track_length}", field="msckf.min_track_length"
            )
        if not self.illumination_sigma >= 0:
            raise EstimatorError(f"must be >= 0, got {self.illumination_sigma}", field="msckf.illumination_sigma")
        for name in ("pixel_noise", "chi2_multiplier", "max_reprojection_error", "zupt_velocity_sigma"):
            if not getattr(self, name) > 0:
                raise EstimatorError(f"must be positive, got {getattr(self, name)}", field=f"msckf.{name}")
        if (self.tracker.max_features, self.tracker.illumination_sigma) != (self.max_features, self.illumination_sigma):
            object.__setattr__(self, "tracker", dataclasses.replace(
                self.tracker, max_features=self.max_features, illumination_sigma=self.illumination_sigma))

    @classmethod
    def from_kwargs(cls, **kw: Any) -> MsckfConfig:
        """Build from keyword arguments (``make_estimator("msckf", max_clones=8)``)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(kw) - names
        if unknown:
            raise EstimatorError(f"unknown msckf option(s) {sorted(unknown)}", field="msckf")
        if isinstance(kw.get("tracker"), dict):
            kw["tracker"] = TrackerConfig(**kw["tracker"])
        if isinstance(kw.get("initializer"), dict):
            kw["initializer"] = InitializerConfig(**kw["initializer"])
        return cls(**kw)
