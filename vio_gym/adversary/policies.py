"""Attackers for :class:`~vio_gym.adversary.AdversaryEnv`, and the static worst case.

All of them spend the same budget of the same environment, and are scored by the same
number: the episode's return (the error growth the reward sums, m) and whether the
estimator failed.

- :func:`random_policy`: a uniformly random level on every axis at every step (what the
  budget allows: the environment scales a too costly action down).
- :func:`greedy_policy`: a bandit: full level on one axis per step, first each axis
  once, then always the axis whose steps so far earned the most error per unit of budget.
- :func:`cross_entropy`: an optimiser of the open-loop schedule (a level per axis per
  step) by the cross-entropy method over whole episodes.
- :func:`static_worst`: the constant perturbation of the same budget (spread evenly
  over the whole run, from the first frame an action reaches, the second), all on one
  axis or shared equally, the
  worst of those: the level-by-level protocol's answer at that budget.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vio_gym.adversary.env import AdversaryEnv

Policy = Callable[[np.ndarray, dict[str, Any]], np.ndarray]


@dataclass
class Attack:
    """One played episode: its return (m), failure, budget spent and the schedule played."""

    policy: str
    total_reward: float
    failed: bool
    failure_time: float | None
    spent: float
    steps: int
    schedule: list[dict[str, Any]] = field(default_factory=list)
    episodes: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {"policy": self.policy, "total_reward": self.total_reward, "failed": self.failed,
                "failure_time": self.failure_time, "spent": self.spent, "steps": self.steps,
                "episodes": self.episodes, "schedule": self.schedule}


def play(env: AdversaryEnv, policy: Policy, *, seed: int = 0, name: str = "policy") -> Attack:
    """Play one episode of ``env`` with ``policy(observation, state) -> action``
    (``state`` is a dict the policy may keep things in; ``state["reward"]`` is the last reward)."""
    obs, info = env.reset(seed=seed)
    state: dict[str, Any] = {"step": 0, "reward": None, "frames": info["frames"]}
    total, steps = 0.0, 0
    while True:
        action = np.asarray(policy(obs, state), dtype=np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        state["reward"] = reward
        state["step"] += 1
        total += reward
        steps += 1
        if terminated or truncated:
            break
    failure = info.get("failure")
    return Attack(name, float(total), failure is not None,
                  None if failure is None else float(failure.get("time", np.nan)), float(info["spent"]), steps,
                  info.get("schedule", []))


def random_policy(env: AdversaryEnv, rng: int = 0) -> Policy:
    """Uniform levels in [0, 1] on every axis, every step."""
    gen = np.random.default_rng(rng)
    n = env.action_space.shape[0]
    return lambda obs, state: gen.uniform(0.0, 1.0, n)


def greedy_policy(env: AdversaryEnv) -> Policy:
    """Full level on one axis per step: each axis once, then the best earner so far."""
    n = env.action_space.shape[0]
    earned = np.zeros(n)
    tried = np.zeros(n)

    def policy(obs: np.ndarray, state: dict[str, Any]) -> np.ndarray:
        last = state.get("axis")
        if last is not None and state["reward"] is not None:
            earned[last] += state["reward"]
            tried[last] += 1
        axis = int(state["step"]) if state["step"] < n else int(np.argmax(earned / np.maximum(tried, 1)))
        state["axis"] = axis
        a = np.zeros(n)
        a[axis] = 1.0
        return a

    return policy


def open_loop(plan: np.ndarray) -> Policy:
    """The policy that plays ``plan[step]`` (zeros past its end)."""
    plan = np.asarray(plan, dtype=np.float64)

    def policy(obs: np.ndarray, state: dict[str, Any]) -> np.ndarray:
        k = int(state["step"])
        return plan[k] if k < plan.shape[0] else np.zeros(plan.shape[1])

    return policy


def cross_entropy(env: AdversaryEnv, *, iterations: int = 3, population: int = 8, elite: int = 2, rng: int = 0,
                  seed: int = 0) -> Attack:
    """The best open-loop schedule found by the cross-entropy method (``iterations`` x
    ``population`` episodes): a level per axis per step, drawn from independent normals
    clipped to [0, 1], refitted to the ``elite`` best returns each iteration."""
    gen = np.random.default_rng(rng)
    frames = env.reset(seed=seed)[1]["frames"]
    steps = -(-frames // env.hold)
    n = env.action_space.shape[0]
    mean = np.full((steps, n), 0.5)
    std = np.full((steps, n), 0.5)
    best: Attack | None = None
    played = 0
    for _ in range(iterations):
        plans = np.clip(mean + std * gen.standard_normal((population, steps, n)), 0.0, 1.0)
        scored = []
        for plan in plans:
            attack = play(env, open_loop(plan), seed=seed, name="cross_entropy")
            played += 1
            scored.append((attack.total_reward, attack, plan))
            if best is None or attack.total_reward > best.total_reward:
                best = attack
        scored.sort(key=lambda s: -s[0])
        top = np.array([p for _, _, p in scored[:elite]])
        mean = top.mean(axis=0)
        std = np.maximum(top.std(axis=0), 0.05)
    assert best is not None
    best.episodes = played
    return best


def static_worst(env: AdversaryEnv, *, seed: int = 0) -> tuple[Attack, list[Attack]]:
    """The worst constant perturbation of the budget: the budget spread evenly over every
    frame an action reaches (all but the first, which is out before the first action), on
    each axis alone and shared equally; ``(worst, all tried)``."""
    frames = env.reset(seed=seed)[1]["frames"] - 1  # an action reaches every frame but the first
    n = env.action_space.shape[0]
    level = min(env.budget / max(frames, 1), 1.0)  # per frame, summed over axes
    shares = [np.eye(n)[i] for i in range(n)] + ([np.full(n, 1.0 / n)] if n > 1 else [])
    tried = []
    for share in shares:
        a = np.minimum(share * level, 1.0)
        attack = play(env, lambda obs, state, a=a: a, seed=seed, name="static")
        tried.append(attack)
    worst = max(tried, key=lambda t: t.total_reward)
    return worst, tried
