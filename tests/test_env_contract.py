"""VioEnv's Gymnasium contract: check_env, spaces, no shared buffers, actions, rendering."""

from __future__ import annotations

import itertools
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from test_env_support import TinySequence, register_tiny, synthetic, tiny_env  # noqa: F401

import vio_gym
from vio_gym.calibration import Calibration
from vio_gym.env import PoseSpace, VioEnv
from vio_gym.env.registration import SYNTHETIC_ENVS, registered_ids
from vio_gym.errors import ActionError, VioGymError
from vio_gym.estimator import Estimate, Status


def _check_env_without_warnings(env_id: str, **kwargs) -> None:
    env = gymnasium.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []


def test_import_registers_the_synthetic_presets():
    assert vio_gym.__version__
    assert set(SYNTHETIC_ENVS) <= set(registered_ids())
    assert {"vio_gym/SyntheticTunnel-v0", "vio_gym/SyntheticStraight-v0",
            "vio_gym/SyntheticWinding-v0", "vio_gym/SyntheticDark-v0"} <= set(gymnasium.registry)


@pytest.mark.usefixtures("synthetic")
@pytest.mark.parametrize("env_id", sorted(SYNTHETIC_ENVS))
def test_check_env_passes_without_warnings_for_every_registered_id(env_id):
    _check_env_without_warnings(env_id, sequence_options={"duration": 2.0})


def test_check_env_passes_without_warnings_on_an_in_memory_sequence():
    _check_env_without_warnings(register_tiny())


def test_no_observation_shares_memory_with_another_or_with_the_sequence():
    seq = TinySequence(duration=1.0)
    env = VioEnv(seq)
    obs, info = env.reset(seed=0)
    seen = [obs]
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(Estimate.not_initialized().to_action())
        seen.append(obs)
        done = term or trunc
    arrays = [a for o in seen for a in o.values()]
    for a, b in itertools.combinations(arrays, 2):
        assert not np.shares_memory(a, b)
    for a in arrays:
        assert not np.shares_memory(a, seq._frames) and not np.shares_memory(a, seq.imu)
    assert all(a.flags.writeable for a in arrays)


def test_observation_holds_the_frame_images_and_the_imu_since_the_previous_frame():
    seq = TinySequence(duration=1.0)
    env = VioEnv(seq)
    obs, info = env.reset(seed=0)
    assert info["sequence_id"] == "test/tiny" and info["frame_index"] == 0
    assert isinstance(info["calibration"], Calibration) and info["calibration"] == seq.calibration
    with pytest.raises(ValueError):  # handed out as is: frozen, arrays read-only
        info["calibration"].cameras[0].T_B_C[0, 0] = 2.0
    times = seq.frame_times
    dt = times[1] - times[0]
    assert obs["t"].shape == () and obs["t"].dtype == np.float64 and float(obs["t"]) == times[0]
    assert np.all((obs["imu"][:, 0] > times[0] - dt) & (obs["imu"][:, 0] <= times[0]))
    for k in range(1, 5):
        obs, *_ = env.step(Estimate.not_initialized().to_action())
        assert float(obs["t"]) == times[k]
        np.testing.assert_array_equal(obs["cam0"], seq.images(k)[0])
        np.testing.assert_array_equal(obs["cam1"], seq.images(k)[1])
        expect = seq.imu[(seq.imu[:, 0] > times[k - 1]) & (seq.imu[:, 0] <= times[k])]
        np.testing.assert_array_equal(obs["imu"], expect)
        assert obs in env.observation_space


@pytest.mark.parametrize(
    "action, match",
    [
        ({"pose": np.zeros(6), "status": 0}, r"shape \(7,\)"),
        ({"pose": np.array([0, 0, np.nan, 0, 0, 0, 1.0]), "status": 0}, "not finite"),
        ({"pose": np.array([0, 0, np.inf, 0, 0, 0, 1.0]), "status": 0}, "not finite"),
        ({"pose": np.array([0, 0, 0, 0, 0, 0, 1.0]), "status": 7}, "status"),
        ({"pose": np.array([0, 0, 0, 0, 0, 0, 0.0]), "status": 0}, "quaternion"),
        ({"pose": np.array([2e6, 0, 0, 0, 0, 0, 1.0]), "status": 0}, "beyond"),
        ({"status": 0}, "keys"),
        (np.zeros(7), "dict"),
    ],
)
def test_malformed_action_is_a_clear_action_error(action, match):
    env = tiny_env()
    env.reset(seed=0)
    with pytest.raises(ActionError, match=match):
        env.step(action)


