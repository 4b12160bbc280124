"""Dropped frames carry no answer: the agent is not asked, and nothing is recorded."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv
from test_env_support import register_tiny

from vio_gym.env import PaddedImu, unpad_imu
from vio_gym.env.vio_env import frame_dropped
from vio_gym.estimators import make_estimator
from vio_gym.run import run_episode
from vio_gym.wrappers import FrameDrop, ImuBias, perturb
from vio_gym.wrappers.testing import rollout, tiny_env, truth_action


@pytest.mark.parametrize("rate", [0.3, "30 %", 0.7])
def test_a_perfect_estimator_scores_no_error_at_any_drop_rate(rate):
    from vio_gym.env.factory import make_env

    env = perturb(make_env("synthetic/tunnel", duration=5.0), [{"name": "FrameDrop", "rate": rate}])
    result = run_episode(env, make_estimator("gt_replay"), seed=0)
    env.close()
    record = result.record
    n = len(env.unwrapped.frame_times)
    assert len(record.dropped) > 0.2 * n
    assert len(record) + len(record.dropped) == n  # every frame answered or dropped, once
    assert not set(record.frame_index.tolist()) & set(record.dropped.tolist())
    assert result.metrics["ate_rmse"] < 1e-9
    assert result.metrics["penalised_rmse"] < 1e-9
    assert not result.failed and result.metrics["coverage"] == 1.0
    assert np.nanmax(record.error_translation) < 1e-9  # the step error spans the gap exactly


def test_the_dropped_step_records_nothing_and_the_next_answer_spans_the_gap():
    env = tiny_env(frames=10)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(truth_action(env, obs["t"]))  # frame 0 answered, frame 1 shown
    obs, reward, term, trunc, info = env.step(frame_dropped())  # frame 1 never answered
    assert info["dropped"] is True and reward == 0.0 and not (term or trunc)
    assert float(obs["t"]) == pytest.approx(env.frame_times[2])
    obs, reward, *_ = env.step(truth_action(env, obs["t"]))  # frame 2
    record = env.record
    assert record.frame_index.tolist() == [0, 2] and record.dropped.tolist() == [1]
    assert reward == pytest.approx(0.0, abs=1e-12)  # motion 0 -> 2 is right
    assert record.error_translation[1] == pytest.approx(0.0, abs=1e-12)


def test_the_frame_drop_keeps_the_inner_perturbations_on_dropped_frames():
    # the bias inside FrameDrop reaches the IMU rows of dropped frames too
    base, _ = rollout(ImuBias(tiny_env(frames=80), magnitude=0.3, axis="x"), seed=2)
    dropped, _ = rollout(FrameDrop(ImuBias(tiny_env(frames=80), magnitude=0.3, axis="x"), rate=0.5), seed=2)
    assert len(dropped) < len(base)
    np.testing.assert_array_equal(np.concatenate([o["imu"] for o in dropped]),
                                  np.concatenate([o["imu"] for o in base]))


def test_frame_drop_inside_padded_imu_sizes_the_block_for_merged_frames():
    env = PaddedImu(FrameDrop(tiny_env(frames=200, width=16, height=12), rate=0.7))
    plain = PaddedImu(tiny_env(frames=200, width=16, height=12))
    assert env.max_n > 10 * plain.max_n
    obs, _ = env.reset(seed=1)
    rows = [unpad_imu(obs).copy()]
    done = False
    while not done:
        obs, _, term, trunc, _ = env.step(truth_action(env, obs["t"]))
        rows.append(unpad_imu(obs).copy())
        done = term or trunc
    every, _ = rollout(tiny_env(frames=200, width=16, height=12), seed=1)
    np.testing.assert_array_equal(np.concatenate(rows), np.concatenate([o["imu"] for o in every]))


def _padded_frame_drop(env_id):
    return lambda: PaddedImu(FrameDrop(gymnasium.make(env_id), rate=0.3))


def test_frame_drop_inside_padded_imu_works_in_an_async_vector_env():
    env_id = register_tiny()
    envs = AsyncVectorEnv([_padded_frame_drop(env_id) for _ in range(2)], shared_memory=True)
    single = PaddedImu(FrameDrop(gymnasium.make(env_id), rate=0.3))
    try:
        obs, _ = envs.reset(seed=[5, 5])
        ref, _ = single.reset(seed=5)
        action = {"pose": np.tile([0.0, 0, 0, 0, 0, 0, 1], (2, 1)), "status": np.ones(2, dtype=np.int64)}
        dropped = 0
        for _ in range(20):
            obs, _, term, trunc, info = envs.step(action)
            ref, _, rterm, rtrunc, rinfo = single.step({"pose": action["pose"][0], "status": 1})
            dropped += int(rinfo["frames_dropped"])
            for i in range(2):
                np.testing.assert_array_equal(unpad_imu({k: v[i] for k, v in obs.items()}), unpad_imu(ref))
                np.testing.assert_array_equal(obs["t"][i], ref["t"])
            if rterm or rtrunc:
                break
        assert dropped > 0
    finally:
        envs.close()
