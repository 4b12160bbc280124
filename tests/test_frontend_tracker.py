"""The stereo front-end tracks a textured plane: ids persist, coordinates match the geometry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from vio_gym_adapters.frontend import FrameFeatures, StereoTracker, TrackerConfig

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.geometry import inv_T, make_T, so3_exp

W, H = 720, 540
F = 350.0
BASELINE = 0.1
DEPTH = 3.0  # the plane Z = DEPTH in the world (= first left camera) frame
TEX = 2000  # texture pixels; texture spans TEX_M metres
TEX_M = 12.0


def _calibration() -> Calibration:
    cam0 = CameraCalibration(W, H, (F, F, W / 2, H / 2), name="cam0")
    T_B_C1 = make_T(np.eye(3), [BASELINE, 0.0, 0.0])
    cam1 = CameraCalibration(W, H, (F, F, W / 2, H / 2), T_B_C=T_B_C1, name="cam1")
    return Calibration(cameras=(cam0, cam1))


def _texture(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.random((TEX // 8, TEX // 8)).astype(np.float32)
    img = cv2.resize(img, (TEX, TEX), interpolation=cv2.INTER_CUBIC)
    fine = cv2.GaussianBlur(rng.random((TEX, TEX)).astype(np.float32), (0, 0), 2.0)
    img = 0.6 * img + 0.4 * fine
    img = (img - img.min()) / (img.max() - img.min())
    return (img * 255).astype(np.uint8)


# texture pixel q = A [X, Y, 1] with world (X, Y) on the plane
_A = np.array([[TEX / TEX_M, 0, TEX / 2], [0, TEX / TEX_M, TEX / 2], [0, 0, 1.0]])


def _render(tex: np.ndarray, cam: CameraCalibration, T_W_C: np.ndarray) -> np.ndarray:
    T_C_W = inv_T(T_W_C)
    R, t = T_C_W[:3, :3], T_C_W[:3, 3]
    H_plane = cam.K @ np.column_stack([R[:, 0], R[:, 1], DEPTH * R[:, 2] + t])
    M = H_plane @ np.linalg.inv(_A)
    return cv2.warpPerspective(tex, M, (cam.width, cam.height), flags=cv2.INTER_LINEAR)


def _pose(k: int) -> np.ndarray:
    """Left camera pose at frame k: sideways translation and a slow yaw."""
    return make_T(so3_exp([0.0, 0.01 * k, 0.003 * k]), [0.03 * k, 0.01 * np.sin(k / 3), 0.02 * k])


def _run(n_frames: int, calib: Calibration, tracker: StereoTracker) -> list[FrameFeatures]:
    tex = _texture()
    T_C0_C1 = calib.T_C0_C1
    out = []
    for k in range(n_frames):
        T_W_C0 = _pose(k)
        img0 = _render(tex, calib.cameras[0], T_W_C0)
        img1 = _render(tex, calib.cameras[1], T_W_C0 @ T_C0_C1)
        out.append(tracker.track(0.05 * k, img0, img1))
    return out


def _plane_point(xy: np.ndarray, T_W_C: np.ndarray) -> np.ndarray:
    """World point on the plane seen at normalised coordinates xy."""
    rays = T_W_C[:3, :3] @ np.column_stack([xy, np.ones(len(xy))]).T
    s = (DEPTH - T_W_C[2, 3]) / rays[2]
    return (T_W_C[:3, 3][:, None] + s * rays).T


@pytest.fixture(scope="module")
def tracked() -> tuple[Calibration, list[FrameFeatures]]:
    calib = _calibration()
    return calib, _run(10, calib, StereoTracker(calib, TrackerConfig(max_features=150)))


def test_tracker_fills_the_grid_up_to_max_features(tracked):
    _, frames = tracked
    first = frames[0]
    assert 100 <= len(first) <= 150
    # the grid spreads features: every quarter of the image holds some
    u, v = first.uv0[:, 0], first.uv0[:, 1]
    for qu in (u < W / 2, u >= W / 2):
        for qv in (v < H / 2, v >= H / 2):
            assert np.sum(qu & qv) >= 10


def test_ids_persist_and_tracks_follow_the_scene(tracked):
    _, frames = tracked
    first, last = frames[0], frames[-1]
    common, i0, i1 = np.intersect1d(first.ids, last.ids, return_indices=True)
    assert len(common) >= 40
    assert np.all(last.age[i1] == len(frames))
    # a tracked feature stays on the same plane point (to < 1.5 px over 9 frames)
    P = _plane_point(first.xy0[i0], _pose(0))
    P_C = (inv_T(_pose(len(frames) - 1)) @ np.column_stack([P, np.ones(len(P))]).T).T[:, :3]
    xy_true = P_C[:, :2] / P_C[:, 2:3]
    err_px = np.linalg.norm(last.xy0[i1] - xy_true, axis=1) * F
    assert np.median(err_px) < 0.3
    assert np.percentile(err_px, 95) < 1.5


def test_stereo_matches_give_the_plane_depth(tracked):
    calib, frames = tracked
    f = frames[-1]
    assert f.stereo.mean() > 0.8
    xy0, xy1 = f.xy0[f.stereo], f.xy1[f.stereo]
    assert np.all(np.isnan(f.xy1[~f.stereo]))
    # rectified rig along x: disparity (normalised) = baseline / depth
    T_W_C = _pose(len(frames) - 1)
    depth = (_plane_point(xy0, T_W_C) - T_W_C[:3, 3]) @ T_W_C[:3, :3][:, 2]
    disparity = xy0[:, 0] - xy1[:, 0]
    np.testing.assert_allclose(disparity, BASELINE / depth, atol=0.6 / F)
    assert np.all(np.abs(xy0[:, 1] - xy1[:, 1]) * F < 1.0)


def test_wrong_belief_of_stereo_extrinsic_rejects_matches():
    """A 2 deg error of the believed right-camera rotation breaks the epipolar check."""
    true_calib = _calibration()
    cam1 = true_calib.cameras[1]
    bad = cam1.replace(T_B_C=cam1.T_B_C @ make_T(so3_exp([np.deg2rad(2.0), 0, 0]), [0, 0, 0]))
    belief = true_calib.with_camera(1, bad)
    tex = _texture()
    img0 = _render(tex, true_calib.cameras[0], _pose(0))
    img1 = _render(tex, true_calib.cameras[1], _pose(0) @ true_calib.T_C0_C1)
    good = StereoTracker(true_calib).track(0.0, img0, img1)
    wrong = StereoTracker(belief).track(0.0, img0, img1)
    assert good.stereo.mean() > 0.8
    assert wrong.stereo.mean() < 0.2


def test_ransac_rejects_an_independently_moving_patch():
    """Two-point RANSAC with the gyro rotation (a plane makes the fundamental matrix degenerate)."""
    calib = _calibration()
    tex = _texture()
    other = np.where(_texture(seed=5) > 128, 255, 0).astype(np.uint8)  # high-contrast blobs
    tracker = StereoTracker(calib, TrackerConfig(max_features=300))
    T_C0_C1 = calib.T_C0_C1
    patch = (slice(200, 340), slice(300, 440))
    outlier_ids: set[int] = set()
    frames = []
    for k in range(6):
        T = _pose(k)
        img0 = _render(tex, calib.cameras[0], T)
        img1 = _render(tex, calib.cameras[1], T @ T_C0_C1)
        # a patch sliding 6 px/frame upwards in both images: a "moving person";
        # vertical motion: the rig translates along x, so horizontal motion would be epipolar
        sl = other[150 - 6 * k : 290 - 6 * k, 150:290]
        img0[patch] = sl
        img1[patch] = sl
        R_prev_cur = _pose(k - 1)[:3, :3].T @ T[:3, :3] if k else None
        f = tracker.track(0.05 * k, img0, img1, R_C0prev_C0=R_prev_cur)
        frames.append(f)
        if k == 0:
            inside = (f.uv0[:, 0] > 310) & (f.uv0[:, 0] < 430) & (f.uv0[:, 1] > 210) & (f.uv0[:, 1] < 330)
            outlier_ids = set(f.ids[inside].tolist())
    assert len(outlier_ids) >= 3
    survivors = outlier_ids & set(frames[-1].ids.tolist())
    assert len(survivors) <= 1


def test_rotation_prior_keeps_tracks_through_a_fast_turn():
    calib = _calibration()
    tex = _texture()
    T0 = make_T(np.eye(3), [0, 0, 0])
    R = so3_exp([0.0, np.deg2rad(8.0), 0.0])  # 8 deg in one frame: ~50 px of flow
    T1 = make_T(R, [0, 0, 0])
    imgs = [
        (_render(tex, calib.cameras[0], T), _render(tex, calib.cameras[1], T @ calib.T_C0_C1))
        for T in (T0, T1)
    ]
    with_prior = StereoTracker(calib, TrackerConfig(klt_levels=1))
    a = with_prior.track(0.0, *imgs[0])
    b = with_prior.track(0.05, *imgs[1], R_C0prev_C0=R)
    kept = np.intersect1d(a.ids, b.ids)
    assert len(kept) > 0.5 * len(a)
    common, i0, i1 = np.intersect1d(a.ids, b.ids, return_indices=True)
    P = _plane_point(a.xy0[i0], T0)
    P_C = (inv_T(T1) @ np.column_stack([P, np.ones(len(P))]).T).T[:, :3]
    err = np.linalg.norm(b.xy0[i1] - P_C[:, :2] / P_C[:, 2:3], axis=1) * F
    assert np.median(err) < 0.5


def test_distorted_camera_gives_undistorted_coordinates():
    """A radtan left camera: matches against the pinhole right camera pass the epipolar
    check and give the plane depth only because xy0 are undistorted with the calibration."""
    calib = _calibration()
    cam0 = calib.cameras[0].replace(distortion_model="radtan", distortion=(-0.1, 0.02, 0.0, 0.0))
    tex = _texture()
    T = _pose(0)
    # a wider pinhole view (no black border after distortion) ...
    m = 150
    wide = CameraCalibration(W + 2 * m, H + 2 * m, (F, F, W / 2 + m, H / 2 + m))
    img = _render(tex, wide, T)
    # ... distorted with cam0's model: dst(u) = src(K * undistort(u))
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    xy = cam0.undistort_points(np.column_stack([uu.ravel(), vv.ravel()]))
    mapx = (F * xy[:, 0] + W / 2 + m).reshape(H, W).astype(np.float32)
    mapy = (F * xy[:, 1] + H / 2 + m).reshape(H, W).astype(np.float32)
    img_d = cv2.remap(img, mapx, mapy, cv2.INTER_LINEAR)
    img1 = _render(tex, calib.cameras[1], T @ calib.T_C0_C1)
    right = StereoTracker(calib.with_camera(0, cam0)).track(0.0, img_d, img1)
    ignored = StereoTracker(calib).track(0.0, img_d, img1)  # belief without the distortion
    assert right.stereo.mean() > 0.7
    assert ignored.stereo.mean() < right.stereo.mean() - 0.15
    xy0, xy1 = right.xy0[right.stereo], right.xy1[right.stereo]
    depth = (_plane_point(xy0, T) - T[:3, 3]) @ T[:3, :3][:, 2]
    np.testing.assert_allclose(np.median(np.abs(xy0[:, 0] - xy1[:, 0] - BASELINE / depth)) * F, 0.0, atol=0.3)


def test_ransac_pairs_are_numpys_choice_bit_for_bit():
    # the two-point RANSAC draws its pairs at once; they must stay the ones the per-pair
    # Generator.choice calls gave (the estimators' results depend on them)
    from vio_gym_adapters.frontend.tracker import ransac_pairs

    for n in list(range(2, 400)) + [997, 4096, 10000, 10001, 50000]:
        rng = np.random.default_rng(n)
        expected = np.array([rng.choice(n, 2, replace=False) for _ in range(64)])
        np.testing.assert_array_equal(ransac_pairs(n, 64), expected, err_msg=f"n={n}")


def test_stereo_on_demand_matches_like_every_frame_after_skipped_frames(tracked):
    # an estimator that needs cam1 only on keyframes tracks other frames left only
    # (stereo=False) and asks for the match later: the left tracks are those of the
    # every-frame tracker, and the deferred match, seeded by the left flow since the last
    # one, finds the same right pixels on the plane
    calib, every = tracked
    tracker = StereoTracker(calib, TrackerConfig(max_features=150))
    tex = _texture()
    out = []
    for k in range(len(every)):
        T_W_C0 = _pose(k)
        img0 = _render(tex, calib.cameras[0], T_W_C0)
        img1 = _render(tex, calib.cameras[1], T_W_C0 @ calib.T_C0_C1)
        stereo_now = k in (0, 5, len(every) - 1)
        f = tracker.track(0.05 * k, img0, img1, stereo=False)
        assert not f.stereo.any() and np.isnan(f.uv1).all() and np.isnan(f.xy1).all()
        out.append(tracker.match_stereo() if stereo_now else f)
        if stereo_now:
            with pytest.raises(RuntimeError):
                tracker.match_stereo()  # once per frame, and only after stereo=False
    for a, b in zip(every, out):  # the left camera's tracks do not depend on the right's
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.uv0, b.uv0)
    a, b = every[-1], out[-1]
    assert b.stereo.mean() > 0.8 and b.stereo.sum() >= a.stereo.sum() - 2
    both = a.stereo & b.stereo
    assert np.max(np.abs(a.uv1[both] - b.uv1[both])) < 0.1
