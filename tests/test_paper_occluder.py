"""The paper's centred mask (style ``paper``), and d meaningful at every p without aliasing
for every occluder: the frames change more as d grows (d = 0: static), and no periodic part
of the occluder's motion is faster than a period of four camera frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vio_gym.wrappers import Occlusion
from vio_gym.wrappers.occluder_actor import STRIDE, ActorMotion, gait_cycle, make_actor
from vio_gym.wrappers.occlusion import MIN_PERIOD_FRAMES, sway, sway_components
from vio_gym.wrappers.spec import perturb
from vio_gym.wrappers.testing import rollout, tiny_env

W, H = 720, 540  # the Alphasense image size
PAPER_RATES = [0.0335, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
PAPER_DYNAMICS = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20]
FRAMES = 100


def run(style: str, rate: float, d: float, frames: int = FRAMES, seed: int = 0, **kw):
    env = Occlusion(tiny_env(frames=frames + 1, width=W, height=H, constant=128), rate=rate, dynamics=d,
                    style=style, **kw)
    return env, rollout(env, seed=seed, steps=frames)[0]


def changed(frames: list) -> float:
    """Mean fraction of camera 0's pixels that change from one frame to the next."""
    return float(np.mean([np.mean(a["cam0"] != b["cam0"]) for a, b in zip(frames, frames[1:])]))


# -- the paper's mask ------------------------------------------------------------------------
@pytest.mark.parametrize("rate", PAPER_RATES)
def test_paper_mask_is_a_centred_rectangle_inside_the_image_covering_p_to_the_pixel(rate):
    env, _ = run("paper", rate, 5.0, frames=8)
    assert env.footprint == "frame" and not env.shape.clipped
    seq = env.unwrapped.sequence
    for k in range(8):
        cam0, cam1 = seq.images(k)
        env.draw(k, {"cam0": np.asarray(cam0), "cam1": np.asarray(cam1)})
        mask = env.occluder_mask(0)
        if k == 0:
            ys, xs = np.nonzero(mask)
            assert abs(ys.mean() - (H - 1) / 2) <= 1 and abs(xs.mean() - (W - 1) / 2) <= 1  # centred
        assert int(mask.sum()) == round(rate * W * H)  # exact at every frame, swaying or not
        ys, xs = np.nonzero(mask)
        assert ys.min() > 0 and xs.min() > 0 and ys.max() < H - 1 and xs.max() < W - 1  # inside
        bw, bh = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
        assert abs(bw / bh - W / H) < 0.05 and mask.sum() > 0.99 * bw * bh  # the image's aspect


def test_paper_mask_carries_features_that_move_rigidly_with_it():
    env, frames = run("paper", 0.3, 20.0, frames=12)
    env.draw(0, frames[0])
    inside = env.occluder_mask(0).astype(np.uint8)
    corners = cv2.goodFeaturesToTrack(frames[0]["cam0"], 1000, 0.01, 7, mask=cv2.erode(inside, np.ones((9, 9))))
    assert corners is not None and len(corners) > 100  # the "structured motion clusters"
    assert all(env.state(k)[0] == 0 for k in range(12))  # no scroll within it
    moved = 0
    for k in range(1, 12):
        shift = env.state(k)[1] - env.state(k - 1)[1]
        a, b = frames[k - 1]["cam0"], frames[k]["cam0"]
        rows, cols = slice(H // 2 - 60, H // 2 + 60), slice(W // 2 - 150, W // 2 + 150)
        assert np.array_equal(np.roll(a, shift, axis=1)[rows, cols], b[rows, cols])
        moved += shift != 0
    assert moved >= 8


def test_paper_style_is_selectable_by_name_in_a_spec():
    env = perturb(tiny_env(width=160, height=120), [{"name": "Occlusion", "rate": 0.3, "dynamics": 2, "style": "paper"}])
    env.reset(seed=0)
    assert env.drawn == "paper" and env.footprint == "frame"


@pytest.mark.parametrize("seed", [0, 7])
def test_paper_mask_is_deterministic_bit_for_bit_per_seed(seed):
    def images(s):
        _, frames = run("paper", 0.3, 20.0, frames=5, seed=s)
        return [o[c] for o in frames for c in ("cam0", "cam1")]

    assert all(np.array_equal(a, b) for a, b in zip(images(seed), images(seed)))
    assert not all(np.array_equal(a, b) for a, b in zip(images(seed), images(seed + 1)))


# -- d meaningful at every p -------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("style", ["paper", "black", "textured"])
@pytest.mark.parametrize("rate", [0.3, 0.6, 0.9])
def test_changed_pixels_grow_with_d_at_every_rate(style, rate):
    fractions = {d: changed(run(style, rate, d)[1]) for d in (0.0, 0.05, 0.5, 5.0, 20.0)}
    assert fractions[0.0] == 0.0  # d = 0: static
    assert fractions[0.5] > fractions[0.05] > 0.0 or (style == "black" and fractions[0.5] > 0.0)
    assert fractions[5.0] > fractions[0.5]
    if style == "textured":  # every covered pixel already changes at d = 5: saturated at p
        assert fractions[20.0] >= 0.98 * fractions[5.0] and fractions[20.0] > 0.9 * rate
    else:
        assert fractions[20.0] > fractions[5.0]


@pytest.mark.parametrize("style", ["paper", "black", "textured"])
@pytest.mark.parametrize("rate", [0.3, 0.6, 0.9])
def test_the_occluders_motion_per_frame_grows_with_d_at_every_rate(style, rate):
    # content and outline together: what a tracker sees move, in pixels per frame
    speeds = []
    for d in PAPER_DYNAMICS:
        env = Occlusion(tiny_env(width=W, height=H), rate=rate, dynamics=d, style=style)
        env.reset(seed=0)
        assert env.sway_amplitude >= 10  # the outline sways even where the border clips it
        pos = np.array([sum(env.state(k)) for k in range(400)])
        speeds.append(np.mean(np.abs(np.diff(pos))))
    assert all(a < b for a, b in zip(speeds, speeds[1:])), speeds


# -- never aliasing ------------------------------------------------------------------------
def _fast_share(x: np.ndarray) -> float:
    """Share of a motion's power at periods of MIN_PERIOD_FRAMES camera frames or shorter."""
    x = np.asarray(x, dtype=np.float64)
    power = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
    freq = np.fft.rfftfreq(x.size)
    return float(power[freq >= 1.0 / MIN_PERIOD_FRAMES - 0.01].sum() / max(power.sum(), 1e-300))


def _dominant_period(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    power = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size))) ** 2
    freq = np.fft.rfftfreq(x.size)
    return 1.0 / freq[1 + int(np.argmax(power[1:]))]


