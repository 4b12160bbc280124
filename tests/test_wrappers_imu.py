"""IMU perturbations: exact bias, noise of the requested density, time offset, gaps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_gym.errors import PerturbationError
from vio_gym.wrappers import ImuBias, ImuGap, ImuNoise, TimeOffset
from vio_gym.wrappers.testing import rollout, tiny_env


def imu_stream(env, seed=0, steps=None):
    observations, info = rollout(env, seed=seed, steps=steps)
    return observations, info


def assert_same_stream(a, b):
    assert len(a) == len(b)
    for oa, ob in zip(a, b):
        assert sorted(oa) == sorted(ob)
        for key in oa:
            assert oa[key].dtype == ob[key].dtype
            assert np.array_equal(oa[key], ob[key]), key


@settings(max_examples=20)
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(1, 19))
def test_identity_levels_are_bit_identical(seed, steps):
    base, base_info = imu_stream(tiny_env(), seed, steps)
    for make in (
        lambda e: ImuBias(e, sensor="accel", magnitude=0.0),
        lambda e: ImuBias(e, sensor="gyro", magnitude=0.0, axis="random"),
        lambda e: ImuNoise(e, sensor="accel", x=0.0),  # total density = nominal: nothing added
        lambda e: ImuNoise(e, sensor="gyro", x=0.0, target="belief"),
        lambda e: ImuNoise(e, sensor="accel", x=0.0, target="belief"),
        lambda e: TimeOffset(e, offset=0.0),
        lambda e: ImuGap(e, duration=0.0),
    ):
        obs, info = imu_stream(make(tiny_env()), seed, steps)
        assert_same_stream(obs, base)
        assert info["calibration"] == base_info["calibration"]


@settings(max_examples=25)
@given(x=st.floats(-2.0, 2.0), seed=st.integers(0, 2), sensor=st.sampled_from(["accel", "gyro"]))
def test_bias_has_requested_norm_and_seed_axis(x, seed, sensor):
    base, _ = imu_stream(tiny_env(), seed, 5)
    env = ImuBias(tiny_env(), sensor=sensor, x=x)
    obs, _ = imu_stream(env, seed, 5)
    nominal = 0.1 if sensor == "accel" else 0.01
    cols = slice(4, 7) if sensor == "accel" else slice(1, 4)
    other = slice(1, 4) if sensor == "accel" else slice(4, 7)
    expected = nominal * 10.0**x * np.eye(3)[seed]
    for o, b in zip(obs, base):
        np.testing.assert_allclose(o["imu"][:, cols] - b["imu"][:, cols], np.broadcast_to(expected, b["imu"][:, cols].shape), rtol=0, atol=1e-12)
        assert np.array_equal(o["imu"][:, other], b["imu"][:, other])
        assert np.array_equal(o["imu"][:, 0], b["imu"][:, 0])


def test_paper_threshold_bias_is_0_2512():
    env = ImuBias(tiny_env(), sensor="accel", x=0.4, axis="x")
    env.reset(seed=0)
    assert np.linalg.norm(env.bias) == pytest.approx(0.25119, abs=1e-5)


def test_random_axis_is_a_seeded_unit_vector():
    dirs = []
    for seed in (5, 5, 6):
        env = ImuBias(tiny_env(), magnitude=1.0, axis="random")
        env.reset(seed=seed)
        dirs.append(env.bias.copy())
    assert np.linalg.norm(dirs[0]) == pytest.approx(1.0, abs=1e-12)
    assert np.array_equal(dirs[0], dirs[1])
    assert not np.allclose(dirs[0], dirs[2])


@pytest.mark.parametrize("sensor", ["accel", "gyro"])
def test_added_noise_has_requested_density(sensor):
    frames = 400  # 20 s at 200 Hz: ~4,000 samples x 3 axes
    base, _ = imu_stream(tiny_env(frames=frames, width=16, height=12), 3)
    density = 0.02 if sensor == "accel" else 0.002
    env = ImuNoise(tiny_env(frames=frames, width=16, height=12), sensor=sensor, added_density=density)
    obs, _ = imu_stream(env, 3)
    cols = slice(4, 7) if sensor == "accel" else slice(1, 4)
    diff = np.concatenate([o["imu"][:, cols] - b["imu"][:, cols] for o, b in zip(obs, base)])
    assert diff.shape[0] > 3900
    expected = density * np.sqrt(200.0)  # per-sample std of white noise of that density
    assert np.std(diff) == pytest.approx(expected, rel=0.03)
    assert abs(np.mean(diff)) < 4 * expected / np.sqrt(diff.size)
    # white: neighbouring samples uncorrelated
    r = np.corrcoef(diff[1:, 0], diff[:-1, 0])[0, 1]
    assert abs(r) < 0.06


@given(x=st.floats(0.1, 2.0))
def test_scaled_noise_makes_total_density_nominal_times_factor(x):
    env = ImuNoise(tiny_env(frames=4, width=16, height=12), sensor="accel", x=x)
    env.reset(seed=0)
    total = np.hypot(env.density, 0.01)
    assert total == pytest.approx(0.01 * 10.0**x, rel=1e-12)


def test_belief_noise_scales_the_believed_density_and_leaves_data_true():
    base, base_info = imu_stream(tiny_env(), 0, 5)
    obs, info = imu_stream(ImuNoise(tiny_env(), sensor="gyro", x=-1.2, target="belief"), 0, 5)
    assert_same_stream(obs, base)
    true = base_info["calibration"].imu
    assert info["calibration"].imu.gyro_noise_density == pytest.approx(true.gyro_noise_density * 10**-1.2)
    assert info["calibration"].imu.accel_noise_density == true.accel_noise_density
    with pytest.raises(PerturbationError, match="measurement"):
        ImuNoise(tiny_env(), target="belief", random_walk=1e-3)


def test_bias_random_walk_grows_like_sqrt_time():
    frames = 400
    base, _ = imu_stream(tiny_env(frames=frames, width=16, height=12), 1)
    env = ImuNoise(tiny_env(frames=frames, width=16, height=12), sensor="accel", added_density=0.0, random_walk=0.01)
    obs, _ = imu_stream(env, 1)
    walk = np.concatenate([o["imu"][:, 4:7] - b["imu"][:, 4:7] for o, b in zip(obs, base)])
    steps = np.diff(walk, axis=0)
    assert np.std(steps) == pytest.approx(0.01 / np.sqrt(200.0), rel=0.03)


def test_same_seed_same_noise_bit_for_bit_different_seed_differs():
    def stream(seed):
        env = ImuNoise(ImuBias(tiny_env(), axis="random"), sensor="gyro", added_density=1e-3, random_walk=1e-4)
        return imu_stream(env, seed, 10)[0]

    assert_same_stream(stream(7), stream(7))
    assert not np.array_equal(stream(7)[3]["imu"], stream(8)[3]["imu"])


def test_reset_without_seed_continues_and_first_seedless_reset_uses_env_seed():
    env = ImuNoise(tiny_env(), added_density=1e-2)
    env.reset(seed=4)
    first = env.step(_hold(env))[0]["imu"]
    env.reset()
    again = env.step(_hold(env))[0]["imu"]
    assert not np.array_equal(first, again)  # the stream continues, like gymnasium's rng


def _hold(env):
    from vio_gym.wrappers.testing import truth_action

    return truth_action(env, float(env.unwrapped.frame_times[env.unwrapped.frame_index]))


def test_imu_wrappers_never_write_the_source():
    env = ImuNoise(ImuBias(tiny_env(), x=1.0), added_density=0.1)
    seq = env.unwrapped.sequence
    before = seq.imu.copy()
    obs, _ = env.reset(seed=0)
    inner = env.env.env  # the VioEnv
    raw, _ = inner.reset(seed=0)
    kept = raw["imu"].copy()
    ImuBias(inner, x=1.0)._observe(raw)
    assert np.array_equal(raw["imu"], kept)
    assert np.array_equal(seq.imu, before) and not seq.imu.flags.writeable


@settings(max_examples=20)
@given(offset=st.floats(-0.2, 0.2).filter(lambda v: abs(v) > 1e-6))
def test_time_offset_restamps_imu_and_keeps_frame_windows(offset):
    env = TimeOffset(tiny_env(), offset=offset)
    obs, _ = imu_stream(env, 0)
    seq = env.unwrapped.sequence
    shifted = seq.imu.copy()
    shifted[:, 0] += offset
    t_prev = float(obs[0]["t"]) - float(np.median(np.diff(seq.frame_times)))  # VioEnv's first window
    for o in obs[:-1]:
        t = float(o["t"])
        want = shifted[(shifted[:, 0] > t_prev) & (shifted[:, 0] <= t)]
        assert np.array_equal(o["imu"], want)
        t_prev = t


def test_time_offset_refuses_to_undo_imu_measurement_wrappers():
    with pytest.raises(PerturbationError, match="apply TimeOffset first"):
        TimeOffset(ImuBias(tiny_env(), x=0.0), offset=0.01)
    belief = TimeOffset(tiny_env(), offset=0.01, target="belief")
    _, info = belief.reset(seed=0)
    assert info["calibration"].time_offset == pytest.approx(0.01)


@settings(max_examples=15)
@given(duration=st.floats(0.05, 0.5), start=st.floats(0.0, 0.4))
def test_imu_gap_drops_exactly_the_window(duration, start):
    base, _ = imu_stream(tiny_env(), 0)
    env = ImuGap(tiny_env(), duration=duration, start=start)
    obs, _ = imu_stream(env, 0)
    t0 = float(base[0]["t"])
    all_base = np.concatenate([b["imu"] for b in base])
    all_obs = np.concatenate([o["imu"] for o in obs])
    inside = (all_base[:, 0] >= t0 + start) & (all_base[:, 0] < t0 + start + duration)
    assert np.array_equal(all_obs, all_base[~inside])


def test_imu_gap_random_start_is_seeded():
    def window(seed):
        env = ImuGap(tiny_env(), duration=0.2)
        env.reset(seed=seed)
        return env.window

    assert window(1) == window(1)
    assert window(1) != window(2)
    assert 0.0 <= window(1)[0] <= 0.95 - 0.2 + 1e-9
