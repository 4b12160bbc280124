"""Images agree with the calibration: stereo disparity vs ray-cast depth, projections, distortion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vio_gym.data import open_sequence
from vio_gym.geometry import inv_T


@pytest.fixture(scope="module")
def clean():
    return open_sequence("synthetic/tunnel", seed=0, duration=2.0, image_noise=False)


def _rectify(seq, i):
    """Undistorted pair (both cameras share K, orientation and a pure-x baseline) and the
    z-depth of cam0 resampled into the undistorted image."""
    c0, c1 = seq.calibration.cameras
    size = (c0.width, c0.height)
    maps = [cv2.initUndistortRectifyMap(c.K, np.array(c.distortion), None, c0.K, size, cv2.CV_32FC1)
            for c in (c0, c1)]
    left, right = seq.images(i)
    ra = cv2.remap(left, *maps[0], cv2.INTER_LINEAR)
    rb = cv2.remap(right, *maps[1], cv2.INTER_LINEAR)
    Z = cv2.remap(seq.depth(i, 0), *maps[0], cv2.INTER_LINEAR)
    return ra, rb, Z


def test_rig_is_rectified_by_undistortion_alone(clean):
    T = clean.calibration.T_C0_C1
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.11, 0.0, 0.0], atol=1e-12)


def test_block_matching_disparity_matches_raycast_depth(clean):
    """>= 95 % of block-matched textured pixels within 0.5 px of f * B / Z."""
    ra, rb, Z = _rectify(clean, 20)
    fx = clean.calibration.cameras[0].intrinsics[0]
    d_true = fx * clean.calibration.baseline / Z
    bm = cv2.StereoBM_create(numDisparities=64, blockSize=15)
    disp = bm.compute(ra, rb).astype(np.float32) / 16.0
    # textured: mean |horizontal gradient| over the block; smooth depth inside the block
    grad = cv2.blur(np.abs(cv2.Sobel(ra, cv2.CV_32F, 1, 0, ksize=3)), (15, 15))
    z_lo = cv2.erode(Z, np.ones((15, 15), np.uint8))
    z_hi = cv2.dilate(Z, np.ones((15, 15), np.uint8))
    use = (disp > 0) & (grad > 6.0) & (z_hi - z_lo < 0.3 * Z)
    err = np.abs(disp - d_true)[use]
    assert use.sum() > 30_000, use.sum()
    assert np.mean(err < 0.5) >= 0.95, np.mean(err < 0.5)
    assert np.median(err) < 0.2


def _check_known_points(clean) -> int:
    """Place points on the floor and walls; check that each projects (by the calibration)
    onto a pixel whose ray-cast depth is the point's depth. Returns the number checked."""
    i = 10
    T_W_B = clean.pose(clean.frame_times[i])
    tun = clean.tunnel
    seg = tun.segment_of(T_W_B[:3, 3])
    A, Tdir, N = tun.A[seg], tun.T[seg], tun.N[seg]
    pts = []
    u_robot = float(np.dot(T_W_B[:2, 3] - A, Tdir))
    for u in np.linspace(1.5, tun.length[seg] - 0.3 - u_robot, 6):  # stay in this segment
        base = T_W_B[:2, 3] + u * Tdir
        for y in (-0.8, 0.0, 0.8):  # floor
            xy = base + y * N
            pts.append([xy[0], xy[1], 0.0])
        # on the arch at half height, both walls: solve (y/W)^2 + ((z-zc)/H)^2 = 1
        z = 1.6
        yw = tun.Wseg[seg] * np.sqrt(1 - ((z - tun.zc) / tun.Hseg[seg]) ** 2)
        off = np.dot(base - A, N)
        for side in (-1, 1):
            xy = base + (side * yw - off) * N
            pts.append([xy[0], xy[1], z])
    P_W = np.array(pts)
    checked = 0
    for cam_index, cam in enumerate(clean.calibration.cameras):
        T_C_W = inv_T(T_W_B @ cam.T_B_C)
        P_C = P_W @ T_C_W[:3, :3].T + T_C_W[:3, 3]
        uv, valid = cam.project(P_C)
        inv_depth = 1.0 / clean.depth(i, cam_index)  # linear in pixels across a plane
        for (u_, v_), ok, z in zip(uv, valid, P_C[:, 2]):
            if not ok or not (2 < u_ < cam.width - 3 and 2 < v_ < cam.height - 3):
                continue
            # depth at the projected sub-pixel location (bilinear in inverse depth)
            zi = 1.0 / cv2.getRectSubPix(inv_depth, (1, 1), (float(u_), float(v_)))[0, 0]
            assert zi == pytest.approx(z, rel=1e-3)
            checked += 1
    return checked


