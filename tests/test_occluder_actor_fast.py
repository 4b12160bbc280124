"""The fast actor renderer (issue 30) against the one it replaced
(``bench/actors_reference.py``): on the exact (small actor) path the same pixels, grey
levels and hit fields, bit for bit; on the half-resolution (large actor) path, which
interpolates every pixel whose four samples lie on one smooth surface and casts only the
pixels at outlines, part boundaries, creases and seams exactly (the old one cast a band
about four times as wide), the same pixels (the outline pixel for pixel) and grey levels
within a fraction of a level -- with sensor noise, for a person, a machine and the hi-vis
strips."""

from __future__ import annotations

import importlib.util
import pickle
from pathlib import Path

import numpy as np
import pytest

from vio_gym.data.synthetic.actors import ActorHits, _wrap, cast_actor
from vio_gym.env import VioEnv
from vio_gym.wrappers import Occlusion
from vio_gym.wrappers.occluder_actor import camera_view

_SPEC = importlib.util.spec_from_file_location(
    "actors_reference", Path(__file__).resolve().parents[1] / "bench" / "actors_reference.py")
reference = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(reference)


def tunnel(**kwargs) -> Occlusion:
    env = Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), **kwargs)
    env.reset(seed=0)
    return env


def both(env, k: int):
    """Per camera, (new hits, new values, old hits, old values) of the actor at frame ``k``
    (sensor noise drawn from the same seed for both)."""
    seq = env.unwrapped.sequence
    _, prims = env.actor_pose(k)
    T = seq.motion.pose(np.array([seq.frame_times[k]]))[0]
    out = []
    for c, r in enumerate(seq._get_renderers()):
        new = r.render_actor(T, prims, env.materials, np.random.default_rng([7, k, c]))
        old = reference.render_actor(r, T, prims, env.materials, np.random.default_rng([7, k, c]))
        out.append((*new, *old))
    return out


def assert_same(hits: ActorHits, old: ActorHits) -> None:
    np.testing.assert_array_equal(hits.index, old.index)
    for name in ("t", "normal", "tu", "tv", "material"):
        np.testing.assert_array_equal(getattr(hits, name), getattr(old, name), err_msg=name)
    for a, b in zip(hits.extra, old.extra, strict=True):
        np.testing.assert_array_equal(a, b)


