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



class ScriptedEvents(ScriptedReplay):
    """Ground-truth replay that loses track on known MID-RUN events, judged from its data.

    Like a real filter, it takes the accelerometer bias it finds while it initialises
    (the first ``init_time`` seconds of samples) as its initial bias estimate: a bias
    present from the start is absorbed. From then on, every frame it measures the bias
    over the last ``bias_window`` seconds of samples against the ground-truth motion
    (:func:`measure_imu_bias`); when that departs from the initial estimate by more than
    ``max_accel_step`` (m/s^2) -- a step of the bias mid-run -- it is LOST from that frame on.

    It also watches the images: the share of camera 0's pixels that are black (grey level
    0, what a ``style: black`` occluder leaves; the tunnel's own images have about 0.15 %)
    above ``max_occlusion`` for longer than ``max_occlusion_duration`` seconds makes it
    LOST from that frame on.

    The known failure boundary is therefore: an accelerometer bias step larger than
    ``max_accel_step`` with its onset after ``init_time`` (lasting long enough for the
    window's mean to pass the bound: at least ``bias_window * max_accel_step / level``;
    a bias present while it initialises that ends after ``init_time`` is a step too),
    or a black occluder above ``max_occlusion`` for longer than ``max_occlusion_duration``.
    Noise-free IMU data (``imu_noise=False, imu_bias=False`` on ``synthetic/tunnel``)
    makes the bias measurement exact.

    Args:
        max_accel_step: largest tolerated change of the accelerometer bias after
            initialisation (m/s^2); None: not watched.
        max_occlusion: largest tolerated black fraction of camera 0's image; None: not watched.
        max_occlusion_duration: seconds the black fraction may stay above ``max_occlusion``.
        init_time: seconds of IMU data the initial bias is measured over.
        bias_window: seconds of the sliding window of the bias measurement.
        **replay: options of :class:`ScriptedReplay` (its static bounds) and of ``gt_replay``.

    Example:
        >>> from vio_gym.search import Evaluator
        >>> ev = Evaluator("vio_gym.testing.scripted:ScriptedEvents", "synthetic/tunnel",
        ...                estimator_config={"max_accel_step": 0.25},
        ...                sequence_options={"duration": 3.0, "imu_noise": False, "imu_bias": False})
        >>> ev([{"name": "ImuBias", "sensor": "accel", "magnitude": 0.4}]).passed  # from the start
        True
    """

    def __init__(
        self,
        *,
        max_accel_step: float | None = None,
        max_occlusion: float | None = None,
        max_occlusion_duration: float = 1.0,
        init_time: float = 1.0,
        bias_window: float = 0.5,
        **replay: Any,
    ) -> None:
        from vio_gym.errors import check_number

        for key, value in (("max_accel_step", max_accel_step), ("max_occlusion", max_occlusion)):
            check_number(value, key, low=0.0, optional=True, error=EstimatorError)
        check_number(max_occlusion_duration, "max_occlusion_duration", low=0.0, error=EstimatorError)
        check_number(init_time, "init_time", low=0.0, low_open=True, error=EstimatorError)
        replay.setdefault("trigger_time", 0.0)  # the replay initialises at once; only events lose it
        super().__init__(bias_window=bias_window, **replay)
        self.max_accel_step = None if max_accel_step is None else float(max_accel_step)
        self.max_occlusion = None if max_occlusion is None else float(max_occlusion)
        self.max_occlusion_duration = float(max_occlusion_duration)
        self.init_time = float(init_time)
        self._rows: list[np.ndarray] = []
        self._initial_bias: np.ndarray | None = None
        self._occluded_since: float | None = None
        self._events_lost = False
        self.largest_step = 0.0
        self.largest_occlusion = 0.0

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        super().reset(calibration, seed)
        self._rows, self._initial_bias, self._occluded_since = [], None, None
        self._events_lost = False
        self.largest_step = 0.0
        self.largest_occlusion = 0.0

    def step(self, observation: Observation) -> Estimate:
        estimate = super().step(observation)
        t = float(observation["t"])
        if not self._events_lost:
            if self.max_accel_step is not None:
                self._watch_bias(observation, t)
            if self.max_occlusion is not None and not self._events_lost:
                self._watch_images(observation, t)
        return Estimate.lost() if self._events_lost else estimate

    def _lose(self, cause: str) -> None:
        self._events_lost = True
        self.failure_cause = cause

    def _watch_bias(self, observation: Observation, t: float) -> None:
        if self._truth is None:
            raise EstimatorError("ScriptedEvents needs the ground truth (run it through run_episode)",
                                 field="ground_truth")
        imu = np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7)
        self._rows.append(imu[imu[:, 0] >= self._t0 - 1e-9])
        rows = np.vstack(self._rows)
        if self._initial_bias is None:
            if t - self._t0 < self.init_time - 1e-9:
                return
            self._initial_bias = _accel_bias(self._truth, rows)
            self._rows = [rows[rows[:, 0] >= t - self.bias_window - 1e-9]]
            return
        rows = rows[rows[:, 0] >= t - self.bias_window - 1e-9]
        self._rows = [rows]
        if rows.shape[0] < 3 or rows[-1, 0] - rows[0, 0] < self.bias_window - 0.02:
            return
        step = float(np.linalg.norm(_accel_bias(self._truth, rows) - self._initial_bias))
        self.largest_step = max(self.largest_step, step)
        if step > self.max_accel_step:
            self._lose(f"accelerometer bias stepped by {step:.3f} m/s^2 at {t - self._t0:.2f} s "
                       f"(> {self.max_accel_step:g})")

    def _watch_images(self, observation: Observation, t: float) -> None:
        black = float(np.mean(np.asarray(observation["cam0"]) == 0))
        self.largest_occlusion = max(self.largest_occlusion, black)
        if black <= self.max_occlusion:
            self._occluded_since = None
            return
        if self._occluded_since is None:
            self._occluded_since = t
        if t - self._occluded_since > self.max_occlusion_duration + 1e-9:
            self._lose(f"{black:.0%} of the image black for {t - self._occluded_since:.2f} s "
                       f"(> {self.max_occlusion:.0%} for {self.max_occlusion_duration:g} s)")

    def diagnostics(self) -> dict[str, float]:
        return {"bias_step": self.largest_step, "black_fraction": self.largest_occlusion}


