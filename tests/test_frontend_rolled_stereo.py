"""Stereo of any relative rotation: a rolled or turned cam1 matches as the parallel pair does.

The Alphasense Core (the CERBERUS sensor) mounts the second camera rolled by ~180 deg
about its optical axis. The front end re-renders cam1 in cam0's orientation through the
believed calibration (``vio_gym_adapters.frontend.rectification``) before the stereo KLT.
"""

from __future__ import annotations

import numpy as np
import pytest
from rolled_rig import rolled_calibration, rolled_camera, turn_image
from vio_gym_adapters.frontend import StereoTracker
from vio_gym_adapters.frontend.rectification import DerotatedCamera, relative_rotation_deg

from vio_gym.calibration import Calibration, CameraCalibration
from vio_gym.data.synthetic.presets import preset
from vio_gym.data.synthetic.sequence import SyntheticSequence, rig_calibration
from vio_gym.geometry import make_T, so3_exp


def _camera(model: str) -> CameraCalibration:
    dist = {"radtan": (-0.28, 0.07, 3e-4, -2e-4), "equidistant": (-0.02, 0.004, -0.003, 0.0005)}[model]
    return CameraCalibration(752, 480, (458.7, 457.3, 367.2, 248.4), model, dist,
                             T_B_C=make_T(so3_exp([0.01, -0.02, 1.55]), [0.02, -0.06, 0.01]), name="cam1")


@pytest.mark.parametrize("model", ["radtan", "equidistant"])
def test_rolled_camera_projects_onto_the_turned_pixels(model):
    """The test helper itself: the rolled camera sees a point where the turned image has it."""
    cam = _camera(model)
    rolled = rolled_camera(cam)
    rng = np.random.default_rng(0)
    P_C = rng.uniform([-1.0, -0.7, 1.0], [1.0, 0.7, 1.5], (400, 3))  # in front of the camera
    P_B = (cam.T_B_C[:3, :3] @ P_C.T).T + cam.T_B_C[:3, 3]
    P_R = (rolled.T_C_B[:3, :3] @ P_B.T).T + rolled.T_C_B[:3, 3]
    uv, ok = cam.project(P_C)
    uv_r, ok_r = rolled.project(P_R)
    assert ok.sum() > 300
    np.testing.assert_array_equal(ok, ok_r)
    np.testing.assert_allclose(uv_r[ok], np.column_stack([cam.width - 1 - uv[ok, 0],
                                                          cam.height - 1 - uv[ok, 1]]), atol=1e-9)


def test_derotated_view_of_a_rolled_camera_is_the_unrolled_image():
    calib = rig_calibration(preset("tunnel"))
    rolled = rolled_calibration(calib)
    assert relative_rotation_deg(rolled) == pytest.approx(180.0)
    img = np.random.default_rng(1).integers(0, 256, (calib.cameras[1].height, calib.cameras[1].width),
                                            dtype=np.uint8)
    view = DerotatedCamera.from_calibration(rolled).warp(turn_image(img))
    # the synthetic rig's cameras are parallel with equal intrinsics: the derotated view of
    # the turned image is the original, pixel for pixel
    np.testing.assert_array_equal(view, img)
    uv = np.array([[10.0, 20.0], [360.5, 270.25], [700.0, 500.0]])
    d = DerotatedCamera.from_calibration(rolled)
    back, ok = d.to_real(uv)
    assert ok.all()
    np.testing.assert_allclose(back, np.column_stack([719 - uv[:, 0], 539 - uv[:, 1]]), atol=1e-6)
    again, ok = d.to_virtual(back)
    np.testing.assert_allclose(again, uv, atol=1e-6)


@pytest.mark.filterwarnings("ignore:.*rows name an image that is not in data")  # the corpus quirk (test_data_euroc_real)
def test_rolled_cam1_on_real_euroc_gives_the_matches_of_the_unrolled_pair(shared_data):
    """EuRoC V1_01 with cam1's images turned 180 deg and its calibration transformed: the
    same features get stereo matches, at the turned pixels (within 0.05 px)."""
    from vio_gym.data import open_sequence

    seq = open_sequence(f"euroc:{shared_data / 'euroc_v1_01_micro'}")
    calib = seq.calibration
    W, H = calib.cameras[1].width, calib.cameras[1].height
    nominal, rolled = StereoTracker(calib), StereoTracker(rolled_calibration(calib))
    n_stereo = []
    for i in range(30):
        left, right = seq.images(i)
        a = nominal.track(seq.frame_times[i], left, right)
        b = rolled.track(seq.frame_times[i], left, turn_image(right))
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.stereo, b.stereo)
        turned = np.column_stack([W - 1 - a.uv1[a.stereo, 0], H - 1 - a.uv1[a.stereo, 1]])
        np.testing.assert_allclose(b.uv1[b.stereo], turned, atol=0.05)
        n_stereo.append(int(b.stereo.sum()))
    assert min(n_stereo) >= 40, n_stereo


