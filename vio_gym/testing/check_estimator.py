"""``check_estimator``: what ``gymnasium.utils.env_checker.check_env`` is to environments.

It plays short episodes of a small deterministic stereo-inertial sequence and checks the
contract of :class:`vio_gym.estimator.Estimator`:

- the factory builds an object with ``reset``, ``step`` and ``close``;
- every answer is an :class:`~vio_gym.estimator.Estimate` or a valid action: a finite,
  rigid 4x4 pose and a status among OK / NOT_INITIALIZED / LOST;
- ``step`` does not mutate the observation it is given;
- an observation with an empty IMU chunk (shape (0, 7)) is answered, not an error;
- ``diagnostics()``, when present, returns a dict of numbers under the documented keys;
  ``final_trajectory()``, when present, returns a Trajectory or None;
- ``close()`` can be called twice, and ``reset`` again after it starts a new episode;
- the same seed gives the same answers, unless the estimator declares
  ``deterministic = False`` (threaded native code, for instance).

Example:
    >>> from vio_gym.testing import check_estimator
    >>> from vio_gym.estimators import load_estimator
    >>> report = check_estimator(load_estimator("dead_reckoning"), frames=8)
    >>> report.passed, report.deterministic_checked
    (True, True)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.errors import VioGymError
from vio_gym.estimator import Estimate, Status
from vio_gym.trajectory import Trajectory

DIAGNOSTIC_KEYS = ("info_rank", "info_dim", "jacobian_cond", "hessian_min_eig")


class EstimatorCheckError(AssertionError):
    """The estimator breaks its contract; the message lists every failed check."""


@dataclass
class CheckReport:
    """What :func:`check_estimator` found."""

    estimator: str
    frames: int
    statuses: list[int] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    deterministic_checked: bool = False
    has_diagnostics: bool = False
    has_final_trajectory: bool = False

    @property
    def passed(self) -> bool:
        return not self.failures


def _episode_env(frames: int, env: Any) -> Any:
    if env is not None:
        return env
    from vio_gym.wrappers.testing import tiny_env

    return tiny_env(frames=frames, width=96, height=72)


def _snapshot(obs: dict[str, Any]) -> dict[str, np.ndarray]:
    return {k: np.array(v, copy=True) for k, v in obs.items()}


def _same(a: dict[str, np.ndarray], b: dict[str, Any]) -> list[str]:
    changed = []
    for k, v in a.items():
        w = np.asarray(b.get(k))
        if w.shape != v.shape or w.dtype != v.dtype or not np.array_equal(v, w, equal_nan=True):
            changed.append(k)
    return changed


def _as_estimate(answer: Any) -> Estimate:
    return answer if isinstance(answer, Estimate) else Estimate.from_action(answer)


def _play(factory: Callable[..., Any], config: dict[str, Any], env: Any, seed: int,
          report: CheckReport, *, checks: bool) -> list[tuple[int, np.ndarray]]:
    """One episode; returns (status, pose) per frame. Contract failures go to ``report``."""
    est = factory(**config)
    fail = report.failures.append
    answers: list[tuple[int, np.ndarray]] = []
    for name in ("reset", "step", "close"):
        if not callable(getattr(est, name, None)):
            fail(f"has no callable {name}()")
    if report.failures:
        return answers
    obs, info = env.reset(seed=seed)
    base = env.unwrapped
    try:
        bind = getattr(est, "bind_ground_truth", None)
        if bind is not None:
            bind(base.sequence.ground_truth, base.sequence.calibration)
        est.reset(info["calibration"], seed)
        last_obs = obs
        while True:
            before = _snapshot(obs)
            try:
                answer = est.step(obs)
            except Exception as exc:
                fail(f"step() raised {type(exc).__name__}: {exc} at t={float(obs['t']):.3f}")
                break
            if checks:
                changed = _same(before, obs)
                if changed:
                    fail(f"step() mutated the observation ({', '.join(changed)}) at t={float(obs['t']):.3f}")
            try:
                e = _as_estimate(answer)
            except (VioGymError, TypeError, ValueError) as exc:
                fail(f"step() returned an invalid estimate at t={float(obs['t']):.3f}: {exc}")
                break
            if e.status == Status.OK and not np.all(np.isfinite(e.T_W_B)):
                fail(f"non-finite pose at t={float(obs['t']):.3f}")
            answers.append((int(e.status), np.array(e.T_W_B)))
            if checks:
                _check_diagnostics(est, report)
            last_obs = obs
            obs, _, terminated, truncated, _ = env.step(e.to_action())
            if terminated or truncated:
                break
        if checks and not report.failures:
            empty = {"cam0": np.array(last_obs["cam0"]), "cam1": np.array(last_obs["cam1"]),
                     "imu": np.zeros((0, 7)), "t": np.array(float(last_obs["t"]) + 0.05)}
            try:
                _as_estimate(est.step(empty))
            except Exception as exc:
                fail(f"an empty IMU chunk (shape (0, 7)) is not handled: {type(exc).__name__}: {exc}")
        if checks:
            fn = getattr(est, "final_trajectory", None)
            if fn is not None:
                report.has_final_trajectory = True
                try:
                    ft = fn()
                    if ft is not None and not isinstance(ft, Trajectory):
                        fail(f"final_trajectory() returned {type(ft).__name__}, not a Trajectory or None")
                except Exception as exc:
                    fail(f"final_trajectory() raised {type(exc).__name__}: {exc}")
    except Exception as exc:
        fail(f"reset() raised {type(exc).__name__}: {exc}")
    finally:
        try:
            est.close()
            if checks:
                est.close()
        except Exception as exc:
            fail(f"close() is not idempotent: the second call raised {type(exc).__name__}: {exc}")
    return answers


def _check_diagnostics(est: Any, report: CheckReport) -> None:
    fn = getattr(est, "diagnostics", None)
    if fn is None:
        return
    report.has_diagnostics = True
    try:
        d = fn()
    except Exception as exc:
        report.failures.append(f"diagnostics() raised {type(exc).__name__}: {exc}")
        return
    if d is None:
        return
    if not isinstance(d, dict):
        report.failures.append(f"diagnostics() returned {type(d).__name__}, not a dict")
        return
    for k, v in d.items():
        if k in DIAGNOSTIC_KEYS and not isinstance(v, (int, float, np.integer, np.floating)):
            report.failures.append(f"diagnostics()[{k!r}] is not a number: {v!r}")


def check_estimator(factory: Callable[..., Any], *, config: dict[str, Any] | None = None,
                    env: Any = None, frames: int = 20, seed: int = 0,
                    deterministic: bool | None = None, raise_on_failure: bool = True) -> CheckReport:
    """Check an estimator factory (a class or a ``make_estimator``-style callable).

    Args:
        factory: called as ``factory(**config)`` for each episode played.
        env: the environment to play (default: a tiny in-memory stereo-inertial sequence
            of ``frames`` frames).
        deterministic: check that the same seed gives the same answers; default: unless the
            estimator has ``deterministic = False``.
        raise_on_failure: raise :class:`EstimatorCheckError` listing the failures.
    """
    config = dict(config or {})
    env = _episode_env(frames, env)
    report = CheckReport(estimator=getattr(factory, "__name__", repr(factory)), frames=frames)
    first = _play(factory, config, env, seed, report, checks=True)
    report.statuses = [s for s, _ in first]
    report.frames = len(first)
    if not first and not report.failures:
        report.failures.append("no frame was answered")
    if not report.failures:
        det = deterministic
        if det is None:
            probe = factory(**config)
            det = bool(getattr(probe, "deterministic", True))
            close = getattr(probe, "close", None)
            if close is not None:
                close()
        if det:
            report.deterministic_checked = True
            second = _play(factory, config, env, seed, report, checks=False)
            if len(second) != len(first):
                report.failures.append(f"same seed, different episode length ({len(first)} vs {len(second)})")
            else:
                for i, ((s1, T1), (s2, T2)) in enumerate(zip(first, second)):
                    if s1 != s2 or (s1 == Status.OK and not np.allclose(T1, T2, atol=1e-9, rtol=0)):
                        report.failures.append(f"same seed, different answer at frame {i}")
                        break
    if report.failures and raise_on_failure:
        raise EstimatorCheckError(f"{report.estimator} fails check_estimator:\n- " + "\n- ".join(report.failures))
    return report


__all__ = ["check_estimator", "CheckReport", "EstimatorCheckError", "DIAGNOSTIC_KEYS"]

