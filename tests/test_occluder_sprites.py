"""The rendered actor drawn from key views (``ActorSprites``): the warp against the exact
caster on the same frames (outline, grey levels, disparity), the warp's geometry, the key
poses' decomposition of the actor's motion, and independence of the order frames are drawn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vio_gym.data.synthetic.actors import Machine, Person
from vio_gym.env import VioEnv
from vio_gym.geometry import inv_T
from vio_gym.wrappers import Occlusion
from vio_gym.wrappers.occluder_actor import KEY_MARGIN, SPRITE_PHASES, sprite_pose, sprite_state

RIG = Path(__file__).resolve().parents[1] / "scenarios" / "rigs" / "alphasense_core.yaml"


def tunnel(rig: bool = False, **kwargs) -> Occlusion:
    options = {"duration": 20.0}
    if rig:
        options["calibration"] = str(RIG)
    return Occlusion(VioEnv("synthetic/tunnel", sequence_options=options), **kwargs)


def exact_and_warped(env: Occlusion, k: int, at_key_phase: bool = False) -> list:
    """Per camera, noise-free: (mask, grey) of the exact caster and of the key views, (H, W);
    ``at_key_phase``: the exact cast of the actor at its key view's gait phase (so the two
    differ by the warp alone, not by the phase the key view rounds to)."""
    seq = env.unwrapped.sequence
    T_W_A, prims = env.actor_pose(k)
    if at_key_phase:
        env._sprite_layers(k, noise=False)
        m = env.motion
        phase, T_A_K = sprite_state(env.actor, m.gait_distance(k))
        i, _ = env._sprites.nearest(phase, m.lateral(k))
        prims = sprite_pose(env.actor, i / SPRITE_PHASES).transformed(T_W_A @ T_A_K)
    T_W_B = seq.pose(np.array([float(seq.frame_times[k])]))[0]
    out = []
    for r, layer in zip(seq.actor_renderers(), env._sprite_layers(k, noise=False)):
        H, W = r.cam.height, r.cam.width
        hits, values = r.render_actor(T_W_B, prims, env.materials, None)
        exact_m = np.zeros(H * W, bool)
        exact_m[hits.index] = True
        exact_v = np.zeros(H * W, np.int16)
        exact_v[hits.index] = values
        h, v = layer.hits(), layer.pixel_values()
        warped_m = np.zeros(H * W, bool)
        warped_m[h.index] = True
        warped_v = np.zeros(H * W, np.int16)
        warped_v[h.index] = v
        out.append((exact_m.reshape(H, W), exact_v.reshape(H, W), warped_m.reshape(H, W), warped_v.reshape(H, W)))
    return out


@pytest.mark.parametrize("rate, rig", [(0.1, False), (0.3, False),
                                       pytest.param(0.1, True, marks=pytest.mark.slow),
                                       pytest.param(0.6, True, marks=pytest.mark.slow)])
def test_warped_key_view_matches_the_exact_cast(rate, rig):
    env = tunnel(rig=rig, rate=rate, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    for k in (7, 93):  # mid-stride, mid-wander; and later in the drift
        for cam, (em, ev, wm, wv) in enumerate(exact_and_warped(env, k)):
            iou = (em & wm).sum() / (em | wm).sum()
            assert iou > 0.93, (k, cam, iou)
            both = em & wm
            # the same look: mean level within 2 %, per-pixel noise-free difference small (the
            # texture lands within a pixel of where the exact cast puts it)
            assert abs(ev[em].mean() - wv[wm].mean()) < 0.02 * ev[em].mean()
            assert np.abs(ev[both] - wv[both]).mean() < 8.0
            assert abs(ev[em].std() - wv[wm].std()) < 0.05 * ev[em].std()
            # where it stands: its centroid within 3 px of the exact one's (camera 1: the
            # disparity; a swinging foot is where the key view's phase, within 1/64 of a
            # stride, puts it)
            ye, xe = np.nonzero(em)
            yw, xw = np.nonzero(wm)
            assert abs(xe.mean() - xw.mean()) < 3.0 and abs(ye.mean() - yw.mean()) < 3.0


@pytest.mark.parametrize("rate", [0.1, 0.6])
def test_warp_alone_puts_every_part_where_the_exact_cast_does(rate):
    env = tunnel(rate=rate, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    for k in (7, 50):
        for cam, (em, _, wm, _) in enumerate(exact_and_warped(env, k, at_key_phase=True)):
            assert (em & wm).sum() / (em | wm).sum() > 0.95, (k, cam)
            ye, xe = np.nonzero(em)
            yw, xw = np.nonzero(wm)
            assert abs(xe.mean() - xw.mean()) < 1.0 and abs(ye.mean() - yw.mean()) < 1.0
            rows_e, rows_w = np.nonzero(em.any(axis=1))[0], np.nonzero(wm.any(axis=1))[0]
            assert abs(int(rows_e.max()) - int(rows_w.max())) <= 2  # the feet on the floor


def test_warp_of_the_key_pose_is_the_identity():
    env = tunnel(rate=0.1, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    env.draw(0, {"cam0": env.unwrapped.sequence.images(0)[0], "cam1": env.unwrapped.sequence.images(0)[1]})
    sprites = env._sprites
    for cam in (0, 1):
        k = sprites.key(0, 3, cam)
        crop = (100, 300, 200, 400)  # frame pixels; the key's camera is the frame's widened by KEY_MARGIN
        mapping = sprites._mapping(cam, k, np.eye(4), crop)
        v, u = np.mgrid[0:200, 0:200]
        assert np.abs(mapping[..., 0] - (u + crop[2] + KEY_MARGIN - k.crop[2])).max() < 0.02
        assert np.abs(mapping[..., 1] - (v + crop[0] + KEY_MARGIN - k.crop[0])).max() < 0.02


@pytest.mark.parametrize("actor", [Person(), Machine(stripes=True)])
def test_key_pose_and_its_rigid_motion_make_the_actors_pose(actor):
    for distance in (0.0, 0.41, 3.7, 12.9):
        phase, T_A_K = sprite_state(actor, distance)
        assert 0.0 <= phase < 1.0
        exact = actor.pose(0.0, distance)
        keyed = sprite_pose(actor, phase).transformed(T_A_K)
        body = exact.kind != 3  # the machine's wheels rock with its body in the key view
        if actor.kind == "person":
            body[:] = True
        np.testing.assert_allclose(keyed.c[body], exact.c[body], atol=1e-9)
        np.testing.assert_allclose(keyed.R[body], exact.R[body], atol=1e-9)
        # the wheels, where the body's rock moves them: by at most a few millimetres
        assert np.abs(keyed.c - exact.c).max() < 0.01


def test_drawing_order_does_not_change_a_frame():
    def frames(order):
        env = tunnel(rate=0.1, dynamics=2.0, style="rendered")
        env.reset(seed=3)
        seq = env.unwrapped.sequence
        out = {}
        for k in order:
            clean = dict(zip(("cam0", "cam1"), seq.images(k)))
            out[k] = env.draw(k, clean)
        return out

    a, b = frames([5, 40, 41]), frames([41, 40, 5, 5])
    for k in (5, 40, 41):
        for cam in ("cam0", "cam1"):
            np.testing.assert_array_equal(a[k][cam], b[k][cam])


def test_key_views_are_shared_by_frames_of_one_phase_and_wander():
    env = tunnel(rate=0.0335, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    for k in range(0, 120, 3):
        env._sprite_layers(k, noise=False)
    sprites = env._sprites
    made = sprites.rendered + sprites.loaded  # (rendered, or read from the store another test filled)
    assert 0 < made <= SPRITE_PHASES * sprites.n_wander
    assert made < 40  # 40 frames: some share a key view
    # a frame's relative pose to its key is a small motion: a few centimetres
    m = env.motion
    key = sprites.nearest(*sprite_state(env.actor, m.gait_distance(60))[:1], m.lateral(60))
    T_W_A, _ = env.actor_pose(60)
    T_W_B = seq.pose(np.array([float(seq.frame_times[60])]))[0]
    T_C_A = inv_T(T_W_B @ seq.actor_renderers()[0].cam.T_B_C) @ T_W_A
    residual = sprites.key_pose(key[1]) @ inv_T(T_C_A)
    assert np.linalg.norm(residual[:3, 3]) < 0.1


def test_a_pickled_occluder_makes_its_key_views_again():
    import pickle

    env = tunnel(rate=0.0335, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    clean = dict(zip(("cam0", "cam1"), seq.images(4)))
    first = env.draw(4, clean)
    copy = pickle.loads(pickle.dumps(env))
    assert copy._sprites is None
    again = copy.draw(4, clean)
    for cam in ("cam0", "cam1"):
        np.testing.assert_array_equal(first[cam], again[cam])


def _drawn(env: Occlusion, frames) -> list:
    """Per frame: both images, camera 0's mask, and the distance and material of camera 1's
    actor pixels (what estimators, metrics and benches read of a drawn frame)."""
    seq = env.unwrapped.sequence
    out = []
    for k in frames:
        obs = env.draw(k, dict(zip(("cam0", "cam1"), seq.images(k))))
        hits = env.layers[1][0]
        out.append([obs["cam0"].copy(), obs["cam1"].copy(), env.occluder_mask(0).copy(), hits.t.copy(),
                    hits.material.copy()])
    return out


def _store_folders(root: Path) -> list:
    return sorted(p for p in (root / "actor_keys").iterdir()) if (root / "actor_keys").is_dir() else []


def test_key_views_read_from_the_store_draw_the_same_frames_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))
    frames = (0, 7, 16)

    def env(cache: bool, dynamics: float = 1.0) -> Occlusion:
        e = Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0, "cache": cache}),
                      rate=0.1, dynamics=dynamics, style="rendered")
        e.reset(seed=0)
        return e

    alone = env(cache=False)  # no store: every key view rendered in this process
    reference = _drawn(alone, frames)
    assert alone._sprites.store() is None and alone._sprites.loaded == 0
    assert _store_folders(tmp_path / "cache") == []
    first = env(cache=True)  # renders them and stores them
    got = _drawn(first, frames)
    assert first._sprites.rendered == alone._sprites.rendered > 0 and first._sprites.loaded == 0
    assert len(_store_folders(tmp_path / "cache")) == 1
    again = env(cache=True)  # reads every one back
    got_again = _drawn(again, frames)
    assert again._sprites.rendered == 0 and again._sprites.loaded == alone._sprites.rendered
    # another d walks the actor at another pace through the same key views (one entry)
    faster = env(cache=True, dynamics=5.0)
    _drawn(faster, frames)
    assert faster._sprites.loaded > 0
    assert len(_store_folders(tmp_path / "cache")) == 1
    for a, b, c in zip(reference, got, got_again):
        for x, y, z in zip(a, b, c):
            assert np.array_equal(x, y) and np.array_equal(x, z)
    # the stored arrays are the store's read-only memory, not copies
    k = next(iter(again._sprites._keys.values()))
    assert not k.signal.flags.writeable


def test_a_stored_key_view_of_other_primitives_or_cut_short_is_rendered_again():
    from vio_gym.wrappers.occluder_actor import _key_record, _prims_digest, _read_keys

    env = tunnel(rate=0.1, dynamics=1.0, style="rendered")
    env.reset(seed=0)
    env._sprite_layers(0, noise=False)
    sprites = env._sprites
    (i, j, _), _ = next(iter(sprites._keys.items()))
    keys = [sprites._keys[(i, j, c)] for c in range(2)]
    prims = sprite_pose(env.actor, i / SPRITE_PHASES).transformed(sprites.T_B_C0 @ sprites.key_pose(j))
    digest = _prims_digest(prims)
    record = np.frombuffer(_key_record(keys, digest) + bytes(64), np.uint8)
    back = _read_keys(record, digest, 2)
    for k, b in zip(keys, back):
        assert k.crop == b.crop and np.array_equal(k.plane, b.plane)
        for name in ("signal", "t", "code", "t_hi"):
            a, c = getattr(k, name), getattr(b, name)
            assert a.dtype == c.dtype and np.array_equal(a, c)
    # a record of another actor's pose (its digest), a foreign one, or one cut short: none
    other = _prims_digest(sprite_pose(env.actor, (i + 1) / SPRITE_PHASES))
    assert _read_keys(record, other, 2) is None
    assert _read_keys(np.zeros(record.size, np.uint8), digest, 2) is None
    assert _read_keys(record[: record.size // 3], digest, 2) is None


def test_an_unusable_cache_folder_leaves_the_key_views_in_memory(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("a folder of the user's")
    monkeypatch.setenv("VIO_GYM_CACHE", str(mine))
    env = Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), rate=0.1, dynamics=1.0,
                    style="rendered")
    with pytest.warns(UserWarning, match="frame cache unavailable"):
        env.reset(seed=0)
        _drawn(env, [0, 1])
    assert env._sprites.store() is None and env._sprites.rendered > 0
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]


def test_a_store_entry_of_another_layout_is_left_alone_and_the_keys_rendered(tmp_path, monkeypatch):
    import vio_gym.wrappers.occluder_actor as oa

    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))

    def env() -> Occlusion:
        e = Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), rate=0.1, dynamics=1.0,
                      style="rendered")
        e.reset(seed=0)
        return e

    first = env()
    reference = _drawn(first, [3])
    (entry,) = _store_folders(tmp_path / "cache")
    before = {p.name: p.stat().st_mtime_ns for p in entry.iterdir()}
    size = oa._record_bytes
    monkeypatch.setattr(oa, "_record_bytes", lambda renderers: size(renderers) + 8)  # as a later layout would
    with pytest.warns(UserWarning, match="rendered in every run"):  # (at reset: it draws frame 0)
        other = env()
    got = _drawn(other, [3])
    assert other._sprites.store() is None and other._sprites.rendered > 0
    assert {p.name: p.stat().st_mtime_ns for p in entry.iterdir()} == before  # not written
    for a, b in zip(reference[0], got[0]):
        assert np.array_equal(a, b)