def _turned_rig(roll_deg: float, model: str) -> Calibration:
    """The synthetic tunnel rig with cam1 rolled about its optical axis by ``roll_deg``."""
    base = rig_calibration(preset("tunnel"))
    cams = []
    for cam in base.cameras:
        dist = (-0.05, 0.01, -0.002, 0.0004) if model == "equidistant" else cam.distortion
        cams.append(cam.replace(distortion_model=model, distortion=dist))
    roll = make_T(so3_exp([0.0, 0.0, np.radians(roll_deg)]), np.zeros(3))
    cams[1] = cams[1].replace(T_B_C=cams[1].T_B_C @ roll)
    return base.replace(cameras=tuple(cams))


def _match_depth_errors(calib: Calibration) -> tuple[int, np.ndarray]:
    """Stereo matches of one rendered frame and their relative depth error against the
    ray-cast truth of cam0."""
    seq = SyntheticSequence("tunnel", seed=0, duration=1.0, calibration=calib, image_noise=False)
    try:
        left, right = seq.images(0)
        feats = StereoTracker(calib).track(0.0, left, right)
        depth_true = seq.depth(0, cam=0)
    finally:
        seq.close()
    s = feats.stereo
    T = calib.T_C0_C1
    x0 = np.column_stack([feats.xy0[s], np.ones(s.sum())])
    r1 = np.column_stack([feats.xy1[s], np.ones(s.sum())]) @ T[:3, :3].T
    # depths along both rays: d0 x0 - d1 R x1 = t, least squares per match
    A = np.stack([x0, -r1], axis=2)  # (n, 3, 2)
    AtA = np.einsum("nki,nkj->nij", A, A)
    Atb = np.einsum("nki,k->ni", A, T[:3, 3])
    d0 = np.linalg.solve(AtA, Atb[..., None])[:, 0, 0]
    uv = np.rint(feats.uv0[s]).astype(int)
    truth = depth_true[uv[:, 1], uv[:, 0]]
    return int(s.sum()), np.abs(d0 - truth) / truth


@pytest.mark.parametrize("roll_deg, model", [(180.0, "radtan"), (90.0, "radtan"), (180.0, "equidistant"),
                                             (-30.0, "equidistant")])
def test_turned_cam1_matches_triangulate_at_the_true_depth(roll_deg, model):
    """Rendered rigs (not turned images): cam1 rolled by 180, 90 or -30 deg about its axis,
    radtan and equidistant. As many stereo matches as the parallel rig gives, and their
    depth agrees with the ray-cast truth."""
    n_ref, _ = _match_depth_errors(_turned_rig(0.0, model))
    n, rel = _match_depth_errors(_turned_rig(roll_deg, model))
    assert n >= 0.8 * n_ref, (n, n_ref)
    assert np.median(rel) < 0.02 and np.mean(rel < 0.1) > 0.9, (np.median(rel), np.mean(rel < 0.1))


def test_a_wrong_belief_of_the_roll_rejects_the_matches():
    """Derotating through a belief that misses the roll by 3 deg warps the image wrongly;
    the epipolar test of the believed extrinsic then refuses most matches, as it does for
    the parallel rig with a wrong belief."""
    true = _turned_rig(180.0, "radtan")
    seq = SyntheticSequence("tunnel", seed=0, duration=1.0, calibration=true, image_noise=False)
    try:
        left, right = seq.images(0)
    finally:
        seq.close()
    good = StereoTracker(true).track(0.0, left, right)
    wrong_T = true.cameras[1].T_B_C @ make_T(so3_exp([np.radians(3.0), 0.0, 0.0]), np.zeros(3))
    wrong = true.with_camera(1, true.cameras[1].replace(T_B_C=wrong_T))
    bad = StereoTracker(wrong).track(0.0, left, right)
    assert bad.stereo.sum() < 0.3 * good.stereo.sum(), (bad.stereo.sum(), good.stereo.sum())

