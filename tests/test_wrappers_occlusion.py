"""Occlusion: area, stereo disparity, dynamics d = F_mask / F_dataset, trackable content."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vio_gym.errors import PerturbationError
from vio_gym.wrappers import Occlusion
from vio_gym.wrappers.testing import rollout, tiny_env

PAPER_RATES = [0.0335, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
PAPER_DYNAMICS = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20]
W, H = 720, 540  # the CERBERUS / Alphasense image size


def covered(rate, footprint="auto", width=W, height=H, frames=2, dynamics=1.0):
    env = Occlusion(
        tiny_env(frames=frames, width=width, height=height, constant=255),
        rate=rate, dynamics=dynamics, style="black", footprint=footprint,
    )
    return env, rollout(env, seed=0)[0]


@pytest.mark.parametrize("footprint", ["auto", "person", "machine", "box"])
@pytest.mark.parametrize("rate", PAPER_RATES)
def test_occluder_covers_requested_fraction_within_half_a_percent(rate, footprint):
    env, frames = covered(rate, footprint, frames=6, dynamics=5.0)
    for k, obs in enumerate(frames):
        fraction = float(np.mean(obs["cam0"] == 0))
        assert abs(fraction - rate) <= 0.005
        if k == 0 or not env.shape.clipped:  # in fact exact to the pixel, centred or inside the image
            assert np.sum(obs["cam0"] == 0) == round(rate * W * H)
    assert env.footprint in ("person", "machine", "box")


def test_auto_footprint_is_a_person_for_few_percent_and_a_machine_for_large():
    assert Occlusion(tiny_env(), rate=0.0335).footprint == "person"
    assert Occlusion(tiny_env(), rate=0.6).footprint == "machine"


@settings(max_examples=15)
@given(rate=st.floats(0.0, 1.0), width=st.integers(16, 400), height=st.integers(16, 300),
       footprint=st.sampled_from(["auto", "person", "machine", "box"]))
def test_any_rate_and_image_size_is_covered_within_tolerance(rate, width, height, footprint):
    _, frames = covered(rate, footprint, width=width, height=height, frames=3, dynamics=5.0)
    for obs in frames:
        assert abs(float(np.mean(obs["cam0"] == 0)) - rate) <= 0.005


def test_occluder_is_centred_and_not_a_rectangle():
    _, frames = covered(0.0335, "person")
    mask = frames[0]["cam0"] == 0
    ys, xs = np.nonzero(mask)
    assert abs(ys.mean() - H / 2) < 0.1 * H and abs(xs.mean() - W / 2) < 0.1 * W
    bbox = (ys.max() - ys.min() + 1) * (xs.max() - xs.min() + 1)
    assert mask.sum() < 0.8 * bbox  # a silhouette, not its bounding box


@pytest.mark.parametrize("depth", [1.0, 2.0, 5.0])
def test_camera1_sees_the_occluder_at_the_stereo_disparity_of_its_depth(depth):
    env = Occlusion(tiny_env(frames=2, width=W, height=H, constant=255), rate=0.1, dynamics=0.0,
                    style="black", depth=depth)
    obs, _ = env.reset(seed=0)
    cal = env.unwrapped.sequence.calibration
    fx = cal.cameras[0].intrinsics[0]
    # tiny rig: rectified, camera 1 is 10 cm to the right -> u1 = u0 - fx b / Z (distortion aside)
    expected = -fx * cal.baseline / depth
    assert env.disparity[1] == 0
    assert abs(env.disparity[0] - expected) <= 1.5
    m0, m1 = obs["cam0"] == 0, obs["cam1"] == 0
    assert np.array_equal(np.roll(m0, env.disparity[0], axis=1), m1)


def test_a_near_occluder_covers_camera1_beyond_camera0s_border():
    env = Occlusion(tiny_env(frames=2, width=W, height=H, constant=255), rate=1.0, style="black",
                    footprint="person", depth=1.0)
    obs, _ = env.reset(seed=0)
    assert env.disparity[0] < -10
    assert np.all(obs["cam0"] == 0) and np.all(obs["cam1"] == 0)


@pytest.mark.parametrize("d", PAPER_DYNAMICS)
def test_displacement_per_frame_is_speed_times_d(d):
    env = Occlusion(tiny_env(), rate=0.1, dynamics=d, speed=4.0, style="textured")
    env.reset(seed=0)
    content = np.array([env.state(k)[0] for k in range(401)])
    steps = np.diff(content)
    assert np.mean(steps) == pytest.approx(4.0 * d, abs=4.0 / 400 + 1e-9)
    if d < 1:  # quasi-static: the occluder changes every 1/d frames, not in between
        changes = np.flatnonzero(steps) + 1
        assert np.allclose(np.diff(changes), round(1 / d))
    else:  # several updates per frame: it moves d * speed pixels every frame
        assert steps.min() >= 4.0 * np.floor(d)


def test_displacement_grows_with_d():
    means = []
    for d in PAPER_DYNAMICS:
        env = Occlusion(tiny_env(), rate=0.1, dynamics=d, style="textured")
        env.reset(seed=0)
        means.append(np.mean(np.abs(np.diff([env.state(k)[0] for k in range(200)]))))
    assert all(a < b for a, b in zip(means, means[1:]))


def test_rendered_content_moves_by_the_state_displacement():
    # a large (clipped) outline: content scrolling by speed * d, carried by the outline's sway
    env = Occlusion(tiny_env(frames=4, width=W, height=H, constant=0), rate=0.9, dynamics=2.0, speed=3.0,
                    style="textured")
    frames, _ = rollout(env, seed=0, steps=2)
    a, b = frames[0]["cam0"].astype(int), frames[1]["cam0"].astype(int)
    assert env.state(1)[0] - env.state(0)[0] == 6
    shift = sum(env.state(1)) - sum(env.state(0))
    rows = slice(H // 2 - 50, H // 2 + 50)
    cols = slice(W // 2 - 100, W // 2 + 100)
    assert np.array_equal(np.roll(a, shift, axis=1)[rows, cols], b[rows, cols])


def test_textured_occluder_carries_trackable_features_black_starves():
    counts = {}
    for style in ("textured", "black"):
        env = Occlusion(tiny_env(frames=2, width=W, height=H, constant=128), rate=0.3, style=style)
        obs, _ = env.reset(seed=0)
        inside = (obs["cam0"] != 128).astype(np.uint8)  # the occluder (the background is flat)
        interior = cv2.erode(inside, np.ones((9, 9), np.uint8))  # away from its outline
        corners = cv2.goodFeaturesToTrack(obs["cam0"], 1000, 0.01, 7, mask=interior)
        counts[style] = 0 if corners is None else len(corners)
    assert counts["textured"] > 100
    assert counts["black"] == 0


def test_noise_style_changes_content_at_each_update():
    env = Occlusion(tiny_env(frames=6, width=160, height=120, constant=128), rate=0.5, dynamics=1.0, style="noise")
    frames, _ = rollout(env, seed=0, steps=3)
    assert not np.array_equal(frames[0]["cam0"], frames[1]["cam0"])
    slow = Occlusion(tiny_env(frames=6, width=160, height=120, constant=128), rate=0.5, dynamics=0.25, style="noise")
    frames, _ = rollout(slow, seed=0, steps=3)
    assert np.array_equal(frames[0]["cam0"], frames[1]["cam0"])  # no update before frame 4


@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(1, 10))
def test_zero_rate_is_bit_identical(seed, steps):
    base, _ = rollout(tiny_env(), seed=seed, steps=steps)
    obs, _ = rollout(Occlusion(tiny_env(), rate=0.0, dynamics=20.0), seed=seed, steps=steps)
    for o, b in zip(obs, base):
        assert all(np.array_equal(o[k], b[k]) for k in b)


@pytest.mark.parametrize("style", ["matched", "textured", "noise"])
@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=10, deadline=None)
def test_same_seed_same_occluder_bit_for_bit(style, seed):
    def images(s):
        env = Occlusion(tiny_env(width=160, height=120), rate=0.3, dynamics=2.0, style=style)
        return [o[c] for o in rollout(env, seed=s, steps=5)[0] for c in ("cam0", "cam1")]

    assert all(np.array_equal(a, b) for a, b in zip(images(seed), images(seed)))
    assert not all(np.array_equal(a, b) for a, b in zip(images(seed), images(seed + 1)))


def test_source_images_are_never_written():
    env = Occlusion(tiny_env(width=160, height=120), rate=0.4, style="black")
    seq = env.unwrapped.sequence
    src = [np.array(seq.images(k)[0]) for k in range(3)]
    raw, _ = env.unwrapped.reset(seed=0)
    keep = raw["cam0"].copy()
    env.reset(seed=0)
    out = env._observe(raw)
    assert np.array_equal(raw["cam0"], keep) and not np.array_equal(out["cam0"], keep)
    assert out["imu"] is raw["imu"]  # untouched entries are passed through, not copied
    assert all(np.array_equal(seq.images(k)[0], src[k]) for k in range(3))
    assert not seq.images(0)[0].flags.writeable


@pytest.mark.parametrize("kwargs", [{"rate": 1.5}, {"rate": -0.1}, {"dynamics": -1.0},
                                    {"style": "blurry"}, {"depth": 0.0, "style": "textured"},
                                    {"footprint": "cat"}])
def test_invalid_levels_are_errors(kwargs):
    with pytest.raises(PerturbationError):
        Occlusion(tiny_env(), **kwargs)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"style": "rendered", "depth": 2.0}, "depth"),  # an actor stands where its rate puts it
    ({"style": "matched", "footprint": "box"}, "footprint"),  # a box is a cut-out
])
def test_arguments_that_do_not_apply_to_an_actor_are_errors(kwargs, field):
    with pytest.raises(PerturbationError) as err:
        Occlusion(tiny_env(), rate=0.3, **kwargs)
    assert err.value.field == field


def test_a_rendered_occluder_needs_geometry():
    env = Occlusion(tiny_env(), rate=0.3, style="rendered")
    with pytest.raises(PerturbationError, match="needs a sequence with geometry") as err:
        env.reset(seed=0)
    assert err.value.field == "[0] Occlusion.style"
