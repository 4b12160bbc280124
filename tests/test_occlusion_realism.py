"""Is the occluder as hard as the thing it stands for? The share of the corners a tracker
detects (ORB-SLAM3's FAST stage) that fall on it, against its area share p; its
brightness and contrast against the scene's at its depth; its materials' statistics.

The cut-out of the paper's masks (style ``textured``) takes 2-3 times its share of the
corners at 10-30 %: it measures the occluder more than the estimator. The rendered and
the frame-matched actor stay within [0.5 p, 1.5 p].
"""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.env import VioEnv
from vio_gym.wrappers import Occlusion
from vio_gym.wrappers.occluder_actor import camera_view, local_contrast
from vio_gym.wrappers.realism import ORB_SLAM3_FAST, appearance, corner_share, fast_corners

FRAMES = (0, 40, 80, 120)  # 6 s of the walk, through bends


def tunnel(**kwargs) -> Occlusion:
    return Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), **kwargs)


def occluded(env: Occlusion, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera 0 at frame ``k``: (occluded image, occluder mask, clean image)."""
    cam0, cam1 = env.unwrapped.sequence.images(k)
    out = env.draw(k, {"cam0": np.asarray(cam0), "cam1": np.asarray(cam1)})
    return out["cam0"], env.occluder_mask(0), np.asarray(cam0)


def test_the_detector_is_orb_slam3s_as_vio_gym_configures_it():
    from vio_gym_adapters.orbslam3.settings import OrbSlam3Options

    opt = OrbSlam3Options()
    assert ORB_SLAM3_FAST == {"ini_th_fast": opt.ini_th_fast, "min_th_fast": opt.min_th_fast,
                              "n_levels": opt.n_levels, "scale_factor": opt.scale_factor}


def test_fast_corners_fall_back_to_the_low_threshold_in_flat_cells():
    rng = np.random.default_rng(0)
    img = np.full((120, 160), 100, np.uint8)
    img[30:90, 40:120] = rng.integers(92, 109, size=(60, 80))  # faint texture: below 12, above 5
    assert len(fast_corners(img, ini_th_fast=12, min_th_fast=5)) > 0
    assert len(fast_corners(img, ini_th_fast=12, min_th_fast=12)) == 0


@pytest.mark.parametrize("style", ["rendered", "matched"])
@pytest.mark.parametrize("rate", [0.1, 0.3, pytest.param(0.6, marks=pytest.mark.slow)])
def test_corner_share_on_the_occluder_is_within_half_and_one_and_a_half_p(style, rate):
    env = tunnel(rate=rate, dynamics=1.0, style=style)
    env.reset(seed=0)
    shares = []
    for k in FRAMES:
        img, mask, _ = occluded(env, k)
        share, n = corner_share(img, mask, **ORB_SLAM3_FAST)
        assert n > 1000
        shares.append(share / mask.mean())
    assert 0.5 <= np.mean(shares) <= 1.5, shares


@pytest.mark.parametrize("rate", [0.1, 0.3])
def test_the_cut_out_takes_more_than_its_share_of_corners(rate):
    # bright random blocks in a dim drift: the 'occluder harder than what it stands for'
    env = tunnel(rate=rate, dynamics=1.0, style="textured")
    env.reset(seed=0)
    actor = tunnel(rate=rate, dynamics=1.0, style="rendered")
    actor.reset(seed=0)
    cut, ren = [], []
    for k in FRAMES[:2]:
        img, mask, _ = occluded(env, k)
        cut.append(corner_share(img, mask)[0] / mask.mean())
        img, mask, _ = occluded(actor, k)
        ren.append(corner_share(img, mask)[0] / mask.mean())
    assert np.mean(cut) > 1.5 * np.mean(ren)
    assert np.mean(cut) > 1.8


@pytest.mark.parametrize("rate", [0.0335, 0.1, 0.3, pytest.param(0.6, marks=pytest.mark.slow)])
def test_rendered_occluder_brightness_and_contrast_against_the_scene_at_its_depth(rate):
    # Lit by the same headlamp: brighter than the walls and floor at its depth -- it faces the
    # lamp on its beam axis, they are seen 40-50 degrees off-axis at grazing incidence -- but
    # not by more than 3x in grey levels, with the same relative contrast within 2x, and
    # most of it unsaturated (the beam's hot spot on a machine 1.1 m away at 60 %: ~12 %).
    env = tunnel(rate=rate, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    for k in FRAMES[1:3]:
        img, mask, clean = occluded(env, k)
        hits, _ = env.layers_at(k)[0]
        z = hits.t * camera_view(seq.calibration.cameras[0]).rays.reshape(3, -1)[2, hits.index]
        z_occ = float(np.median(z))
        depth = seq.depth(k, 0)
        band = (np.abs(depth - z_occ) < 0.2 * z_occ) & ~mask
        assert band.mean() > 0.02  # the scene has surfaces at that depth to compare with
        occ, scene = appearance(img, mask), appearance(clean, band)
        assert 1.0 <= occ.mean / scene.mean <= 3.0
        assert 0.5 <= (occ.std / occ.mean) / (scene.std / scene.mean) <= 2.0
        assert occ.saturated < 0.2


def test_materials_have_the_rocks_own_statistics():
    from vio_gym.data.synthetic.actors import BAND_H, BAND_MARGIN, FABRIC, PAINT, material_atlas

    env = tunnel(rate=0.3, style="rendered")
    env.reset(seed=0)
    mean, std = env.unwrapped.sequence.rock_statistics()
    assert 0.3 < mean < 0.5 and 0.05 < std < 0.2
    atlas = env.materials.mips[0].astype(float) / 255.0
    for m in (FABRIC, PAINT):  # the large surfaces of a person and a machine
        band = atlas[m * BAND_H + BAND_MARGIN:(m + 1) * BAND_H - BAND_MARGIN]
        assert band.std() == pytest.approx(std, rel=0.15)
    fabric = atlas[FABRIC * BAND_H + BAND_MARGIN:(FABRIC + 1) * BAND_H - BAND_MARGIN]
    assert fabric.mean() == pytest.approx(mean, abs=0.02)
    assert material_atlas(7, mean, std) is material_atlas(7, mean, std)  # generated once


@pytest.mark.parametrize("rate", [0.1, 0.3, 0.6])
def test_matched_occluder_on_real_euroc_frames(rate, shared_data):
    # its mean and fine-scale contrast are those of the region it covers; its corner share is
    # ~p at 30 and 60 %, and higher at 10 %: there the person covers the nearly textureless
    # white wall and window of V1_01, so its outline and limbs carry most of its corners
    env = Occlusion(VioEnv(f"euroc:{shared_data / 'euroc_v1_01_micro'}"), rate=rate, dynamics=1.0)
    env.reset(seed=0)
    assert env.drawn == "matched"
    seq = env.unwrapped.sequence
    shares = []
    for k in (0, 30, 60, 90):
        cam0, cam1 = seq.images(k)
        hits, values = env.layers_at(k, {"cam0": cam0, "cam1": cam1})[0]
        img = np.array(cam0)
        img.ravel()[hits.index] = values
        mask = np.zeros(img.size, bool)
        mask[hits.index] = True
        mask = mask.reshape(img.shape)
        occ, under = appearance(img, mask), appearance(np.asarray(cam0), mask)
        assert occ.mean == pytest.approx(under.mean, abs=2.0)
        assert local_contrast(img, mask) == pytest.approx(local_contrast(np.asarray(cam0), mask), rel=0.15)
        shares.append(corner_share(img, mask)[0] / mask.mean())
    low, high = (0.5, 2.0) if rate < 0.3 else (0.5, 1.5)
    assert low <= np.mean(shares) <= high, shares
