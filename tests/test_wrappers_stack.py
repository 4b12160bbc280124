"""Stacks compose: offsets add, every wrapper draws its own stream (from the reset seed
and its position in the stack), and levels written as strings are exact decimals."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.errors import PerturbationError
from vio_gym.wrappers import FrameDrop, ImageNoise, ImuNoise, Occlusion, TimeOffset, perturb
from vio_gym.wrappers.spec import parse_spec
from vio_gym.wrappers.testing import rollout, tiny_env


def same_stream(a, b):
    return len(a) == len(b) and all(np.array_equal(x[k], y[k]) for x, y in zip(a, b) for k in y)


def imu_of(obs):
    return np.concatenate([o["imu"] for o in obs])


def test_two_time_offsets_add():
    base, _ = rollout(tiny_env(), seed=0)
    cancelled, _ = rollout(TimeOffset(TimeOffset(tiny_env(), offset=0.01), offset=-0.01), seed=0)
    assert same_stream(cancelled, base)  # 0.01 s then -0.01 s: the clocks agree again

    twice, _ = rollout(TimeOffset(TimeOffset(tiny_env(), offset=0.01), offset=0.01), seed=0)
    once, _ = rollout(TimeOffset(tiny_env(), offset=0.02), seed=0)
    assert [len(o["imu"]) for o in twice] == [len(o["imu"]) for o in once]
    np.testing.assert_allclose(imu_of(twice), imu_of(once), rtol=0, atol=1e-15)
    raw = tiny_env().sequence.imu
    shown = imu_of(twice)
    # every stamp is the sample's true time + 0.02 s, and each frame's rows end at its time
    idx = np.searchsorted(raw[:, 0] + 0.02, shown[:, 0] - 1e-12)
    np.testing.assert_allclose(shown[:, 0] - raw[idx, 0], 0.02, atol=1e-12)
    for o in twice[:-1]:
        assert o["imu"][-1, 0] <= float(o["t"]) + 1e-12


def test_belief_time_offsets_add_too():
    _, info = rollout(TimeOffset(TimeOffset(tiny_env(), offset=0.004, target="belief"), offset=0.006,
                                 target="belief"), seed=0, steps=1)
    assert info["calibration"].time_offset == pytest.approx(0.01, abs=1e-15)


def test_two_identical_image_noises_draw_independent_noise():
    sigma = 8.0
    clean, _ = rollout(tiny_env(width=200, height=150, constant=128), seed=3, steps=4)
    one, _ = rollout(ImageNoise(tiny_env(width=200, height=150, constant=128), sigma=sigma), seed=3, steps=4)
    two, _ = rollout(ImageNoise(ImageNoise(tiny_env(width=200, height=150, constant=128), sigma=sigma),
                                sigma=sigma), seed=3, steps=4)
    for k in range(1, 4):
        for cam in ("cam0", "cam1"):
            r1 = one[k][cam].astype(float) - clean[k][cam]
            r2 = two[k][cam].astype(float) - clean[k][cam]
            assert np.std(r1) == pytest.approx(sigma, rel=0.02)
            assert np.std(r2) == pytest.approx(sigma * np.sqrt(2.0), rel=0.02)  # not 2 sigma


def test_identical_imu_noises_in_one_stack_are_independent():
    clean, _ = rollout(tiny_env(frames=200), seed=0)
    two, _ = rollout(ImuNoise(ImuNoise(tiny_env(frames=200), x=1.0), x=1.0), seed=0)
    one, _ = rollout(ImuNoise(tiny_env(frames=200), x=1.0), seed=0)
    v1 = np.var(imu_of(one)[:, 4:7] - imu_of(clean)[:, 4:7])
    v2 = np.var(imu_of(two)[:, 4:7] - imu_of(clean)[:, 4:7])
    assert v2 / v1 == pytest.approx(2.0, rel=0.05)


def test_each_wrapper_stream_depends_on_seed_and_position_only():
    def noise(env, seed):
        obs, _ = rollout(env, seed=seed, steps=2)
        return obs[1]["cam0"].astype(int) - rollout(tiny_env(), seed=seed, steps=2)[0][1]["cam0"]

    a = noise(ImageNoise(tiny_env(), sigma=4.0), 5)
    assert np.array_equal(a, noise(ImageNoise(tiny_env(), sigma=4.0), 5))  # same seed: bit for bit
    assert not np.array_equal(a, noise(ImageNoise(tiny_env(), sigma=4.0), 6))
    # the same wrapper one place further out (around an identity wrapper) draws another stream
    outer = ImageNoise(ImuNoise(tiny_env(), x=0.0), sigma=4.0)
    assert outer.position == 1
    assert not np.array_equal(a, noise(outer, 5))


@pytest.mark.parametrize(
    ("text", "exact"),
    [("70 %", 0.7), ("30 %", 0.3), ("3.35 %", 0.0335), ("5 mm", 0.5), ("-2 ms", -0.002),
     ("0.1 m/s^2", 0.1), ("12 cm", 0.12)],
)
def test_levels_written_as_strings_are_exact_decimals(text, exact):
    name, arg = {"%": ("Occlusion", "rate"), "mm": ("ExtrinsicTranslationError", "offset"),
                 "ms": ("TimeOffset", "offset"), "m/s^2": ("ImuBias", "magnitude"),
                 "cm": ("Occlusion", "depth")}[text.split()[1]]
    (entry,) = parse_spec([{"name": name, arg: text}])
    assert entry.kwargs[arg] == exact  # equal, not approximately


def test_seventy_percent_and_0_7_draw_bit_identical_occluders():
    a, _ = rollout(perturb(tiny_env(width=80, height=60), [{"name": "Occlusion", "rate": "70 %", "dynamics": 2}]),
                   seed=4)
    b, _ = rollout(perturb(tiny_env(width=80, height=60), [{"name": "Occlusion", "rate": 0.7, "dynamics": 2}]),
                   seed=4)
    c, _ = rollout(perturb(tiny_env(width=80, height=60), [{"name": "Occlusion", "rate": 70, "unit": "%",
                                                            "dynamics": 2}]), seed=4)
    assert same_stream(a, b) and same_stream(a, c)


def test_a_wrapper_outside_frame_drop_still_counts_camera_frames():
    # a black occluder at d = 5 sways with the camera frame index; outside FrameDrop it
    # must show the state of the frame shown, not of the count of frames shown so far
    plain, _ = rollout(Occlusion(tiny_env(width=120, height=90, frames=60), rate=0.1, dynamics=5.0,
                                 style="black"), seed=0)
    by_time = {float(o["t"]): o["cam0"] for o in plain}
    outside, _ = rollout(Occlusion(FrameDrop(tiny_env(width=120, height=90, frames=60), rate=0.5), rate=0.1,
                                   dynamics=5.0, style="black"), seed=0)
    assert len(outside) < len(plain) - 10
    for o in outside:
        np.testing.assert_array_equal(o["cam0"], by_time[float(o["t"])])


def test_perturbations_refuse_to_wrap_a_padded_imu():
    from vio_gym.env import PaddedImu

    with pytest.raises(PerturbationError, match="apply it last"):
        FrameDrop(PaddedImu(tiny_env()), rate=0.2)
