"""Belief perturbations: the believed calibration changes by exactly the level, data stays true."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vio_gym.errors import PerturbationError
from vio_gym.wrappers import (
    DistortionError,
    ExtrinsicRotationError,
    ExtrinsicTranslationError,
    FocalLengthError,
    ImuNoise,
    PrincipalPointError,
)
from vio_gym.wrappers.testing import rollout, tiny_env

PAPER_ANGLES = [0.0, 0.4, -0.4, 0.8, -0.8, 1.2, -1.2, 1.6, -1.6, 2.0, -2.0]


def believed(wrapper, seed=0):
    _, info = wrapper.reset(seed=seed)
    return info["calibration"], wrapper.unwrapped.sequence.calibration


@settings(max_examples=20)
@given(seed=st.integers(0, 2**31 - 1))
def test_identity_levels_hand_over_the_true_calibration_and_data(seed):
    base, base_info = rollout(tiny_env(), seed=seed, steps=3)
    for make in (
        lambda e: ExtrinsicRotationError(e, angle=0.0),
        lambda e: ExtrinsicTranslationError(e, offset=0.0, axis="random"),
        lambda e: FocalLengthError(e, scale=1.0),
        lambda e: PrincipalPointError(e, offset=0.0),
        lambda e: DistortionError(e, scale=1.0),
    ):
        obs, info = rollout(make(tiny_env()), seed=seed, steps=3)
        assert info["calibration"] == base_info["calibration"]
        for o, b in zip(obs, base):
            assert all(np.array_equal(o[k], b[k]) for k in b)


@given(angle=st.sampled_from(PAPER_ANGLES) | st.floats(-5.0, 5.0), seed=st.integers(0, 2),
       mode=st.sampled_from(["rig", "per_camera"]))
def test_believed_rotation_is_exactly_the_angle_about_the_seed_axis(angle, seed, mode):
    cal, true = believed(ExtrinsicRotationError(tiny_env(), angle=angle, mode=mode), seed)
    R_true = true.cameras[0].T_B_C[:3, :3]
    R_seen = cal.cameras[0].T_B_C[:3, :3]
    rotvec = Rotation.from_matrix(R_true.T @ R_seen).as_rotvec()
    np.testing.assert_allclose(rotvec, np.radians(angle) * np.eye(3)[seed], atol=1e-12)
    np.testing.assert_allclose(cal.cameras[0].T_B_C[:3, 3], true.cameras[0].T_B_C[:3, 3], atol=1e-15)
    for cam_seen, cam_true in zip(cal.cameras, true.cameras):
        d = Rotation.from_matrix(cam_true.T_B_C[:3, :3].T @ cam_seen.T_B_C[:3, :3]).magnitude()
        assert np.degrees(d) == pytest.approx(abs(angle), abs=1e-9)
    if mode == "rig":  # the rig turns as one body: the stereo extrinsic stays true
        np.testing.assert_allclose(cal.T_C0_C1, true.T_C0_C1, atol=1e-12)


def test_per_camera_rotation_touches_only_the_chosen_camera():
    cal, true = believed(ExtrinsicRotationError(tiny_env(), angle=1.0, axis="z", mode="per_camera", cameras=[1]))
    assert np.array_equal(cal.cameras[0].T_B_C, true.cameras[0].T_B_C)
    assert not np.allclose(cal.cameras[1].T_B_C, true.cameras[1].T_B_C)


@given(offset=st.floats(-5.0, 5.0), seed=st.integers(0, 2))
def test_believed_translation_moves_by_exactly_offset_cm(offset, seed):
    cal, true = believed(ExtrinsicTranslationError(tiny_env(), offset=offset), seed)
    R0 = true.cameras[0].T_B_C[:3, :3]
    for cam_seen, cam_true in zip(cal.cameras, true.cameras):
        d = cam_seen.T_B_C[:3, 3] - cam_true.T_B_C[:3, 3]
        np.testing.assert_allclose(d, offset / 100.0 * R0[:, seed], atol=1e-15)
        assert np.array_equal(cam_seen.T_B_C[:3, :3], cam_true.T_B_C[:3, :3])
    np.testing.assert_allclose(cal.T_C0_C1, true.T_C0_C1, atol=1e-15)


@given(scale=st.floats(0.5, 2.0))
def test_focal_length_scales_fx_fy_only(scale):
    cal, true = believed(FocalLengthError(tiny_env(), scale=scale))
    for c, t in zip(cal.cameras, true.cameras):
        assert c.intrinsics == (t.intrinsics[0] * scale, t.intrinsics[1] * scale, *t.intrinsics[2:])
        assert c.distortion == t.distortion and np.array_equal(c.T_B_C, t.T_B_C)


@given(offset=st.sampled_from([0, 10, -10, 20, -20, 30, -30, 40, -40, 50, -50]) | st.floats(-50, 50),
       seed=st.integers(0, 2))
def test_principal_point_moves_by_exactly_delta_c(offset, seed):
    cal, true = believed(PrincipalPointError(tiny_env(), offset=offset), seed)
    direction = [(1.0, 0.0), (0.0, 1.0), (np.sqrt(0.5), np.sqrt(0.5))][seed]
    for c, t in zip(cal.cameras, true.cameras):
        moved = np.subtract(c.intrinsics[2:], t.intrinsics[2:])
        np.testing.assert_allclose(moved, offset * np.array(direction), atol=1e-12)
        assert np.linalg.norm(moved) == pytest.approx(abs(offset), abs=1e-9)
        assert c.intrinsics[:2] == t.intrinsics[:2]


@pytest.mark.parametrize("model", ["radtan", "equidistant"])
@pytest.mark.parametrize("scale", [0.5, 0.58, 0.66, 0.76, 0.87, 1.15, 1.32, 1.51, 1.74, 2.0])
def test_distortion_scales_the_first_coefficient(model, scale):
    cal, true = believed(DistortionError(tiny_env(distortion_model=model), scale=scale))
    for c, t in zip(cal.cameras, true.cameras):
        assert c.distortion[0] == pytest.approx(t.distortion[0] * scale, rel=1e-15)
        assert c.distortion[1:] == t.distortion[1:]
        assert c.distortion_model == model


def test_belief_errors_compose_and_leave_the_data_true():
    base, _ = rollout(tiny_env(), seed=1, steps=4)
    env = PrincipalPointError(FocalLengthError(ExtrinsicRotationError(tiny_env(), angle=1.0), scale=1.1), offset=10.0)
    obs, info = rollout(env, seed=1, steps=4)
    cal, true = info["calibration"], env.unwrapped.sequence.calibration
    assert cal.cameras[0].intrinsics[0] == pytest.approx(1.1 * true.cameras[0].intrinsics[0])
    # reset seed 1 chooses the +v direction for the principal point
    assert cal.cameras[0].intrinsics[2] == true.cameras[0].intrinsics[2]
    assert cal.cameras[0].intrinsics[3] == true.cameras[0].intrinsics[3] + 10.0
    assert np.degrees(Rotation.from_matrix(
        true.cameras[0].T_B_C[:3, :3].T @ cal.cameras[0].T_B_C[:3, :3]).magnitude()) == pytest.approx(1.0)
    for o, b in zip(obs, base):
        assert all(np.array_equal(o[k], b[k]) for k in b)


def test_the_true_calibration_is_never_changed():
    env = ExtrinsicTranslationError(ExtrinsicRotationError(tiny_env(), angle=2.0), offset=5.0)
    true = env.unwrapped.sequence.calibration
    snapshot = true.to_dict()
    env.reset(seed=0)
    assert true.to_dict() == snapshot
    assert not true.cameras[0].T_B_C.flags.writeable


def test_out_of_range_levels_are_errors():
    with pytest.raises(PerturbationError, match="scale"):
        FocalLengthError(tiny_env(), scale=-1.0)
    with pytest.raises(PerturbationError, match="scale"):
        DistortionError(tiny_env(), scale=-0.1)
    with pytest.raises(PerturbationError, match="axis"):
        ExtrinsicRotationError(tiny_env(), angle=1.0, axis="w")
    with pytest.raises(PerturbationError, match="camera index"):
        FocalLengthError(tiny_env(), scale=1.1, cameras=[3]).reset(seed=0)
    with pytest.raises(PerturbationError, match="target"):
        ImuNoise(tiny_env(), target="believe")