def test_known_points_project_where_the_calibration_says(clean):
    assert _check_known_points(clean) >= 15


def test_equidistant_rig_is_rendered_with_its_own_model():
    seq = open_sequence("synthetic/tunnel", seed=0, duration=1.0, image_noise=False,
                        distortion_model="equidistant", k1=-0.012, k2=0.002)
    cam = seq.calibration.cameras[0]
    assert cam.distortion_model == "equidistant" and cam.distortion == (-0.012, 0.002, 0.0, 0.0)
    assert _check_known_points(seq) >= 15


def test_distortion_is_in_the_pixels(clean):
    """With k1 = k2 = 0 the image centre is unchanged but the periphery moves."""
    pinhole = open_sequence("synthetic/tunnel", seed=0, duration=2.0, image_noise=False, k1=0.0, k2=0.0)
    a = clean.images(10)[0].astype(np.int16)
    b = pinhole.images(10)[0].astype(np.int16)
    c0 = clean.calibration.cameras[0]
    cx, cy = int(c0.intrinsics[2]), int(c0.intrinsics[3])
    centre = np.abs(a - b)[cy - 20 : cy + 20, cx - 20 : cx + 20].mean()
    edge = np.abs(a - b)[:, :60].mean()
    assert centre < 1.0
    assert edge > 4 * max(centre, 0.5)


def test_depth_is_positive_and_bounded(clean):
    d = clean.depth(0, 1)
    assert d.shape == (540, 720) and d.dtype == np.float32
    assert np.all(np.isfinite(d)) and d.min() > 0.3 and d.max() < 100.0


def test_half_resolution_shading_matches_exact_per_pixel_rendering(clean):
    """The fast path (attributes at half resolution, exact at edges) agrees with rendering
    every pixel from its own ray: equal on average, > 2 DN apart on < 0.1 % of pixels."""
    r = clean._get_renderers()[0]
    T = clean.pose(clean.frame_times[30])
    fast = r.render(T, None).astype(np.int16)
    exact = r.render(T, None, exact=True).astype(np.int16)
    diff = np.abs(fast - exact)
    assert diff.mean() < 0.05 and np.mean(diff > 2) < 1e-3 and diff.max() <= 8


def test_klt_flow_between_frames_matches_the_true_motion():
    """Corners tracked by KLT from frame i to i+1 land where depth + ground-truth motion +
    calibration predict (the sequence is trackable and consistent over time)."""
    seq = open_sequence("synthetic/tunnel", seed=0, duration=2.0)
    cam = seq.calibration.cameras[0]
    i = 12
    a, b = seq.images(i)[0], seq.images(i + 1)[0]
    pts = cv2.goodFeaturesToTrack(a, 300, 0.01, 10)
    assert pts is not None and len(pts) >= 200
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(21, 21), maxLevel=3)
    p, q, ok = pts.reshape(-1, 2), nxt.reshape(-1, 2), status.ravel() == 1
    inv_depth = 1.0 / seq.depth(i, 0)
    z = np.array([1.0 / cv2.getRectSubPix(inv_depth, (1, 1), (float(u), float(v)))[0, 0] for u, v in p])
    xy = cam.undistort_points(p)
    P1 = np.column_stack([xy * z[:, None], z, np.ones(len(z))])
    T1 = seq.pose(seq.frame_times[i]) @ cam.T_B_C
    T2 = seq.pose(seq.frame_times[i + 1]) @ cam.T_B_C
    P2 = (inv_T(T2) @ T1 @ P1.T).T[:, :3]
    pred, visible = cam.project(P2)
    err = np.linalg.norm(pred - q, axis=1)[ok & visible]
    assert len(err) >= 200
    assert np.median(err) < 0.3 and np.mean(err < 1.0) > 0.9


def test_odd_image_sizes_render_like_the_exact_reference(clean):
    cal = clean.calibration
    cams = tuple(c.replace(width=201, height=151, intrinsics=(100.0, 100.0, 100.0, 75.0)) for c in cal.cameras)
    seq = open_sequence("synthetic/tunnel", seed=0, duration=1.0, image_noise=False,
                        calibration=cal.replace(cameras=cams))
    r = seq._get_renderers()[1]
    T = seq.pose(0.5)
    fast = r.render(T, None).astype(np.int16)
    exact = r.render(T, None, exact=True).astype(np.int16)
    assert fast.shape == (151, 201)
    assert np.mean(np.abs(fast - exact) > 2) < 2e-3