def _accel_bias(truth: Trajectory, rows: np.ndarray) -> np.ndarray:
    """The accelerometer bias vector of IMU ``rows`` (see :func:`measure_imu_bias`)."""
    h = 0.005
    t = rows[:, 0]
    inside = (t >= truth.t[0] + h) & (t <= truth.t[-1] - h)
    rows, t = rows[inside], t[inside]
    if t.size < 3:
        return np.zeros(3)
    R = _rotations_at(truth, t)
    span = t[-1] - t[0]
    w = np.diff(t)
    trap = np.zeros(t.size)
    trap[:-1] += w / 2.0
    trap[1:] += w / 2.0
    trap /= span
    mean_f = trap @ np.einsum("nij,nj->ni", R, rows[:, 4:7])
    ends = np.array([t[0] - h, t[0] + h, t[-1] - h, t[-1] + h])
    p = np.stack([np.interp(ends, truth.t, truth.positions[:, i]) for i in range(3)], axis=1)
    expected = ((p[3] - p[2]) - (p[1] - p[0])) / (2 * h) / span - np.asarray(GRAVITY_W)
    return np.linalg.lstsq(np.einsum("n,nij->ij", trap, R), mean_f - expected, rcond=None)[0]


def _rotations_at(truth: Trajectory, t: np.ndarray) -> np.ndarray:
    """``R_WB`` of ``truth`` at times ``t``: its own samples where ``t`` falls on them (the
    synthetic sequences sample the truth at the IMU's times), else interpolated."""
    k = np.clip(np.searchsorted(truth.t, t), 0, truth.t.size - 1)
    on = np.abs(truth.t[k] - t) <= 1e-9
    if on.all():
        return truth.T[k, :3, :3]
    return truth.interpolate(t).T[:, :3, :3]
