"""An estimator whose error is a known function of the perturbation levels.

:class:`AnalyticResponse` reads the levels of belief perturbations from the calibration
it is handed (against the true one the runner binds), evaluates an analytic function of
them, and returns a final trajectory whose ATE RMSE after SE(3) alignment *is* that
value, in metres. A sensitivity analysis run on it through the whole sweep machinery
(scenario, runs in their processes, store, metrics, analysis) must recover the
function's known indices: the Ishigami function's Sobol' indices, or the exact
elementary effects of a polynomial.

Why the RMSE is exact: the final trajectory is the true one (body poses at the frames
answered) with its positions scaled by 1 + s about their centroid. After SE(3)
alignment the best rotation is the identity (the scatter matrix is positive
semi-definite), so the residuals are s (p_k − p̄) and the RMSE is |s| R with R the RMS
distance of the true positions from their centroid: s = y / R gives RMSE y.

Example:
    >>> from vio_gym.testing.analytic import AnalyticResponse
    >>> est = AnalyticResponse(function="polynomial", coefficients=[1.0, 0.5, 0.25],
    ...                        inputs=[{"reading": "focal_scale", "range": [0.9, 1.1]},
    ...                                {"reading": "accel_noise_x", "range": [-2, 2]},
    ...                                {"reading": "gyro_noise_x", "range": [-2, 2]}])
    >>> round(est.evaluate([1.1, 0.0, -2.0]), 6)  # z = (1, 0, -1): 1 + 0 - 0.25 + offset 0.75
    0.015
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Observation
from vio_gym.trajectory import Trajectory


def _log10_ratio(believed: float, true: float) -> float:
    return math.log10(believed / true)


#: What the estimator can read off the believed calibration (cam0 and the IMU), the
#: level of the matching belief perturbation: ``focal_scale`` (FocalLengthError scale,
#: f_b / f_t), ``accel_noise_x`` and ``gyro_noise_x`` (ImuNoise x with target belief,
#: log10 of the believed over the true density), ``distortion_scale`` (DistortionError
#: scale, k1_b / k1_t).
READINGS = {
    "focal_scale": lambda b, t: b.cameras[0].intrinsics[0] / t.cameras[0].intrinsics[0],
    "accel_noise_x": lambda b, t: _log10_ratio(b.imu.accel_noise_density, t.imu.accel_noise_density),
    "gyro_noise_x": lambda b, t: _log10_ratio(b.imu.gyro_noise_density, t.imu.gyro_noise_density),
    "distortion_scale": lambda b, t: b.cameras[0].distortion[0] / t.cameras[0].distortion[0],
}

#: The functions, of z_i in [-1, 1] (polynomial) or x_i in [-pi, pi] (Ishigami), each
#: input mapped linearly from its range.
FUNCTIONS = ("ishigami", "polynomial")


class AnalyticResponse:
    """Ground-truth replay whose final ATE RMSE is ``scale * (f(levels) + offset)`` metres.

    Functions of the inputs' levels, each mapped linearly from its ``range``:

    - ``ishigami`` (three inputs, x_i in [-pi, pi]): f = sin x1 + a sin² x2 +
      b x3⁴ sin x1, coefficients ``[a, b]`` (default 7, 0.1); offset 1 + b pi⁴ (f ≥ −offset).
      Sobol' indices for uniform inputs: S1 = (0.3139, 0.4424, 0), ST = (0.5576, 0.4424,
      0.2437) at the defaults.
    - ``polynomial`` (three inputs, z_i in [-1, 1]): f = a z1² + b z1 z2 + c z3,
      coefficients ``[a, b, c]``; offset |b| + |c|.

    Args:
        function: one of :data:`FUNCTIONS`.
        inputs: three ``{reading, range: [low, high]}`` (readings: :data:`READINGS`), in
            the reading's unit (the perturbation's level).
        coefficients: the function's coefficients (see above).
        scale: metres of RMSE per unit of f.
        fail_above: if f(levels) + offset exceeds this, the estimator reports LOST from
            ``failure_time`` on (a run that fails by the failure rule).
        failure_time: seconds after the first frame when such a run loses track.
    """

    #: Behaviour version (bumped when the output for a given input changes).
    version = "1"

    def __init__(
        self,
        *,
        function: str = "ishigami",
        inputs: Sequence[Mapping[str, Any]] = (),
        coefficients: Sequence[float] | None = None,
        scale: float = 0.01,
        fail_above: float | None = None,
        failure_time: float = 0.3,
    ) -> None:
        from vio_gym.estimators import make_estimator

        if function not in FUNCTIONS:
            raise EstimatorError(f"must be one of {', '.join(FUNCTIONS)}, got {function!r}", field="function")
        if len(inputs) != 3:
            raise EstimatorError(f"needs three inputs, got {len(inputs)}", field="inputs")
        self.inputs: list[tuple[str, float, float]] = []
        for i, spec in enumerate(inputs):
            reading = spec.get("reading")
            if reading not in READINGS:
                raise EstimatorError(f"unknown reading {reading!r}; known: {', '.join(READINGS)}",
                                     field=f"inputs[{i}].reading")
            lo, hi = (float(v) for v in spec.get("range", ()))
            if not lo < hi:
                raise EstimatorError(f"low must be below high, got [{lo}, {hi}]", field=f"inputs[{i}].range")
            self.inputs.append((reading, lo, hi))
        default = [7.0, 0.1] if function == "ishigami" else [1.0, 1.0, 1.0]
        coef = [float(c) for c in (coefficients if coefficients is not None else default)]
        if len(coef) != len(default):
            raise EstimatorError(f"{function} takes {len(default)} coefficients, got {len(coef)}",
                                 field="coefficients")
        if not (math.isfinite(scale) and scale > 0):
            raise EstimatorError(f"must be finite and > 0, got {scale!r}", field="scale")
        self.function, self.coefficients, self.scale = function, coef, float(scale)
        self.fail_above = None if fail_above is None else float(fail_above)
        self.failure_time = float(failure_time)
        self.replay = make_estimator("gt_replay", final="truth")
        self.levels: list[float] = []
        self.value = math.nan
        self.failure_cause: str | None = None
        self._truth: Calibration | None = None

    def offset(self) -> float:
        """The constant that makes f + offset >= 0 over the inputs' ranges."""
        if self.function == "ishigami":
            return 1.0 + self.coefficients[1] * math.pi ** 4
        return abs(self.coefficients[1]) + abs(self.coefficients[2])

    def evaluate(self, levels: Sequence[float]) -> float:
        """RMSE (m) this estimator gives at perturbation ``levels`` (the inputs' units)."""
        u = [(float(v) - lo) / (hi - lo) for v, (_, lo, hi) in zip(levels, self.inputs)]
        if self.function == "ishigami":
            x1, x2, x3 = (-math.pi + 2.0 * math.pi * ui for ui in u)
            a, b = self.coefficients
            f = math.sin(x1) + a * math.sin(x2) ** 2 + b * x3 ** 4 * math.sin(x1)
        else:
            z1, z2, z3 = (2.0 * ui - 1.0 for ui in u)
            a, b, c = self.coefficients
            f = a * z1 * z1 + b * z1 * z2 + c * z3
        return self.scale * max(f + self.offset(), 0.0)

    def bind_ground_truth(self, ground_truth: Trajectory, calibration: Calibration) -> None:
        """Receive the truth ``T_W_G`` and the true calibration (the runner calls this)."""
        self._truth = calibration
        self.replay.bind_ground_truth(ground_truth, calibration)

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        if self._truth is None:
            raise EstimatorError("AnalyticResponse needs the true calibration (run it through run_episode)",
                                 field="ground_truth")
        self.levels = [float(READINGS[name](calibration, self._truth)) for name, _, _ in self.inputs]
        self.value = self.evaluate(self.levels)
        failing = self.fail_above is not None and self.value > self.fail_above * self.scale
        self.replay.failure_time = self.failure_time if failing else None
        self.replay.reset(calibration, seed)
        self.failure_cause = f"response {self.value:.6g} m above fail_above" if failing else None

    def step(self, observation: Observation) -> Estimate:
        return self.replay.step(observation)

    def final_trajectory(self) -> Trajectory | None:
        """The true poses at the frames answered, positions scaled about their centroid so
        that the SE(3)-aligned RMSE is :attr:`value`."""
        truth = self.replay.final_trajectory()
        if truth is None or len(truth) < 3:
            return truth
        p = truth.positions
        centre = p.mean(axis=0)
        radius = float(np.sqrt(np.mean(np.sum((p - centre) ** 2, axis=1))))
        if radius == 0.0:
            raise EstimatorError("the trajectory does not move: no scale error can be seen", field="trajectory")
        T = np.array(truth.T, copy=True)
        T[:, :3, 3] = centre + (1.0 + self.value / radius) * (p - centre)
        return Trajectory(truth.t, T)

    def diagnostics(self) -> dict[str, float]:
        return {}

    def close(self) -> None:
        self.replay.close()
