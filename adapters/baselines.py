"""Baseline agents: ground-truth replay (the harness's test instrument) and IMU dead reckoning.

Both may read the truth through the optional hook ``bind_ground_truth(ground_truth,
calibration)``, which :func:`vio_gym.run.run_episode` calls before ``reset`` with the
sequence's ground truth ``T_W_G`` and its *true* calibration. Real estimators do not
implement it; only instruments and baselines that are defined by the truth do.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from vio_gym_adapters.initialization import gravity_aligned_rotation, static_imu_estimate

from vio_gym.calibration import Calibration
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate, Observation, Status
from vio_gym.geometry import inv_T, make_T, rotation_angle, so3_exp
from vio_gym.trajectory import Trajectory

#: Keys of :func:`calibration_deviation` (and of GroundTruthReplay's ``tolerance``).
DEVIATION_KEYS = (
    "rotation_deg", "translation_m", "focal_ratio", "principal_point_px", "distortion",
    "time_offset_s", "imu_noise_log10",
)


def calibration_deviation(believed: Calibration, true: Calibration) -> dict[str, float]:
    """How far a believed calibration is from the true one, per kind of error.

    Returns maxima over cameras (and IMU parameters): ``rotation_deg`` (angle of
    ``T_B_C_true^-1 T_B_C_believed``), ``translation_m`` (its translation norm),
    ``focal_ratio`` (``|f_b / f_t - 1|``), ``principal_point_px``, ``distortion`` (largest
    coefficient difference; inf if the models differ), ``time_offset_s`` and
    ``imu_noise_log10`` (``|log10(sigma_b / sigma_t)|`` over the four noise values).
    """
    out = dict.fromkeys(DEVIATION_KEYS, 0.0)
    for cb, ct in zip(believed.cameras, true.cameras):
        D = inv_T(ct.T_B_C) @ cb.T_B_C
        out["rotation_deg"] = max(out["rotation_deg"], math.degrees(float(rotation_angle(D[:3, :3]))))
        out["translation_m"] = max(out["translation_m"], float(np.linalg.norm(D[:3, 3])))
        for i in (0, 1):
            out["focal_ratio"] = max(out["focal_ratio"], abs(cb.intrinsics[i] / ct.intrinsics[i] - 1.0))
        for i in (2, 3):
            out["principal_point_px"] = max(
                out["principal_point_px"], abs(cb.intrinsics[i] - ct.intrinsics[i])
            )
        if cb.distortion_model != ct.distortion_model:
            out["distortion"] = math.inf
        elif cb.distortion:
            out["distortion"] = max(
                out["distortion"],
                float(np.max(np.abs(np.subtract(cb.distortion, ct.distortion)))),
            )
    out["time_offset_s"] = abs(believed.time_offset - true.time_offset)
    for f in ("gyro_noise_density", "gyro_random_walk", "accel_noise_density", "accel_random_walk"):
        b, t = getattr(believed.imu, f), getattr(true.imu, f)
        if t > 0 and b > 0:
            out["imu_noise_log10"] = max(out["imu_noise_log10"], abs(math.log10(b / t)))
        elif t != b:
            out["imu_noise_log10"] = math.inf
    return out


def _resolve(fn: Callable[..., Any] | str | None) -> Callable[..., Any] | None:
    if fn is None or callable(fn):
        return fn
    module, _, attr = str(fn).partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        raise EstimatorError(f"cannot import predicate {fn!r} ({exc})", field="fail_if") from None


class _Truth:
    """Ground-truth body poses ``T_W_B = T_W_G T_B_G^-1`` at any time inside the GT span."""

    def __init__(self, gt: Trajectory, calibration: Calibration) -> None:
        if len(gt) < 2:
            raise EstimatorError("the ground truth has fewer than two poses", field="ground_truth")
        self.traj = gt.transform(right=inv_T(calibration.T_B_G))
        self.calibration = calibration

    def pose(self, t: float) -> np.ndarray | None:
        tt = self.traj.t
        if t < tt[0] - 1e-9 or t > tt[-1] + 1e-9:
            return None
        i = int(np.searchsorted(tt, t))
        if i < len(tt) and abs(tt[i] - t) < 1e-9:
            return self.traj.T[i].copy()
        if i > 0 and abs(tt[i - 1] - t) < 1e-9:
            return self.traj.T[i - 1].copy()
        i = min(max(i, 1), len(tt) - 1)
        return self.traj.select(np.array([i - 1, i])).interpolate(np.array([t])).T[0].copy()

    def velocity(self, t: float, h: float = 0.005) -> np.ndarray:
        tt = self.traj.t
        t0, t1 = max(t - h, tt[0]), min(t + h, tt[-1])
        p0, p1 = self.pose(t0), self.pose(t1)
        return (p1[:3, 3] - p0[:3, 3]) / (t1 - t0)


class _TruthSource:
    """Where a baseline gets the truth: the runner's hook, or a sequence named in the config."""

    def __init__(self, sequence: str | None, sequence_options: Mapping[str, Any] | None) -> None:
        self.sequence = sequence
        self.sequence_options = dict(sequence_options or {})
        self.truth: _Truth | None = None

    def bind(self, ground_truth: Trajectory, calibration: Calibration) -> None:
        self.truth = _Truth(ground_truth, calibration)

    def get(self, who: str) -> _Truth:
        if self.truth is None and self.sequence is not None:
            from vio_gym.data import open_sequence

            seq = open_sequence(self.sequence, **self.sequence_options)
            try:
                self.truth = _Truth(seq.ground_truth, seq.calibration)
            finally:
                seq.close()
        if self.truth is None:
            raise EstimatorError(
                f"{who} needs the ground truth: run it through vio_gym.run.run_episode "
                "(which calls bind_ground_truth) or pass sequence='dataset/name'",
                field="sequence",
            )
        return self.truth


