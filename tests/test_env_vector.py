"""Vector environments: 4 copies in SyncVectorEnv and AsyncVectorEnv (shared memory)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv
from test_env_support import register_tiny, synthetic  # noqa: F401

from vio_gym.env import PaddedImu, unpad_imu
from vio_gym.estimator import Estimate

OPTS = {"duration": 3.0, "imu_noise": False, "imu_bias": False}


def _batched_identity(n):
    a = Estimate(np.eye(4)).to_action()
    return {"pose": np.tile(a["pose"], (n, 1)), "status": np.zeros(n, dtype=np.int64)}


def _padded(env_id, **kw):
    return lambda: PaddedImu(gymnasium.make(env_id, **kw))


def test_sync_vector_env_runs_four_copies():
    envs = SyncVectorEnv([lambda: gymnasium.make(register_tiny()) for _ in range(4)])
    obs, info = envs.reset(seed=[0, 1, 2, 3])
    assert obs["cam0"].shape == (4, 24, 32) and len(obs["imu"]) == 4
    for _ in range(3):
        obs, rew, term, trunc, info = envs.step(_batched_identity(4))
    assert rew.shape == (4,) and not term.any() and not trunc.any()
    np.testing.assert_array_equal(obs["t"], 0.15)
    envs.close()


def test_async_vector_env_with_shared_memory_runs_four_copies_of_the_padded_env():
    tiny = register_tiny()
    envs = AsyncVectorEnv([_padded(tiny) for _ in range(4)], shared_memory=True)
    obs, _ = envs.reset(seed=0)
    single = PaddedImu(gymnasium.make(tiny))
    ref, _ = single.reset(seed=0)
    assert obs["imu"].shape == (4, single.max_n, 7)
    for _ in range(3):
        obs, rew, term, trunc, info = envs.step(_batched_identity(4))
        ref, *_ = single.step(Estimate(np.eye(4)).to_action())
    for i in range(4):
        np.testing.assert_array_equal(unpad_imu({k: v[i] for k, v in obs.items()}), unpad_imu(ref))
        np.testing.assert_array_equal(obs["cam1"][i], ref["cam1"])
    envs.close()


@pytest.mark.usefixtures("synthetic")
def test_sync_and_async_vector_envs_run_four_synthetic_tunnels():
    # render the frames once here, so the four worker processes read them from the cache
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", **OPTS)
    for k in range(4):
        seq.images(k)
    seq.close()
    env_id = "vio_gym/SyntheticTunnel-v0"
    sync = SyncVectorEnv([lambda: gymnasium.make(env_id, sequence_options=OPTS) for _ in range(4)])
    asyn = AsyncVectorEnv([_padded(env_id, sequence_options=OPTS) for _ in range(4)], shared_memory=True)
    o_s, _ = sync.reset(seed=0)
    o_a, _ = asyn.reset(seed=0)
    for _ in range(3):
        o_s, r_s, *_ = sync.step(_batched_identity(4))
        o_a, r_a, *_ = asyn.step(_batched_identity(4))
    np.testing.assert_array_equal(o_s["cam0"], o_a["cam0"])
    np.testing.assert_array_equal(r_s, r_a)
    for i in range(4):
        np.testing.assert_array_equal(o_s["imu"][i], unpad_imu({k: v[i] for k, v in o_a.items()}))
    sync.close()
    asyn.close()


def test_padded_imu_refuses_to_drop_samples():
    env = PaddedImu(gymnasium.make(register_tiny()), max_n=3)
    with pytest.raises(Exception, match="max_n"):
        env.reset(seed=0)