@pytest.mark.parametrize("d", [20.0, 50.0, 100.0])
def test_the_sway_has_no_period_shorter_than_four_frames(d):
    for f, _ in sway_components(d):
        assert 1.0 / (f * d) > MIN_PERIOD_FRAMES
    assert sway_components(d)  # something still sways
    x = np.array([sway(int(np.floor(d * k + 1e-9)), d, 28.0) for k in range(2000)])
    assert _dominant_period(x) >= MIN_PERIOD_FRAMES
    assert _fast_share(x) < 1e-3  # (the sway of 80 updates per cycle put it all at 4 frames)
    assert np.abs(np.diff(x)).max() < 28  # no +-amplitude jitter


def test_the_cut_outs_drawn_sway_at_d_20_is_smooth():
    env, frames = run("black", 0.3, 20.0, frames=200)
    x = np.array([env.state(k)[1] for k in range(200)])
    assert _dominant_period(x) >= MIN_PERIOD_FRAMES and _fast_share(x) < 1e-2
    # the drawn outline follows the state: its left edge in camera 0
    left = [int(np.flatnonzero((o["cam0"] == 0).any(axis=0)).min()) for o in frames[:20]]
    assert np.array_equal(np.diff(left), np.diff(x[:20]))


@pytest.mark.parametrize("footprint", ["person", "machine"])
@pytest.mark.parametrize("d", PAPER_DYNAMICS)
def test_the_actors_gait_and_wander_never_alias(footprint, d):
    actor = make_actor(footprint, vest=False)
    cycle = gait_cycle(actor)
    assert cycle == (STRIDE if footprint == "person" else pytest.approx(2.996, abs=0.01))
    for pace in (0.75, 1.4, 3.0):
        m = ActorMotion(d, 20.0, pace, 0.15, 0.3, cycle)
        phase = np.array([m.gait_distance(k) / cycle for k in range(400)])
        assert np.diff(phase).max() <= 1.0 / (MIN_PERIOD_FRAMES + 1) + 1e-9  # a fifth of a cycle per frame at most
        assert np.all(np.diff(phase) >= 0)  # never backward
        walked = np.array([m.distance(k) for k in range(400)])
        assert walked[-1] == pytest.approx(pace * np.floor(d * 399 + 1e-9) / 20.0)  # own speed d v, uncapped
        lateral = np.array([m.lateral(k) for k in range(400)])
        assert _fast_share(lateral) < 1e-2
    # below the band limit the gait is the walk itself (distance drives it)
    slow = ActorMotion(min(d, 1.0), 20.0, 0.75, 0.15, 0.0, cycle)
    assert all(slow.gait_distance(k) == slow.distance(k) for k in range(50))
