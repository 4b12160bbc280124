"""An estimator whose failure boundary is known by construction, to test searches and tests.

:class:`ScriptedReplay` answers with the true pose (the ``gt_replay`` baseline) and loses
track when the calibration it is handed or the IMU data it receives is off by more than
given bounds. It judges only what it is given, like a real estimator: the believed
calibration against the true one, and the IMU samples against the ground-truth motion.
A search that recovers its bounds is therefore a search that works.

Example:
    >>> from vio_gym.search import Evaluator
    >>> ev = Evaluator("vio_gym.testing.scripted:ScriptedReplay", "synthetic/tunnel",
    ...                estimator_config={"max_rotation_deg": 0.7},
    ...                sequence_options={"duration": 2.0, "imu_noise": False, "imu_bias": False})
    >>> ev([{"name": "ExtrinsicRotationError", "angle": 0.6}]).passed
    True
    >>> ev([{"name": "ExtrinsicRotationError", "angle": 0.8}]).passed
    False
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Observation
from vio_gym.geometry import GRAVITY_W, inv_T, so3_log
from vio_gym.trajectory import Trajectory


class ScriptedReplay:
    """Ground-truth replay that loses track past known perturbation bounds.

    Belief bounds are checked at ``reset`` (the replay's ``tolerance``): past one, the
    estimator is LOST from ``trigger_time`` (default ``bias_window``) on. IMU bias bounds are checked once ``bias_window`` seconds of samples
    have arrived: the bias is measured as the mean difference between the samples and
    the specific force and angular rate of the ground truth (exact on a noise-free,
    bias-free sequence such as ``synthetic/tunnel`` with ``imu_noise=False,
    imu_bias=False``), and past a bound the estimator is LOST from that frame on.

    Args:
        max_rotation_deg: largest tolerated error of the believed ``R_IC`` (deg).
        max_translation_m: largest tolerated error of the believed ``t_IC`` (m).
        max_focal_ratio: largest tolerated ``|f_believed / f_true - 1|``.
        max_principal_point_px: largest tolerated principal-point error (px).
        max_accel_bias: largest tolerated accelerometer bias norm (m/s^2).
        max_gyro_bias: largest tolerated gyroscope bias norm (rad/s).
        bias_window: seconds of IMU data the bias is measured over.
        **replay: further options of the ``gt_replay`` baseline (noise, ``final``...).
    """

    def __init__(
        self,
        *,
        max_rotation_deg: float | None = None,
        max_translation_m: float | None = None,
        max_focal_ratio: float | None = None,
        max_principal_point_px: float | None = None,
        max_accel_bias: float | None = None,
        max_gyro_bias: float | None = None,
        bias_window: float = 0.5,
        **replay: Any,
    ) -> None:
        from vio_gym.estimators import make_estimator

        tolerance = {
            key: float(v) for key, v in (
                ("rotation_deg", max_rotation_deg), ("translation_m", max_translation_m),
                ("focal_ratio", max_focal_ratio), ("principal_point_px", max_principal_point_px),
            ) if v is not None
        }
        tolerance.update(replay.pop("tolerance", None) or {})
        if not bias_window > 0:
            raise EstimatorError(f"must be > 0, got {bias_window!r}", field="bias_window")
        replay.setdefault("trigger_time", bias_window)  # initialise, then lose track
        self.replay = make_estimator("gt_replay", tolerance=tolerance, **replay)
        self.max_accel_bias = None if max_accel_bias is None else float(max_accel_bias)
        self.max_gyro_bias = None if max_gyro_bias is None else float(max_gyro_bias)
        self.bias_window = float(bias_window)
        self._truth: Trajectory | None = None
        self._samples: list[np.ndarray] = []
        self._t0: float | None = None
        self._lost = False
        self.measured_bias: dict[str, float] = {}
        self.failure_cause: str | None = None

    def bind_ground_truth(self, ground_truth: Trajectory, calibration: Calibration) -> None:
        """Receive the truth (``T_W_G``) and the true calibration (the runner calls this)."""
        self._truth = ground_truth.transform(right=inv_T(calibration.T_B_G))
        self.replay.bind_ground_truth(ground_truth, calibration)

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        self.replay.reset(calibration, seed)
        self._samples, self._t0, self._lost = [], None, False
        self.measured_bias = {}
        self.failure_cause = self.replay.failure_cause

    def step(self, observation: Observation) -> Estimate:
        t = float(observation["t"])
        if self._t0 is None:
            self._t0 = t
        imu = np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7)
        if not self.measured_bias and (self.max_accel_bias is not None or self.max_gyro_bias is not None):
            self._samples.append(imu[imu[:, 0] >= self._t0 - 1e-9])
            if t - self._t0 >= self.bias_window - 1e-9:
                self._judge_bias(np.vstack(self._samples))
        estimate = self.replay.step(observation)
        return Estimate.lost() if self._lost else estimate

    def _judge_bias(self, rows: np.ndarray) -> None:
        if self._truth is None:
            raise EstimatorError("ScriptedReplay needs the ground truth (run it through run_episode)",
                                 field="ground_truth")
        if rows.shape[0] < 3:
            return
        self.measured_bias = measure_imu_bias(self._truth, rows)
        over = {}
        if self.max_accel_bias is not None and self.measured_bias["accel"] > self.max_accel_bias:
            over["accel"] = self.measured_bias["accel"]
        if self.max_gyro_bias is not None and self.measured_bias["gyro"] > self.max_gyro_bias:
            over["gyro"] = self.measured_bias["gyro"]
        if over:
            self._lost = True
            self.failure_cause = f"IMU bias beyond bounds: {over}"

    def final_trajectory(self) -> Trajectory | None:
        return self.replay.final_trajectory()

    def diagnostics(self) -> dict[str, float]:
        return {}

    def close(self) -> None:
        self.replay.close()


def measure_imu_bias(truth: Trajectory, rows: np.ndarray) -> dict[str, float]:
    """Norms of the constant accelerometer and gyroscope biases in IMU ``rows``.

    ``truth`` holds body poses ``T_W_B``; ``rows`` are ``[t, w, a]`` samples inside it.
    Accelerometer: the trapezoidal mean of ``R_WB(t) a(t)`` over the window equals
    ``(v(t1) - v(t0)) / (t1 - t0) - g + mean(R_WB) b_a``, solved for ``b_a``. Gyroscope:
    the mean sample rate minus the mean true rate (from the rotation between consecutive
    true attitudes).
    """
    h = 0.005  # central differences of the truth's positions (s)
    t = rows[:, 0]
    inside = (t >= truth.t[0] + h) & (t <= truth.t[-1] - h)
    rows, t = rows[inside], t[inside]
    if t.size < 3:
        return {"accel": 0.0, "gyro": 0.0}
    poses = truth.interpolate(t).T
    R = poses[:, :3, :3]
    span = t[-1] - t[0]
    w = np.diff(t)
    trap = np.zeros(t.size)  # trapezoid weights over [t0, t1]
    trap[:-1] += w / 2.0
    trap[1:] += w / 2.0
    trap /= span
    f_W = np.einsum("nij,nj->ni", R, rows[:, 4:7])
    mean_f = trap @ f_W
    p = truth.interpolate(np.array([t[0] - h, t[0] + h, t[-1] - h, t[-1] + h])).positions
    v0, v1 = (p[1] - p[0]) / (2 * h), (p[3] - p[2]) / (2 * h)
    expected = (v1 - v0) / span - np.asarray(GRAVITY_W)
    R_mean = np.einsum("n,nij->ij", trap, R)
    b_a = np.linalg.lstsq(R_mean, mean_f - expected, rcond=None)[0]
    rel = np.einsum("nji,njk->nik", R[:-1], R[1:])
    true_rate = np.array([so3_log(r) for r in rel]) / w[:, None]
    sample_rate = 0.5 * (rows[:-1, 1:4] + rows[1:, 1:4])
    b_g = (w @ (sample_rate - true_rate)) / span
    return {"accel": float(np.linalg.norm(b_a)), "gyro": float(np.linalg.norm(b_g))}

