"""The occluder as an actor: a person or a machine rendered in the drift (``rendered``) or
drawn to match the frame it covers (``matched``) -- its size in the world, occlusion by
depth, stereo disparity, the d = F_mask / F_dataset clock, and determinism."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.data.synthetic.actors import (
    BOX,
    STRIDE,
    Machine,
    Person,
    Primitives,
    View,
    cast_actor,
)
from vio_gym.env import VioEnv
from vio_gym.errors import PerturbationError
from vio_gym.geometry import inv_T
from vio_gym.wrappers import Occlusion
from vio_gym.wrappers.occluder_actor import (
    WALKING_PACE,
    ActorMotion,
    camera_view,
    hold_frames,
    own_updates,
)
from vio_gym.wrappers.testing import rollout, tiny_env, truth_action

PAPER_DYNAMICS = [0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20]


def tunnel(**kwargs) -> Occlusion:
    return Occlusion(VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0}), **kwargs)


def step_to(env, obs, k: int):
    while env.frame_index < k:
        obs, *_ = env.step(truth_action(env, float(obs["t"])))
    return obs


# -- the actors themselves -------------------------------------------------------------------
def test_person_is_1_75_m_tall_on_the_floor_through_its_gait():
    person = Person()
    for q in range(24):
        lo, hi = person.pose(0.0, q * STRIDE / 24).extent()
        assert lo[2] == pytest.approx(0.0, abs=0.015)  # a foot on the floor (heel rise < 1.5 cm)
        assert 1.70 <= hi[2] - lo[2] <= 1.78


def test_machine_is_2_5_m_wide():
    lo, hi = Machine().pose(0.0, 3.0).extent()
    assert hi[1] - lo[1] == pytest.approx(2.5, abs=0.03)
    assert lo[2] == pytest.approx(0.0, abs=1e-9)  # on its tyres
    assert hi[2] - lo[2] == pytest.approx(2.45, abs=0.03)


def test_stance_foot_moves_back_at_the_walking_pace_relative_to_the_hip():
    # relative to the hips the planted foot slides backward by exactly the distance walked
    person = Person()
    a = person.foot_path(0.1)[0]
    b = person.foot_path(0.1 + 0.2 / STRIDE)[0]
    assert a - b == pytest.approx(0.2, abs=1e-12)


def test_ray_cast_of_a_box_hits_where_it_is():
    prims = Primitives(kind=np.array([BOX], np.int8), R=np.eye(3)[None], c=np.array([[0.0, 0.0, 5.0]]),
                       size=np.array([[1.0, 0.5, 0.5]]), material=np.zeros(1, np.int8), tex=np.zeros((1, 2)))
    cam = tiny_env(width=160, height=120).unwrapped.sequence.calibration.cameras[0]
    hits = cast_actor(prims, camera_view(cam))
    rays = camera_view(cam).rays.reshape(3, -1)[:, hits.index]
    z = hits.t * rays[2]
    np.testing.assert_allclose(z, 4.5, atol=1e-4)  # its near face at z = 5 - 0.5
    np.testing.assert_allclose(hits.normal, np.array([[0.0], [0.0], [-1.0]]) * np.ones((1, hits.index.size)),
                               atol=1e-5)


# -- rendered in the drift -------------------------------------------------------------------
@pytest.mark.parametrize("rate", [0.0335, 0.1, 0.2, 0.3])
def test_rendered_person_is_1_6_to_1_9_m_tall_in_the_world_at_every_rate(rate):
    # its size is fixed in the world; the rate sets how far away it stands
    env = tunnel(rate=rate, dynamics=1.0, style="rendered", footprint="person")
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    distances = []
    for k in range(0, 400, 13):  # the whole 20 s, through its gait
        T_W_A, prims = env.actor_pose(k)
        lo, hi = prims.extent()
        assert lo[2] == pytest.approx(0.0, abs=0.015)  # it stands on the drift's floor (z = 0)
        assert 1.6 <= hi[2] - lo[2] <= 1.9
        T_W_C = seq.pose(float(seq.frame_times[k])) @ seq.calibration.cameras[0].T_B_C
        distances.append(np.linalg.norm((inv_T(T_W_C) @ T_W_A)[[0, 2], 3]))
    assert np.ptp(distances) < 0.15  # it keeps its distance from the robot (+- its wander)
    assert env.distance > (0.3 if rate < 0.3 else 0.1)


def test_nearer_means_larger():
    d = [tunnel(rate=r, style="rendered", footprint="person") for r in (0.0335, 0.1, 0.2)]
    for env in d:
        env.reset(seed=0)
    assert d[0].distance > d[1].distance > d[2].distance
    # a 3.35 % person is about 2.3 m away with this 92-degree lens, a 20 % one under 1 m
    assert 2.0 < d[0].distance < 2.6 and d[2].distance < 1.0


def test_a_person_cannot_cover_nine_tenths_of_a_wide_lens():
    env = tunnel(rate=0.9, style="rendered", footprint="person")
    with pytest.raises(PerturbationError, match="a person covers at most") as err:
        env.reset(seed=0)
    assert err.value.field == "[0] Occlusion.rate"


@pytest.mark.parametrize(("rate", "footprint"), [
    (0.0335, "person"), (0.1, "person"),
    pytest.param(0.3, "machine", marks=pytest.mark.slow), pytest.param(0.6, "machine", marks=pytest.mark.slow)])
def test_rendered_occluder_covers_the_requested_fraction_on_average(rate, footprint):
    env = tunnel(rate=rate, dynamics=1.0, style="rendered", footprint=footprint)
    env.reset(seed=0)
    covered = []
    for k in range(0, 200, 20):  # over 10 s of walking, swaying and bending drift
        hits, _ = env.layers_at(k)[0]
        covered.append(hits.index.size / (720 * 540))
    assert env.coverage_reference == pytest.approx(rate, rel=0.01)  # at the reference pose
    assert np.mean(covered) == pytest.approx(rate, rel=0.1)  # walking, swaying, in the drift


@pytest.mark.parametrize("rate", [pytest.param(0.0335, marks=pytest.mark.slow), 0.1, 0.3,
                                  pytest.param(0.6, marks=pytest.mark.slow)])
def test_no_occluded_pixel_has_scene_depth_below_the_occluders(rate):
    env = tunnel(rate=rate, dynamics=5.0, style="rendered")
    obs, _ = env.reset(seed=0)
    seq = env.unwrapped.sequence
    for cam in (0, 1):
        mask, z_occ = env.occluder_mask(cam), env.occluder_depth(cam)
        assert mask.any()
        assert np.all(z_occ[mask] < seq.depth(0, cam)[mask])
        # and it is drawn exactly there: its pixels differ from the clean frame
        clean = seq.images(0)[cam]
        assert np.mean(obs[f"cam{cam}"][mask] != clean[mask]) > 0.9
        np.testing.assert_array_equal(obs[f"cam{cam}"][~mask], clean[~mask])
    for k in (9, 30, 170):  # later, in the drift's bends
        for cam, (hits, _) in enumerate(env.layers_at(k)):
            rays = camera_view(seq.calibration.cameras[cam]).rays.reshape(3, -1)
            assert np.all(hits.t * rays[2, hits.index] < seq.depth(k, cam).ravel()[hits.index])


def test_the_drift_hides_the_part_of_an_actor_behind_its_wall():
    # a 4 m wide slab across the drift at 3 m: its ends are inside the rock, which must hide them
    env = tunnel(rate=0.1, style="rendered")
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    r = seq._get_renderers()[0]
    T_W_B = seq.pose(0.0)
    T_W_C = T_W_B @ r.cam.T_B_C
    slab = Primitives(kind=np.array([BOX], np.int8), R=np.eye(3)[None],
                      c=(T_W_C @ np.array([0.0, 0.0, 3.0, 1.0]))[None, :3],
                      size=np.array([[0.1, 5.0, 1.0]]), material=np.zeros(1, np.int8), tex=np.zeros((1, 2)))
    seen = r.actor_hits(T_W_B, slab)
    bare = cast_actor(slab.transformed(inv_T(T_W_C)), View(r.cam, r.rays.reshape(3, r.cam.height, r.cam.width)))
    z_scene = seq.depth(0, 0).ravel()
    z_slab = bare.t * r.rays[2, bare.index]
    behind = bare.index[z_scene[bare.index] < z_slab]
    assert behind.size > 1000  # the test means something: part of the slab is in the rock
    assert np.intersect1d(seen.index, behind).size == 0
    in_front = bare.index[z_scene[bare.index] > z_slab * 1.01]
    assert np.isin(in_front, seen.index).all()


@pytest.mark.parametrize(("rate", "style"), [(0.1, "rendered"), (0.3, "rendered"), (0.1, "matched"),
                                             (0.3, "matched")])
def test_stereo_disparity_matches_depth(rate, style):
    env = tunnel(rate=rate, dynamics=1.0, style=style)
    obs, _ = env.reset(seed=0)
    obs = step_to(env, obs, 5)
    cal = env.unwrapped.sequence.calibration
    c0, c1 = cal.cameras[0], cal.cameras[1]
    mask0, z0 = env.occluder_mask(0), env.occluder_depth(0)
    mask1, z1 = env.occluder_mask(1), env.occluder_depth(1)
    v, u = np.nonzero(mask0)
    xy = c0.undistort_points(np.column_stack([u, v]).astype(float))
    P0 = np.column_stack([xy * z0[v, u][:, None], z0[v, u], np.ones(u.size)])
    P1 = (np.linalg.solve(c1.T_B_C, c0.T_B_C) @ P0.T).T[:, :3]
    uv1, ok = c1.project(P1)
    u1, v1 = np.rint(uv1[ok]).astype(int).T
    seen = mask1[v1, u1]
    assert seen.mean() > 0.97  # camera 1 sees the occluder where its depth puts it
    # ... at that depth (but where one of its parts hides another in one view only)
    agree = np.abs(z1[v1, u1][seen] - P1[ok, 2][seen]) < 0.02 * P1[ok, 2][seen]
    assert agree.mean() > 0.97
    # rectified-rig check: u0 - u1 = f b / Z (within distortion)
    disparity = np.median(u[ok][seen] - uv1[ok, 0][seen])
    assert disparity == pytest.approx(c0.intrinsics[0] * cal.baseline / np.median(z0[mask0]), rel=0.08)


def test_half_resolution_rendering_agrees_with_the_exact_one(monkeypatch):
    import vio_gym.data.synthetic.actors as actors

    env = tunnel(rate=0.6, style="rendered")
    env.reset(seed=0)
    seq = env.unwrapped.sequence
    _, prims = env.actor_pose(0)
    r = seq._get_renderers()[0]
    T = seq.pose(0.0)
    hits, values = r.render_actor(T, prims, env.materials, None)
    monkeypatch.setattr(actors, "_EXACT_AREA", 10**12)
    hits_x, values_x = r.render_actor(T, prims, env.materials, None)
    np.testing.assert_array_equal(hits.index, hits_x.index)  # the same silhouette, pixel for pixel
    diff = np.abs(values.astype(int) - values_x.astype(int))
    assert diff.mean() < 0.5 and np.percentile(diff, 99.9) <= 12


# -- dynamics: d = F_mask / F_dataset ---------------------------------------------------------
@pytest.mark.parametrize("d", PAPER_DYNAMICS)
def test_own_clock_advances_by_d_dataset_frames_per_camera_frame(d):
    motion = ActorMotion(dynamics=d, frame_rate=20.0, pace=1.0, wander=0.15)
    taus = np.array([motion.tau(k) for k in range(401)])
    assert taus[400] == pytest.approx(own_updates(400, d) / 20.0)
    assert taus[400] == pytest.approx(d * 400 / 20.0, abs=1 / 20.0)
    if d < 1:
        changes = np.flatnonzero(np.diff(taus)) + 1
        assert np.all(np.diff(changes) == hold_frames(d))


def test_d_0_05_freezes_the_occluder_for_20_frames():
    assert hold_frames(0.05) == 20
    env = tunnel(rate=0.1, dynamics=0.05, style="rendered")
    obs, _ = env.reset(seed=0)
    own = []
    for k in range(0, 22):
        obs = step_to(env, obs, k)
        T, prims = env.actor_pose(k)
        own.append(prims.transformed(inv_T(T)).c)  # its parts in its own frame
    for k in range(1, 20):
        np.testing.assert_allclose(own[k], own[0], rtol=0, atol=1e-9)  # frozen: its gait and its wander
    assert np.abs(own[20] - own[19]).max() > 1e-3  # one step at frame 20
    np.testing.assert_allclose(own[21], own[20], rtol=0, atol=1e-9)
    # frozen relative to the robot, not in the world: it keeps its distance meanwhile


def test_matched_occluder_at_d_0_05_keeps_its_outline_for_20_frames():
    env = Occlusion(tiny_env(frames=25, width=160, height=120), rate=0.2, dynamics=0.05, style="matched")
    frames, _ = rollout(env, seed=0)
    masks = []
    env.reset(seed=0)
    for k in range(22):
        if k:
            env.step(truth_action(env, float(frames[k - 1]["t"])))
        masks.append(env.occluder_mask(0))
    assert all(np.array_equal(m, masks[0]) for m in masks[1:20])
    assert not np.array_equal(masks[20], masks[19])


@pytest.mark.parametrize("d", [0.5, 1.0, 2.0, 5.0])
def test_d_scales_the_occluders_own_speed_in_the_world(d):
    # the stance foot slides back relative to the hips at d times the walking pace, and the
    # lateral wander runs d times as fast; the distance to the robot is not scaled
    env = tunnel(rate=0.0335, dynamics=d, style="rendered", footprint="person")
    env.reset(seed=0)
    pace = env.motion.pace
    seq = env.unwrapped.sequence
    assert pace == pytest.approx(seq.ground_truth.path_length() / 20.0, rel=1e-9)  # the robot's mean speed
    assert 0.5 <= pace <= 1.0
    frames = range(0, 41, 2) if d < 1 else range(41)
    walked = np.array([env.motion.distance(k) for k in frames])
    times = np.array([seq.frame_times[k] for k in frames])
    speed = np.polyfit(times, walked, 1)[0]  # metres walked per second of camera time
    assert speed == pytest.approx(d * pace, rel=0.06 if d < 1 else 1e-6)
    lateral = [env.motion.lateral(k) for k in range(41)]
    ref = ActorMotion(1.0, 20.0, pace, env.motion.wander, env.motion.phase)
    expected = [ref.lateral(own_updates(k, d)) for k in range(41)]  # d frames of motion per frame
    np.testing.assert_allclose(lateral, expected, atol=1e-12)


def test_without_moving_ground_truth_the_pace_is_a_walking_pace():
    env = Occlusion(tiny_env(frames=4), rate=0.2, style="matched")  # tiny_env moves at 0.5 m/s
    env.reset(seed=0)
    assert env.motion.pace == pytest.approx(0.5, rel=1e-6)
    from vio_gym.data.memory import ArraySequence

    seq = tiny_env(frames=4).unwrapped.sequence
    still = ArraySequence(seq.frame_times, np.stack([np.stack(seq.images(k)) for k in range(len(seq))]),
                          seq.imu, seq.calibration,
                          type(seq.ground_truth)(seq.ground_truth.t, np.repeat(seq.ground_truth.T[:1], 4, axis=0)),
                          id="memory/still")
    env = Occlusion(VioEnv(still), rate=0.2, style="matched")
    env.reset(seed=0)
    assert env.motion.pace == WALKING_PACE == 1.4


# -- identity and determinism ------------------------------------------------------------------
@pytest.mark.parametrize("style", ["auto", "rendered", "hivis", "matched"])
def test_zero_rate_is_bit_identical_to_the_unwrapped_tunnel(style):
    base = VioEnv("synthetic/tunnel", sequence_options={"duration": 20.0})
    plain, _ = rollout(base, seed=3, steps=4)
    wrapped, _ = rollout(tunnel(rate=0.0, dynamics=20.0, style=style), seed=3, steps=4)
    for a, b in zip(plain, wrapped):
        assert all(np.array_equal(a[key], b[key]) for key in a)


@pytest.mark.parametrize("style", ["rendered", "hivis", "matched"])
def test_same_seed_same_actor_bit_for_bit(style):
    def images(seed):
        frames, _ = rollout(tunnel(rate=0.1, dynamics=2.0, style=style), seed=seed, steps=3)
        return [f[c] for f in frames for c in ("cam0", "cam1")]

    a, b, c = images(0), images(0), images(1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_auto_style_is_rendered_with_geometry_and_matched_without():
    env = tunnel(rate=0.1)
    env.reset(seed=0)
    assert env.drawn == "rendered"
    env = Occlusion(tiny_env(), rate=0.1)
    env.reset(seed=0)
    assert env.drawn == "matched"


def test_hivis_strips_are_lit_up_by_the_headlamp():
    from vio_gym.data.synthetic.actors import STRIP

    values = {}
    for style in ("rendered", "hivis"):
        env = tunnel(rate=0.0335, style=style, footprint="person")
        obs, _ = env.reset(seed=0)
        hits, vals = env.layers[0]
        values[style] = (hits.material, vals)
    material, vals = values["hivis"]
    strip = material == STRIP
    assert strip.sum() > 100
    assert vals[strip].mean() > 250  # retro-reflective tape saturates under a coaxial lamp
    assert vals[strip].mean() > values["rendered"][1].mean() + 60


def test_the_occlusion_tunnel_scenario_is_the_grid_of_the_issue():
    from pathlib import Path

    from vio_gym.sweep.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    s = load_scenario(root / "scenarios" / "occlusion_tunnel.yaml", check_estimators=False)
    runs = [sp for sp in s.expand() if sp.tags.get("protocol") == "occlusion"]
    assert {sp.estimator for sp in runs} == {"orbslam3", "openvins", "msckf", "sliding_window"}
    assert len(runs) == 4 * 5 * 4
    assert sorted({sp.tags["axes"]["rate"] for sp in runs}) == [3.35, 10, 30, 60, 90]
    assert sorted({sp.tags["axes"]["dynamics"] for sp in runs}) == [0.1, 1, 5, 20]
    first = dict(runs[0].perturbations[0])
    assert first == {"name": "Occlusion", "rate": 0.0335, "dynamics": 0.1, "style": "rendered"}
    assert dict(runs[0].sequence_options) == {"duration": 20.0} and runs[0].seed == 0