def test_stepping_an_ended_episode_is_an_error():
    env = tiny_env(max_steps=2)
    env.reset()
    a = Estimate(np.eye(4)).to_action()
    env.step(a)
    _, _, term, trunc, info = env.step(a)
    assert trunc and not term and info["episode_record"].end == "max_steps"
    with pytest.raises(VioGymError, match="reset"):
        env.step(a)


def test_pose_space_samples_valid_poses_and_checks_membership():
    s = PoseSpace(seed=3)
    for _ in range(20):
        p = s.sample()
        assert p in s
        Estimate.from_action({"pose": p, "status": 0})
    assert np.array([0, 0, 0, 0, 0, 0, 2.0]) not in s
    assert np.array([0, 0, np.nan, 0, 0, 0, 1.0]) not in s


def test_reward_is_zero_for_the_truth_and_the_drift_penalty_while_lost():
    seq = TinySequence(duration=1.0)
    env = VioEnv(seq)
    env.reset(seed=0)
    gt_body = seq.ground_truth.transform(right=np.linalg.inv(seq.calibration.T_B_G))
    rewards = []
    for k in range(6):
        T = gt_body.interpolate([seq.frame_times[k]]).T[0]
        est = Estimate(T) if k < 4 else Estimate.lost()
        _, r, *_ = env.step(est.to_action())
        rewards.append(r)
    np.testing.assert_allclose(rewards[:4], 0.0, atol=1e-12)
    np.testing.assert_allclose(rewards[4:], -0.025 * 0.05, rtol=1e-9)


def test_reward_measures_relative_motion_error_independent_of_world_frame():
    from vio_gym.geometry import make_T, so3_exp

    seq = TinySequence(duration=1.0)
    gt_body = seq.ground_truth.transform(right=np.linalg.inv(seq.calibration.T_B_G))
    W = make_T(so3_exp([0.3, -0.2, 1.0]), [5.0, -3.0, 2.0])
    out = []
    for world in (np.eye(4), W):
        env = VioEnv(seq)
        env.reset(seed=0)
        rs = []
        for k in range(4):
            # 1 cm of extra forward motion (body x) per frame
            T = world @ gt_body.interpolate([seq.frame_times[k]]).T[0] @ make_T(np.eye(3), [0.01 * k, 0, 0])
            _, r, *_ = env.step(Estimate(T).to_action())
            rs.append(r)
        out.append(rs)
    np.testing.assert_allclose(out[0], out[1], atol=1e-12)
    np.testing.assert_allclose(out[0][1:], -0.01, rtol=0.02)


def test_render_rgb_array_shows_the_stereo_pair_beside_a_top_down_view():
    env = tiny_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame0 = env.render()
    seq = env.unwrapped.sequence
    gt_body = seq.ground_truth.transform(right=np.linalg.inv(seq.calibration.T_B_G))
    for k in range(10):
        env.step(Estimate(gt_body.interpolate([seq.frame_times[k]]).T[0]).to_action())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (24, 32 + 32 + 24, 3)
    assert frame0.shape == frame.shape
    assert not np.array_equal(frame0[:, 64:], frame[:, 64:])  # the path was drawn


def test_env_built_from_an_id_and_a_sequence_object_expose_the_sequence():
    seq = TinySequence()
    env = VioEnv(seq)
    assert env.unwrapped.sequence is seq
    with pytest.raises(VioGymError, match="sequence_options"):
        VioEnv(seq, sequence_options={"duration": 1.0})
    with pytest.raises(VioGymError, match="unknown sequence"):
        VioEnv("nowhere/nothing")
    with pytest.raises(VioGymError, match="render_mode"):
        VioEnv(seq, render_mode="human")
    with pytest.raises(VioGymError, match="reset option"):
        env.reset(options={"start": 3})


def test_status_values_are_recorded():
    env = tiny_env()
    env.reset()
    for st in (Status.NOT_INITIALIZED, Status.LOST):
        env.step({"pose": np.r_[0, 0, 0, 0, 0, 0, 1.0], "status": int(st)})
    assert env.unwrapped.record.status.tolist() == [1, 2]


def test_gymnasium_render_wrappers_collect_frames():
    env = gymnasium.wrappers.RenderCollection(gymnasium.make(register_tiny(), render_mode="rgb_array"))
    env.reset(seed=0)
    for _ in range(3):
        env.step(Estimate(np.eye(4)).to_action())
    frames = env.render()
    assert len(frames) == 4 and all(f.shape == (24, 88, 3) and f.dtype == np.uint8 for f in frames)


def test_works_under_gymnasium_episode_statistics():
    # the record's info key must not collide with RecordEpisodeStatistics' "episode"
    env = gymnasium.wrappers.RecordEpisodeStatistics(gymnasium.make(register_tiny(), max_episode_steps=5))
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(Estimate(np.eye(4)).to_action())
        done = term or trunc
    assert info["episode"]["l"] == 5
