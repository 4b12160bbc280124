"""Image and frame-stream perturbations: photometry, noise, blur, dropped frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_gym.errors import PerturbationError
from vio_gym.wrappers import FrameDrop, ImageNoise, MotionBlur, Photometric
from vio_gym.wrappers.testing import rollout, tiny_env


def same(a, b):
    return len(a) == len(b) and all(np.array_equal(x[k], y[k]) for x, y in zip(a, b) for k in y)


@settings(max_examples=20)
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(1, 19))
def test_identity_levels_are_bit_identical(seed, steps):
    base, _ = rollout(tiny_env(), seed=seed, steps=steps)
    for make in (
        lambda e: Photometric(e),
        lambda e: ImageNoise(e, sigma=0.0),
        lambda e: MotionBlur(e, length=1.0, angle=30.0),
        lambda e: FrameDrop(e, rate=0.0),
    ):
        obs, _ = rollout(make(tiny_env()), seed=seed, steps=steps)
        assert same(obs, base)


@given(brightness=st.floats(-100, 100), contrast=st.floats(0.2, 3.0), gamma=st.floats(0.3, 3.0))
@settings(max_examples=25)
def test_photometric_maps_each_grey_level_by_the_formula(brightness, contrast, gamma):
    base, _ = rollout(tiny_env(), seed=0, steps=1)
    obs, _ = rollout(Photometric(tiny_env(), brightness=brightness, contrast=contrast, gamma=gamma), seed=0, steps=1)
    v = base[0]["cam0"].astype(np.float64)
    want = np.clip(np.rint((255 * (v / 255) ** gamma - 127.5) * contrast + 127.5 + brightness), 0, 255)
    assert np.array_equal(obs[0]["cam0"], want.astype(np.uint8))
    assert obs[0]["cam0"].dtype == np.uint8


def test_image_noise_has_requested_sigma_and_is_seeded():
    env = ImageNoise(tiny_env(width=200, height=150, constant=128), sigma=6.0)
    obs, _ = rollout(env, seed=0, steps=3)
    diff = obs[1]["cam0"].astype(float) - 128.0
    assert np.std(diff) == pytest.approx(6.0, rel=0.03)
    assert abs(np.mean(diff)) < 0.1
    again, _ = rollout(ImageNoise(tiny_env(width=200, height=150, constant=128), sigma=6.0), seed=0, steps=3)
    assert same(obs, again)
    assert not np.array_equal(obs[1]["cam0"], obs[1]["cam1"])  # independent per camera
    other, _ = rollout(ImageNoise(tiny_env(width=200, height=150, constant=128), sigma=6.0), seed=1, steps=3)
    assert not np.array_equal(obs[1]["cam0"], other[1]["cam0"])


def test_motion_blur_spreads_a_point_along_its_direction():
    env = MotionBlur(tiny_env(width=41, height=41, constant=0), length=9.0, angle=0.0)
    kernel = env.kernel
    assert kernel.sum() == pytest.approx(1.0)
    rows = np.flatnonzero(kernel.sum(axis=1) > 1e-6)
    cols = np.flatnonzero(kernel.sum(axis=0) > 1e-6)
    assert list(rows) == [kernel.shape[0] // 2]  # horizontal: one row
    assert cols.size == 9
    vertical = MotionBlur(tiny_env(), length=9.0, angle=90.0).kernel
    assert np.allclose(vertical, kernel.T, atol=1e-6)


def test_motion_blur_smooths_along_the_motion_only():
    base, _ = rollout(tiny_env(width=120, height=90), seed=0, steps=1)
    obs, _ = rollout(MotionBlur(tiny_env(width=120, height=90), length=7.0, angle=0.0), seed=0, steps=1)
    a, b = base[0]["cam0"].astype(float), obs[0]["cam0"].astype(float)
    assert np.abs(np.diff(b, axis=1)).mean() < 0.5 * np.abs(np.diff(a, axis=1)).mean()


@pytest.mark.parametrize("rate", [0.2, 0.5])
def test_frame_drop_skips_frames_and_keeps_every_imu_sample(rate):
    frames = 200
    base, _ = rollout(tiny_env(frames=frames, width=16, height=12), seed=0)
    obs, _ = rollout(FrameDrop(tiny_env(frames=frames, width=16, height=12), rate=rate), seed=0)
    shown = len(obs) - 1  # the last observation repeats the final frame
    assert shown == pytest.approx((frames - 1) * (1 - rate), rel=0.2)
    assert np.array_equal(np.concatenate([o["imu"] for o in obs]), np.concatenate([b["imu"] for b in base]))
    shown_times = [float(o["t"]) for o in obs]
    assert all(a < b for a, b in zip(shown_times[:-2], shown_times[1:-1]))
    for o in obs[1:-1]:  # each observation's IMU ends at its own frame time
        assert o["imu"][-1, 0] <= float(o["t"])


def test_frame_drop_reports_the_skipped_count_and_is_seeded():
    def counts(seed):
        env = FrameDrop(tiny_env(), rate=0.5)
        obs, _ = env.reset(seed=seed)
        out = []
        from vio_gym.wrappers.testing import truth_action

        done = False
        while not done:
            obs, _, term, trunc, info = env.step(truth_action(env, float(obs["t"])))
            out.append(info["frames_dropped"])
            done = term or trunc
        return out

    assert counts(3) == counts(3)
    assert sum(counts(3)) > 0


def test_images_wrappers_never_write_their_input():
    env = ImageNoise(Photometric(MotionBlur(tiny_env(), length=5.0), gamma=2.0), sigma=3.0)
    raw, _ = env.unwrapped.reset(seed=0)
    keep = {k: raw[k].copy() for k in raw}
    env.reset(seed=0)
    out = env._observe(env.env._observe(env.env.env._observe(raw)))
    assert all(np.array_equal(raw[k], keep[k]) for k in raw)
    assert out["imu"] is raw["imu"]


@pytest.mark.parametrize(
    "make",
    [lambda e: FrameDrop(e, rate=1.0), lambda e: ImageNoise(e, sigma=-1.0), lambda e: Photometric(e, gamma=0.0),
     lambda e: MotionBlur(e, length=500.0), lambda e: Photometric(e, contrast=-2.0)],
)
def test_out_of_range_levels_are_errors(make):
    with pytest.raises(PerturbationError):
        make(tiny_env())