class GroundTruthReplay:
    """Answers every frame with the true body pose: zero error, unless told otherwise.

    The harness's test instrument: noise, scripted failures and failure predicates make it
    behave like an estimator with a known outcome.

    Args:
        position_noise: std (m) of white noise added to each position.
        rotation_noise: std (rad) of white noise (rotation vector) applied to each attitude.
        init_time: report NOT_INITIALIZED for this long (s, from the first frame).
        failure_time: report LOST from this time on (s from the first frame), always.
        recover_time: report OK again from this time on (s from the first frame).
        raise_at: raise ``RuntimeError`` at this time (s from the first frame) — to test
            how the harness survives a crashing estimator.
        tolerance: ``{key: bound}`` over :data:`DEVIATION_KEYS`: if the calibration
            received at ``reset`` deviates from the truth by more than a bound (see
            :func:`calibration_deviation`), the replay is LOST from ``trigger_time``.
        params, param_bounds: free-form numbers (e.g. perturbation levels a search passes
            in) and bounds on their absolute values; any ``|params[k]| > param_bounds[k]``
            also makes it LOST from ``trigger_time``.
        fail_if: a callable (or ``"module:function"``)
            ``fail_if(believed, true, params) -> bool | float | None``: True = LOST from
            ``trigger_time``, a number = LOST from that time (s), False/None = no failure.
            A ``"module:function"`` string imports that module: from a scenario or the
            command line it needs ``--allow-import`` (:mod:`vio_gym.trust`).
        trigger_time: when a tolerance, bound or predicate triggers, LOST from this time
            (s from the first frame; default 0, the start).
        world: 4x4 pose ``T_W'_W`` of the truth's world in the replay's own world (the
            agent's world frame is its own; scoring is alignment-free or aligned).
        final: ``"none"`` (no re-optimised trajectory), ``"truth"`` (noise-free truth at
            the frames answered OK, as a re-optimising estimator would give) or
            ``"online"`` (the online poses again).
        sequence, sequence_options: open the truth from this sequence id instead of
            receiving it through ``bind_ground_truth``.
    """

    #: Behaviour version: bumped whenever a change moves the numbers this estimator
    #: produces (``bench/sections.py`` records it; the staleness test compares).
    version = "1"

    def __init__(
        self,
        *,
        position_noise: float = 0.0,
        rotation_noise: float = 0.0,
        init_time: float = 0.0,
        failure_time: float | None = None,
        recover_time: float | None = None,
        raise_at: float | None = None,
        tolerance: Mapping[str, float] | None = None,
        params: Mapping[str, float] | None = None,
        param_bounds: Mapping[str, float] | None = None,
        fail_if: Callable[..., Any] | str | None = None,
        trigger_time: float = 0.0,
        world: Any = None,
        final: str = "none",
        sequence: str | None = None,
        sequence_options: Mapping[str, Any] | None = None,
    ) -> None:
        for name, v in (("position_noise", position_noise), ("rotation_noise", rotation_noise),
                        ("init_time", init_time)):
            if not (math.isfinite(float(v)) and float(v) >= 0):
                raise EstimatorError(f"must be finite and >= 0, got {v!r}", field=name)
        unknown = set(tolerance or {}) - set(DEVIATION_KEYS)
        if unknown:
            raise EstimatorError(
                f"unknown tolerance key(s) {sorted(unknown)}; expected {list(DEVIATION_KEYS)}",
                field="tolerance",
            )
        if final not in ("none", "truth", "online"):
            raise EstimatorError(f"final must be 'none', 'truth' or 'online', got {final!r}", field="final")
        self.position_noise = float(position_noise)
        self.rotation_noise = float(rotation_noise)
        self.init_time = float(init_time)
        self.failure_time = None if failure_time is None else float(failure_time)
        self.recover_time = None if recover_time is None else float(recover_time)
        self.raise_at = None if raise_at is None else float(raise_at)
        self.tolerance = dict(tolerance or {})
        self.params = dict(params or {})
        self.param_bounds = dict(param_bounds or {})
        self.fail_if = _resolve(fail_if)
        self.trigger_time = float(trigger_time)
        self.world = np.eye(4) if world is None else np.asarray(world, dtype=np.float64)
        self.final = final
        self._source = _TruthSource(sequence, sequence_options)
        self._rng = np.random.default_rng()
        self._t0: float | None = None
        self._lost_from: float | None = None
        self.deviation: dict[str, float] = {}
        self.failure_cause: str | None = None
        self._final_t: list[float] = []
        self._final_T: list[np.ndarray] = []
        self._online_T: list[np.ndarray] = []

    # -- the optional truth hook ------------------------------------------------------
    def bind_ground_truth(self, ground_truth: Trajectory, calibration: Calibration) -> None:
        """Receive the true trajectory ``T_W_G`` and the true calibration."""
        self._source.bind(ground_truth, calibration)

    # -- the estimator protocol --------------------------------------------------------
    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        truth = self._source.get("gt_replay")
        self._rng = np.random.default_rng(seed)
        self._t0 = None
        self._final_t, self._final_T, self._online_T = [], [], []
        self._lost_from, self.failure_cause = self.failure_time, None
        scripted = self.trigger_time
        self.deviation = calibration_deviation(calibration, truth.calibration)
        over = {k: self.deviation[k] for k, b in self.tolerance.items() if self.deviation[k] > b}
        over_p = {k: v for k, v in self.params.items()
                  if k in self.param_bounds and abs(v) > self.param_bounds[k]}
        verdict = None if self.fail_if is None else self.fail_if(calibration, truth.calibration, self.params)
        if over:
            self._lost_from, self.failure_cause = scripted, f"calibration beyond tolerance: {over}"
        elif over_p:
            self._lost_from, self.failure_cause = scripted, f"parameters beyond bounds: {over_p}"
        elif verdict is True:
            self._lost_from, self.failure_cause = scripted, "fail_if returned True"
        elif verdict is not None and verdict is not False:
            self._lost_from, self.failure_cause = float(verdict), f"fail_if returned {float(verdict)}"
        if self.failure_time is not None and self._lost_from is not None:
            self._lost_from = min(self._lost_from, self.failure_time)
        if self.failure_cause is None and self.failure_time is not None:
            self.failure_cause = f"scripted failure at {self.failure_time:g} s"

    def step(self, observation: Observation) -> Estimate:
        t = float(observation["t"])
        if self._t0 is None:
            self._t0 = t
        rel = t - self._t0
        if self.raise_at is not None and rel >= self.raise_at - 1e-9:
            raise RuntimeError(f"scripted estimator crash at t={t:.3f} s")
        if rel < self.init_time - 1e-9:
            return Estimate.not_initialized()
        if (self._lost_from is not None and rel >= self._lost_from - 1e-9
                and (self.recover_time is None or rel < self.recover_time - 1e-9)):
            return Estimate.lost()
        T = self._source.get("gt_replay").pose(t)
        if T is None:  # outside the ground truth
            return Estimate.lost()
        T_true = self.world @ T
        T = T_true
        if self.position_noise or self.rotation_noise:
            T = T_true.copy()
            T[:3, 3] += self._rng.normal(0.0, self.position_noise, 3) if self.position_noise else 0.0
            if self.rotation_noise:
                T[:3, :3] = T[:3, :3] @ so3_exp(self._rng.normal(0.0, self.rotation_noise, 3))
        self._final_t.append(t)
        self._final_T.append(T_true)
        self._online_T.append(T)
        return Estimate(T, Status.OK)

    def final_trajectory(self) -> Trajectory | None:
        if self.final == "none" or not self._final_t:
            return None
        return Trajectory(np.array(self._final_t), np.array(self._final_T if self.final == "truth" else self._online_T))

    def diagnostics(self) -> dict[str, float]:
        return {}

    def close(self) -> None:
        pass


