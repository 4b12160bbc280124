"""vio_gym/Adversary-v0: the attacker as the agent, a scripted estimator inside."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

import vio_gym  # noqa: F401  (registers the ids)
from vio_gym.errors import VioGymError

SCRIPTED = "vio_gym.testing.scripted:ScriptedEvents"
QUIET = {"duration": 3.0, "imu_noise": False, "imu_bias": False}
CONFIG = {"max_accel_step": 0.25, "max_occlusion": 0.4}


def make(**kw):
    args = {"estimator": SCRIPTED, "estimator_config": CONFIG, "sequence_options": QUIET, "hold": 5,
            "budget": 40.0, "diagnostics": ("bias_step", "black_fraction")}
    args.update(kw)
    return gymnasium.make("vio_gym/Adversary-v0", **args)


def test_check_env_is_clean():
    from gymnasium.utils.env_checker import check_env

    env = make(observe_error=True, sequence_options={**QUIET, "duration": 1.5})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_budget_clips_and_is_spent_exactly():
    env = make()
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    spent = []
    clipped = []
    for _ in range(4):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
        spent.append(info["spent"])
        clipped.append(info["clipped"])
        assert reward >= 0.0
        if terminated or truncated:
            break
    # 2 axes x 5 frames = 10 per step at full level; 40 in all
    assert spent[:4] == [10.0, 20.0, 30.0, 40.0][:len(spent)]
    assert not any(clipped[:4])
    obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0], dtype=np.float32))
    assert info["clipped"] and info["spent"] == 40.0 and info["levels"] == [0.0, 0.0]
    assert obs[-2:].tolist() == [0.0, 0.0]  # the action in force
    env.close()


def test_partial_budget_is_scaled_down():
    env = make(budget=5.0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 0.5], dtype=np.float32))  # costs 7.5
    assert info["clipped"] and info["spent"] == pytest.approx(5.0)
    # every component scaled by 5 / 7.5; full levels 0.5 m/s^2 and 60 %
    assert info["levels"] == pytest.approx([0.5 * 2 / 3, 0.6 * 0.5 * 2 / 3])
    env.close()


@pytest.mark.slow
def test_occluder_burst_beyond_bound_fails_the_estimator_and_replays():
    """Full black occluder (60 %) for 2 s from ~0.3 s: the scripted estimator loses track
    after 1 s of it and the run fails (lost timeout 1 s); a small one does nothing."""
    env = make(budget=1000.0)
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        obs, r, terminated, truncated, info = env.step(np.array([0.0, 1.0], dtype=np.float32))
        total += r
        done = terminated or truncated
    assert terminated and info["failure"] is not None
    assert total > 0.0
    schedule = info["schedule"]
    assert schedule[1]["name"] == "Occlusion" and "steps" in schedule[1]
    # the attack played replays as an ordinary stack: the same failure
    from vio_gym.search import Evaluator

    ev = Evaluator(SCRIPTED, "synthetic/tunnel", estimator_config=CONFIG, sequence_options=QUIET)
    trial = ev(schedule, seed=0)
    assert trial.failed
    assert trial.failure_time == pytest.approx(info["failure"]["time"])

    env.reset(seed=0)
    done = False
    while not done:
        obs, r, terminated, truncated, info = env.step(np.array([0.0, 0.5], dtype=np.float32))  # 30 %
        done = terminated or truncated
    assert truncated and not terminated and info["failure"] is None
    env.close()


def test_bad_arguments_name_the_field():
    with pytest.raises(VioGymError) as e:
        make(hold=0)
    assert e.value.field == "hold"
    with pytest.raises(VioGymError) as e:
        make(budget=-1)
    assert e.value.field == "budget"
    env = make()
    env.reset(seed=0)
    with pytest.raises(VioGymError) as e:
        env.step(np.array([np.nan, 0.0]))
    assert e.value.field == "action"
    env.close()
