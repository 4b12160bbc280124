"""``vio_gym/Adversary-v0``: the attacker as the agent, an estimator inside.

:class:`AdversaryEnv` plays a sequence with an estimator inside (any estimator by name,
as :func:`vio_gym.estimators.make_estimator` builds it, or ``module:Class``). The agent
chooses the perturbation: every step its action sets the level of each perturbation it
drives -- the *axes*, each a :class:`~vio_gym.search.Dimension` whose bound on the far
side of its identity is the full level -- for the next ``hold`` camera frames, under a
budget. Each axis is one perturbation wrapper carrying a
:class:`~vio_gym.wrappers.schedule.LiveSchedule`; the action is its factor.

Action: ``Box(0, 1, (n_axes,))``, the fraction of each axis's full level.

Budget: ``budget`` full-level frames in all (the sum over attacked frames of the
action's components: 40 is one axis at its full level for 40 frames, or two at half
level for 40). An action costs ``sum(action)`` times the frames it reaches (``hold``,
fewer at the end of the data). One whose cost exceeds what is left is
scaled down, every component by the same factor, to spend exactly what is left
(``info["clipped"]``); once the budget is spent every action is zero.

Timing: the estimator's next frame was already produced when the action arrives (the
environment makes frame k+1 when it is handed the estimate of frame k), so an action
acts on the ``hold`` frames *after* the one the estimator is about to see, and IMU
samples from the first of them on: the attacker's decision takes a frame to reach the sensor.

Observation (``Box``, float32), what an attacker watching the robot could know:
``[status one-hot (OK, NOT_INITIALIZED, LOST) of the last frame, the estimator's
diagnostics named by diagnostics (signed log1p, 0 where missing or NaN), the budget
left (fraction), the mission time elapsed (fraction), the action in force]``, and with
``observe_error`` the error accumulated so far (m, see the reward; clipped to 1e9) as the last entry.

Reward: the growth of the estimator's error over the held frames: the sum, over them, of
the translation error of the estimated motion against the true motion between
consecutive frames (:class:`~vio_gym.env.VioEnv`'s alignment-free step error, m), and,
for a frame whose estimate is not OK, the drift ``penalty_rate * dt`` (0.025 m/s) the
paper's penalised RMSE charges -- minus the sum of the inner VioEnv's rewards; and when
the estimator fails, the same drift for the rest of the mission (``penalty_rate`` times
the time left), as the penalised RMSE charges it after a failure: a failure is worth
more the earlier it comes.

Termination: ``terminated`` when the estimator fails by the environment's failure rule
(lost too long, diverged, crashed); ``truncated`` at the end of the data. The last
``info`` holds ``episode_record``, ``failure`` and ``schedule``: the attack played, as
spec entries with ``steps`` schedules, which replay it as an ordinary stack.

Example:
    >>> import gymnasium, vio_gym
    >>> env = gymnasium.make("vio_gym/Adversary-v0", estimator="gt_replay", hold=5, budget=20,
    ...                      sequence_options={"duration": 1.0})
    >>> obs, info = env.reset(seed=0)
    >>> env.action_space.shape, obs.shape
    ((2,), (9,))
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from vio_gym.errors import VioGymError, check_number
from vio_gym.estimator import Estimate, Status

#: The axes driven by default: an accelerometer bias step of up to 0.5 m/s^2 and a
#: black occluder covering up to 60 % of the image.
DEFAULT_AXES = (
    "b_a=ImuBias.magnitude:0:0.5:0.01,sensor=accel",
    "occlusion=Occlusion.rate:0:0.6:0.01,style=black",
)
#: Diagnostics in the observation by default (msckf's names; missing keys read 0).
DEFAULT_DIAGNOSTICS = ("tracked", "features_used")
#: Bound of a diagnostic's entry in the observation (signed log1p of any finite float64).
DIAGNOSTIC_BOUND = 710.0
#: The accumulated error in the observation is clipped to this (m).
MAX_ERROR = 1e9
_STATUSES = (Status.OK, Status.NOT_INITIALIZED, Status.LOST)


def _signed_log(x: float) -> float:
    if not math.isfinite(x):
        return 0.0
    return math.copysign(math.log1p(abs(x)), x)


class AdversaryEnv(gymnasium.Env):
    """The attacker's environment (see the module docstring).

    Args:
        estimator: a registered estimator name, or ``module:Class`` (the estimator attacked).
        estimator_config: its keyword arguments.
        sequence: a sequence id or gymnasium id (``synthetic/tunnel``).
        sequence_options: its options (``duration``, ...).
        failure_rule: :class:`~vio_gym.env.VioEnv` keyword arguments (``lost_timeout``...).
        axes: the perturbations driven, as dimensions or their text forms
            (``[label=]Name.argument:low:high[:resolution][,key=value...]``); the full
            level of each is its bound on the side away from the identity (``high``
            unless ``high`` is the identity).
        hold: camera frames each action holds for.
        budget: full-level frames to spend in all (see the module docstring).
        diagnostics: names of the estimator's diagnostics put in the observation.
        observe_error: add the error accumulated so far to the observation.
        base: perturbations applied below the driven ones, all run long (a fixed background).
        penalty_rate: drift (m/s) charged per frame not tracked (the reward).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        estimator: str = "msckf",
        *,
        estimator_config: Mapping[str, Any] | None = None,
        sequence: str = "synthetic/tunnel",
        sequence_options: Mapping[str, Any] | None = None,
        failure_rule: Mapping[str, Any] | None = None,
        axes: Sequence[Any] = DEFAULT_AXES,
        hold: int = 10,
        budget: float = 100.0,
        diagnostics: Sequence[str] = DEFAULT_DIAGNOSTICS,
        observe_error: bool = False,
        base: Sequence[Mapping[str, Any]] = (),
        penalty_rate: float = 0.025,
    ) -> None:
        from vio_gym.search.space import as_dimensions

        if not isinstance(estimator, str) or not estimator:
            raise VioGymError(f"an estimator is named by a string, got {estimator!r}", field="estimator")
        if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or not 1 <= int(hold) <= 100_000:
            raise VioGymError(f"must be a whole number of frames >= 1, got {hold!r}", field="hold")
        self.budget = float(check_number(budget, "budget", low=0.0))
        self.penalty_rate = float(check_number(penalty_rate, "penalty_rate", low=0.0))
        self.hold = int(hold)
        self.dimensions = as_dimensions(list(axes))
        if not self.dimensions:
            raise VioGymError("the adversary needs at least one axis", field="axes")
        if not all(isinstance(k, str) for k in diagnostics):
            raise VioGymError(f"diagnostics are names, got {list(diagnostics)!r}", field="diagnostics")
        self.diagnostic_names = tuple(diagnostics)
        self.observe_error = bool(observe_error)
        self.estimator_name = estimator
        self.estimator_config = dict(estimator_config or {})
        self.sequence_id = sequence
        self.sequence_options = dict(sequence_options or {})
        self.failure_rule = dict(failure_rule or {})
        self.base_perturbations = [dict(p) for p in base]
        n = len(self.dimensions)
        self.action_space = gymnasium.spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
        size = 3 + len(self.diagnostic_names) + 2 + n + (1 if self.observe_error else 0)
        # diagnostics: signed log1p of a finite float64 lies within +-710
        low = np.full(size, -DIAGNOSTIC_BOUND, dtype=np.float32)
        high = np.full(size, DIAGNOSTIC_BOUND, dtype=np.float32)
        fractions = list(range(3)) + list(range(3 + len(self.diagnostic_names), 5 + len(self.diagnostic_names) + n))
        low[fractions], high[fractions] = 0.0, 1.0
        if self.observe_error:
            low[-1], high[-1] = 0.0, MAX_ERROR
        self.observation_space = gymnasium.spaces.Box(low, high, dtype=np.float32)
        self._env: gymnasium.Env | None = None
        self._driven: list[Any] = []
        self._estimator: Any = None
        self._obs: dict[str, Any] | None = None
        self._done = True
        self._spent = 0.0
        self._error = 0.0
        self._action = np.zeros(n)
        self._status = Status.NOT_INITIALIZED
        self._diag: dict[str, Any] = {}

    # -- building --------------------------------------------------------------------
    def full_levels(self) -> list[float]:
        """The level each axis's factor 1 applies (its bound away from the identity)."""
        return [d.high if d.high != d.identity else d.low for d in self.dimensions]

    def _build(self) -> None:
        from vio_gym.search.trials import _make_env
        from vio_gym.wrappers import perturb
        from vio_gym.wrappers.schedule import LiveSchedule

        inner = _make_env(self.sequence_id, self.sequence_options, self.failure_rule)
        if self.base_perturbations:
            inner = perturb(inner, self.base_perturbations)
        self._driven = []
        for d, level in zip(self.dimensions, self.full_levels()):
            inner = perturb(inner, [d.axis.entry(level)])
            inner.schedule = LiveSchedule(0.0)
            self._driven.append(inner)
        self._env = inner

    def _make_estimator(self) -> Any:
        from vio_gym.sweep.execute import make_run_estimator

        return make_run_estimator(self.estimator_name, dict(self.estimator_config))

    # -- gymnasium API ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise VioGymError(f"unknown reset option(s) {sorted(options)}", field="options")
        if self._env is None:
            self._build()
        if self._estimator is not None:
            self._estimator.close()
        for w in self._driven:
            w.schedule.reset(0.0)
        episode_seed = 0 if seed is None and self.np_random_seed is None else (
            seed if seed is not None else max(int(self.np_random_seed), 0))
        self._obs, info = self._env.reset(seed=episode_seed)
        base = self._env.unwrapped
        self._times = base.frame_times
        self._estimator = self._make_estimator()
        if callable(getattr(self._estimator, "play", None)):
            self._estimator.close()
            self._estimator = None
            raise VioGymError(f"estimator {self.estimator_name!r} reads a whole recording at once (play()): it "
                              "cannot be attacked frame by frame", field="estimator")
        bind = getattr(self._estimator, "bind_ground_truth", None)
        if bind is not None:
            bind(base.sequence.ground_truth, base.sequence.calibration)
        self._estimator.reset(info["calibration"], episode_seed)
        self._done = False
        self._spent = 0.0
        self._error = 0.0
        self._action = np.zeros(len(self.dimensions))
        self._status = Status.NOT_INITIALIZED
        self._diag = {}
        return self._observation(), {"budget": self.budget, "frames": int(self._times.size)}

    def step(self, action: Any):
        if self._done or self._env is None:
            raise VioGymError("the episode has ended; call reset() first", field="step")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise VioGymError(f"expected {self.action_space.shape[0]} finite levels, got {action!r}",
                              field="action")
        a = np.clip(a, 0.0, 1.0)
        left = max(self.budget - self._spent, 0.0)
        base = self._env.unwrapped
        frames = min(self.hold, self._times.size - 1 - base.frame_index)  # the frames it reaches
        if frames <= 0:
            a = a * 0.0  # nothing left to reach: the last frame is out already
        cost = float(a.sum()) * max(frames, 0)
        clipped = cost > left + 1e-9 * max(self.budget, 1.0)
        if clipped:
            a = a * (left / cost) if cost > 0 else a * 0.0
            cost = left
        elif cost > left:
            cost = left  # within rounding of what is left
        self._spent += cost
        self._action = a
        t0 = float(self._times[0])
        nxt = min(base.frame_index + 1, self._times.size - 1)
        for w, f in zip(self._driven, a):
            w.schedule.set(float(min(max(f, 0.0), 1.0)), from_time=max(float(self._times[nxt]) - t0, 0.0))
        reward = 0.0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(self.hold):
            est = self._answer()
            if est is None:  # the estimator crashed: its failure
                terminated = True
                info = {"episode_record": base.record,
                        "failure": None if base.record.failure is None else base.record.failure.to_dict()}
                break
            self._obs, r, terminated, truncated, info = self._env.step(est)
            reward -= float(r)
            if terminated or truncated:
                break
        if terminated:
            k = min(base.frame_index, self._times.size - 1)
            reward += self.penalty_rate * max(float(self._times[-1]) - float(self._times[k]), 0.0)
        self._error += reward
        self._done = terminated or truncated
        out = {"spent": self._spent, "budget_left": max(self.budget - self._spent, 0.0), "clipped": bool(clipped),
               "levels": [float(f) * lv for f, lv in zip(a, self.full_levels())], "error": self._error}
        if self._done:
            out.update({k: info[k] for k in ("episode_record", "failure") if k in info})
            out["schedule"] = self.schedule()
            self._estimator.close()
            self._estimator = None
        return self._observation(), float(reward), bool(terminated), bool(truncated), out

    def _answer(self) -> dict[str, Any] | None:
        """The estimator's action for the pending frame (None if it raised)."""
        from vio_gym.estimator import diagnostics_of

        try:
            est = self._estimator.step(self._obs)
            if not isinstance(est, Estimate):
                est = Estimate.from_action(est)
            diag = diagnostics_of(self._estimator)
        except Exception as exc:  # the estimator's failure, as run_episode records it
            self._env.unwrapped.fail("estimator_error", f"step: {type(exc).__name__}: {exc}")
            self._status = Status.LOST
            return None
        self._status = est.status
        self._diag = dict(diag or {})
        action = est.to_action()
        if diag is not None:
            action["diagnostics"] = diag
        return action

    def schedule(self) -> list[dict[str, Any]]:
        """The attack played so far, as spec entries (base first, then each axis with its
        ``steps`` schedule): ``perturb(env, schedule)`` replays it."""
        out = [dict(p) for p in self.base_perturbations]
        for d, level, w in zip(self.dimensions, self.full_levels(), self._driven):
            out.append({**d.axis.entry(level), **w.schedule.to_dict()})
        return out

    def _observation(self) -> np.ndarray:
        status = [1.0 if self._status == s else 0.0 for s in _STATUSES]
        diag = []
        for k in self.diagnostic_names:
            try:
                diag.append(_signed_log(float(self._diag.get(k, 0.0))))
            except (TypeError, ValueError):
                diag.append(0.0)
        left = 1.0 if self.budget == 0 else max(self.budget - self._spent, 0.0) / self.budget
        base = self._env.unwrapped if self._env is not None else None
        n = 1 if base is None else max(int(self._times.size) - 1, 1)
        elapsed = 0.0 if base is None else min(base.frame_index / n, 1.0)
        parts = status + diag + [left, elapsed] + [float(x) for x in self._action]
        if self.observe_error:
            parts.append(max(self._error, 0.0))
        return np.clip(np.array(parts, dtype=np.float32), self.observation_space.low, self.observation_space.high)

    def close(self) -> None:
        if self._estimator is not None:
            self._estimator.close()
            self._estimator = None
        if self._env is not None:
            self._env.close()
            self._env = None