class DeadReckoning:
    """IMU-only odometry: integrates the mean state with :mod:`vio_gym.imu`, no vision.

    Its drift shows what the camera contributes: the honest IMU-only floor. When the rig
    stands still at the start (``static_start``), the first ``static_window`` seconds are
    a standstill calibration, as any strapdown system does before it moves: the gyro bias
    is the mean rate, gravity (the attitude's roll and pitch) the mean specific force,
    and the accelerometer bias along gravity ``|f| - GRAVITY_MAGNITUDE`` (its horizontal
    part is indistinguishable from a tilt and is absorbed by the levelled attitude); the
    estimator reports NOT_INITIALIZED meanwhile and starts at the window's end at rest.
    Without a standstill it starts at the first frame with the biases given (default
    zero). ``dead_reckoning_raw`` is the variant that never calibrates.

    Args:
        init: ``"truth"`` — position, yaw (and, without a standstill, attitude and
            velocity) from the truth (needs it: ``bind_ground_truth`` or ``sequence=``);
            whether the start is a standstill is read from the truth (it moves less than
            ``static_max_motion`` metres and 0.2 degrees over the window). ``"rest"`` —
            assume the rig starts at rest, at the origin with zero yaw, level from the
            accelerometer.
        method: integration scheme of :func:`vio_gym.imu.integrate` (``rk4``, ``midpoint``,
            ``euler``).
        bias_gyro, bias_accel: constant biases (3,) subtracted from the samples (used
            instead of the standstill's estimates when given).
        static_start: calibrate on a standstill at the start (above).
        static_window: seconds of standstill used [s].
        static_max_motion: the truth's largest displacement over the window for a
            standstill [m].
        sequence, sequence_options: where to read the truth for ``init="truth"`` when not
            bound by the runner.
    """

    #: Behaviour version (see GroundTruthReplay): 2 = standstill calibration.
    version = "2"

    def __init__(
        self,
        *,
        init: str = "truth",
        method: str = "rk4",
        bias_gyro: Any = None,
        bias_accel: Any = None,
        static_start: bool = True,
        static_window: float = 1.0,
        static_max_motion: float = 0.005,
        sequence: str | None = None,
        sequence_options: Mapping[str, Any] | None = None,
    ) -> None:
        if init not in ("truth", "rest"):
            raise EstimatorError(f"init must be 'truth' or 'rest', got {init!r}", field="init")
        from vio_gym.imu import METHODS

        if method not in METHODS:
            raise EstimatorError(f"unknown method {method!r}; expected one of {METHODS}", field="method")
        if not (math.isfinite(float(static_window)) and float(static_window) > 0):
            raise EstimatorError(f"must be positive, got {static_window!r}", field="static_window")
        self.init = init
        self.method = method
        self.bias_gyro = None if bias_gyro is None else np.asarray(bias_gyro, dtype=np.float64).reshape(3)
        self.bias_accel = None if bias_accel is None else np.asarray(bias_accel, dtype=np.float64).reshape(3)
        self.static_start = bool(static_start)
        self.static_window = float(static_window)
        self.static_max_motion = float(static_max_motion)
        self._source = _TruthSource(sequence, sequence_options)
        self._state = None
        self._history = np.zeros((0, 7))
        self._biases: tuple[np.ndarray | None, np.ndarray | None] = (self.bias_gyro, self.bias_accel)
        self._t0: float | None = None
        self._calibrating = False
        self._window: list[np.ndarray] = []
        #: what the standstill calibration found (None until it ran, or without one)
        self.standstill: dict[str, Any] | None = None

    def bind_ground_truth(self, ground_truth: Trajectory, calibration: Calibration) -> None:
        """Receive the truth (used for ``init="truth"`` only)."""
        self._source.bind(ground_truth, calibration)

    def reset(self, calibration: Calibration, seed: int | None = None) -> None:
        if self.init == "truth":
            self._source.get("dead_reckoning")
        self._state = None
        self._history = np.zeros((0, 7))
        self._biases = (self.bias_gyro, self.bias_accel)
        self._t0 = None
        self._calibrating = False
        self._window = []
        self.standstill = None

    # -- the start -------------------------------------------------------------------
    def _truth_still(self, t0: float) -> bool:
        """Does the truth stand still over ``[t0, t0 + static_window]``?"""
        truth = self._source.get("dead_reckoning")
        T0, T1 = truth.pose(t0), truth.pose(t0 + self.static_window)
        if T0 is None or T1 is None:
            return False
        tt = truth.traj.t
        inside = truth.traj.T[(tt >= t0) & (tt <= t0 + self.static_window)]
        poses = np.concatenate([T0[None], inside, T1[None]])
        moved = np.max(np.linalg.norm(poses[:, :3, 3] - T0[:3, 3], axis=1))
        turned = max(math.degrees(float(rotation_angle(T0[:3, :3].T @ T[:3, :3]))) for T in poses)
        return moved <= self.static_max_motion and turned <= 0.2

    def _start_moving(self, t: float, imu: np.ndarray):
        """The state at the first frame without a standstill calibration."""
        from vio_gym.imu import ImuState

        if self.init == "truth":
            truth = self._source.get("dead_reckoning")
            T = truth.pose(t)
            if T is None:
                raise EstimatorError(f"no ground truth at the first frame t={t:.3f} s", field="init")
            return ImuState.from_pose(t, T, truth.velocity(t))
        if imu.shape[0] == 0:
            return None  # wait for samples to level the rig
        a = imu[:, 4:7].mean(axis=0)
        if self.bias_accel is not None:
            a = a - self.bias_accel
        return ImuState(t, gravity_aligned_rotation(-a), np.zeros(3), np.zeros(3))

    def _start_still(self, t: float):
        """The state at the end of the standstill window, calibrated on it (or None when
        the IMU was not still after all)."""
        from vio_gym.imu import ImuState

        rows = np.vstack(self._window) if self._window else np.zeros((0, 7))
        rows = rows[rows[:, 0] >= self._t0 - 1e-9]
        # the truth says the rig stands: the IMU may vibrate (rotors); from rest: it must be still
        accel_std, gyro_std = (2.0, 0.3) if self.init == "truth" else (0.15, 0.02)
        est = static_imu_estimate(rows, accel_std, gyro_std)
        if est is None:
            return None
        bg = est.bias_gyro if self.bias_gyro is None else self.bias_gyro
        ba = est.bias_accel_along_gravity if self.bias_accel is None else self.bias_accel
        R = gravity_aligned_rotation(-(est.gravity_B - ba))
        p = np.zeros(3)
        if self.init == "truth":
            T = self._source.get("dead_reckoning").pose(t)
            yaw = math.atan2(T[1, 0], T[0, 0]) - math.atan2(R[1, 0], R[0, 0])
            R = so3_exp([0.0, 0.0, yaw]) @ R
            p = T[:3, 3].copy()
        self._biases = (bg, ba)
        self.standstill = {"t": t, "samples": est.samples, "bias_gyro": bg.tolist(),
                           "bias_accel": ba.tolist(), "gravity_B": est.gravity_B.tolist()}
        return ImuState(t, R, p, np.zeros(3))

    def step(self, observation: Observation) -> Estimate:
        from vio_gym.imu import integrate

        t = float(observation["t"])
        imu = np.asarray(observation["imu"], dtype=np.float64).reshape(-1, 7)
        if self._state is None:
            if self._t0 is None:
                self._t0 = t
                self._calibrating = self.static_start and (self.init == "rest" or self._truth_still(t))
            if self._calibrating:
                self._window.append(imu)
                if t - self._t0 < self.static_window - 1e-9:
                    return Estimate.not_initialized()
                self._state = self._start_still(t)
                self._calibrating = False
                if self._state is not None:
                    self._history = imu[-2:].copy()
                    return Estimate(self._state.T)
            self._state = self._start_moving(t, imu)
            self._history = imu[-2:].copy()
            return Estimate.not_initialized() if self._state is None else Estimate(self._state.T)
        rows = np.vstack([self._history, imu]) if imu.shape[0] else self._history
        if rows.shape[0] == 0:
            return Estimate(self._state.T)
        bg, ba = self._biases
        self._state = integrate(self._state, rows, t_end=t, bias_gyro=bg, bias_accel=ba, method=self.method)
        self._history = rows[-2:].copy()
        return Estimate(make_T(self._state.R, self._state.p))

    def close(self) -> None:
        pass


class RawDeadReckoning(DeadReckoning):
    """:class:`DeadReckoning` that never calibrates on a standstill (``dead_reckoning_raw``):
    integrates the samples as they come, minus the biases given (default none)."""

    #: Behaviour version: the integrator ``dead_reckoning`` was before version 2.
    version = "1"

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("static_start", False)
        super().__init__(**kwargs)