def assert_close(hits: ActorHits, old: ActorHits) -> tuple[np.ndarray, np.ndarray]:
    """The same pixels (but for a few, in the image's first or last row or column, where the
    new renderer casts exactly what the old one interpolated from beyond its outermost
    samples) with fields that differ only where the old renderer cast exactly what the new one
    interpolates on a smooth surface: rarely, and little. Returns the positions of the
    pixels both drew in each."""
    differ = np.setxor1d(hits.index, old.index)
    assert differ.size <= 1e-3 * old.index.size
    assert np.all((differ // 720 == 0) | (differ // 720 == 539) | (differ % 720 == 0) | (differ % 720 == 719))
    _, ia, ib = np.intersect1d(hits.index, old.index, assume_unique=True, return_indices=True)
    hits, old = _pick(hits, ia), _pick(old, ib)
    rel = np.abs(hits.t - old.t) / old.t
    assert np.percentile(rel, 99.9) < 5e-3  # (the interior: interpolated, as before)
    # another part: a face seen edge-on, whose exact rays may slip past it (a line of pixels)
    assert np.mean(rel > 0.03) < 1e-3
    cos = (hits.normal * old.normal).sum(axis=0)
    assert np.percentile(cos, 0.1) > 0.999
    for name in ("tu", "tv"):
        d = np.abs(getattr(hits, name) - getattr(old, name))
        assert np.mean(d > 1e-3) < 0.01, name  # texture coordinates: the same almost everywhere
    assert np.mean(hits.material != old.material) < 1e-3
    return ia, ib


def _pick(hits: ActorHits, i: np.ndarray) -> ActorHits:
    return ActorHits(hits.index[i], hits.t[i], hits.normal[:, i], hits.tu[i], hits.tv[i], hits.material[i],
                     tuple(e[i] for e in hits.extra))


def assert_values_close(values: np.ndarray, old: np.ndarray, same_outline: bool) -> None:
    d = np.abs(values.astype(int) - old.astype(int))
    if same_outline:  # (else the sensor noise, drawn in pixel order, is shifted past a differing pixel)
        assert d.mean() < 0.1 and np.percentile(d, 99.9) <= 5


@pytest.mark.parametrize("rate, footprint, style", [
    (0.0335, "person", "rendered"),  # exact per-pixel path
    (0.3, "machine", "rendered"),  # half-resolution path
    pytest.param(0.3, "person", "hivis", marks=pytest.mark.slow),  # retro-reflective strips
    pytest.param(0.6, "machine", "rendered", marks=pytest.mark.slow),
    pytest.param(0.9, "machine", "hivis", marks=pytest.mark.slow),
])
def test_fast_renderer_draws_what_the_old_one_drew(rate, footprint, style):
    env = tunnel(rate=rate, style=style, footprint=footprint)
    exact = rate * 720 * 540 < 0.1 * 720 * 540  # a small actor: cast per pixel, bit for bit
    for k in (0, 23):
        for hits, values, old_hits, old_values in both(env, k):
            assert old_hits.index.size > 0.5 * rate * 720 * 540
            if exact:
                np.testing.assert_array_equal(values, old_values)
                assert_same(hits, old_hits)
            else:
                ia, ib = assert_close(hits, old_hits)
                assert_values_close(values[ia], old_values[ib], ia.size == old_hits.index.size == hits.index.size)


def test_fast_cast_without_attributes_matches_the_old_cast():
    """The matched style's cast (no depth test, no attributes: surfaces when first read)."""
    env = tunnel(rate=0.3, style="matched", footprint="machine")
    cam = env.true_calibration.cameras[0]
    view = camera_view(cam)
    _, prims = env.actor_pose(5)
    hits = cast_actor(prims, view)
    old = reference.cast_actor(prims, view)
    assert hits.index.size > 0.25 * cam.width * cam.height
    assert_close(hits, old)


def test_hits_pickle_with_their_fields():
    env = tunnel(rate=0.3, style="rendered", footprint="machine")
    hits, _, old_hits, _ = both(env, 3)[0]
    copy = pickle.loads(pickle.dumps(hits))
    assert_same(copy, hits)
    assert_close(copy, old_hits)


def test_power_of_two_wrap_is_np_mod_bit_for_bit():
    rng = np.random.default_rng(0)
    for scale in (1e-6, 1.0, 600.0, 1e7, 1e12):
        v = (rng.standard_normal(100_000) * scale).astype(np.float32)
        v = np.concatenate([v, np.float32([-512.0, -0.0, 0.0, 512.0, -1e-8, 1024.0, -511.99997])])
        np.testing.assert_array_equal(_wrap(v, 512).view(np.int32), np.mod(v, np.float32(512)).view(np.int32))
    v = np.float32([-3.5, 2.0, 700.25])
    np.testing.assert_array_equal(_wrap(v, 600), np.mod(v, np.float32(600)))


def test_half_resolution_path_casts_only_a_narrow_band_exactly(monkeypatch, tmp_path):
    """Of a 30 % machine, the pixels cast from their own rays are those at its outline, part
    boundaries, creases and seams: about a tenth of its pixels (the 3x3-dilated band of the
    old renderer was about a fifth), and every one of them is needed: the others, interpolated,
    equal the old renderer's to a fraction of a grey level (test above)."""
    import vio_gym.data.synthetic.actors as actors

    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))  # (key views not yet stored by another test)
    env = tunnel(rate=0.3, style="rendered", footprint="machine")
    counted: list[int] = []
    nearest_at = actors._nearest_at

    def counting(prims, rays, pixels, boxes):
        counted.append(pixels.size)
        return nearest_at(prims, rays, pixels, boxes)

    monkeypatch.setattr(actors, "_nearest_at", counting)
    layers = env.layers_at(7)
    drawn = sum(h.index.size for h, _ in layers)
    assert len(counted) == 2  # both cameras on the half-resolution path
    assert 0.02 < sum(counted) / drawn < 0.15
