"""The synthetic tunnel as a Sequence: contract, options, determinism, motion and IMU realism."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import vio_gym.data.synthetic as synthetic
from vio_gym.calibration import Calibration
from vio_gym.data import list_sequences, open_sequence
from vio_gym.data.sequence import Sequence
from vio_gym.errors import CalibrationError, SequenceError
from vio_gym.geometry import GRAVITY_MAGNITUDE


@pytest.fixture(scope="module")
def tunnel():
    return open_sequence("synthetic/tunnel", seed=0, duration=4.0)


def test_names_and_catalog():
    assert synthetic.sequence_names() == ["dark", "straight", "tunnel", "winding"]
    assert {"synthetic/tunnel", "synthetic/dark"} <= set(list_sequences())


def test_sequence_contract(tunnel):
    assert isinstance(tunnel, Sequence)
    assert tunnel.id == "synthetic/tunnel"
    assert len(tunnel) == 81  # 20 Hz over 4 s, both ends included
    np.testing.assert_allclose(np.diff(tunnel.frame_times), 0.05)
    imu = tunnel.imu
    assert imu.shape == (801, 7) and np.all(np.diff(imu[:, 0]) > 0)
    np.testing.assert_allclose(np.diff(imu[:, 0]), 0.005)
    gt = tunnel.ground_truth
    assert len(gt) == 801 and gt.t[-1] == pytest.approx(4.0)
    left, right = tunnel.images(3)
    assert left.shape == right.shape == (540, 720) and left.dtype == np.uint8
    chunk = tunnel.imu_between(tunnel.frame_times[2], tunnel.frame_times[3])
    assert len(chunk) == 10
    assert tunnel.duration == pytest.approx(4.0)
    d = tunnel.describe()
    assert d["frames"] == 81 and len(d["fingerprint"]) == 16


def test_calibration_is_alphasense_like_and_true(tunnel):
    cal = tunnel.calibration
    c0, c1 = cal.cameras
    assert (c0.width, c0.height) == (720, 540)
    assert c0.distortion_model == "radtan" and c0.distortion[0] != 0.0
    assert cal.baseline == pytest.approx(0.11)
    assert cal.imu.rate == 200.0
    np.testing.assert_array_equal(cal.T_B_G, np.eye(4))
    # cam1 is to the right of cam0 (x axis of the camera frame)
    assert cal.T_C0_C1[0, 3] == pytest.approx(0.11)


def test_offset_ground_truth_frame():
    seq = open_sequence("synthetic/straight", seed=0, duration=1.0, gt_frame="offset")
    T_B_G = seq.calibration.T_B_G
    assert not np.allclose(T_B_G, np.eye(4))
    np.testing.assert_allclose(seq.ground_truth.T, seq.body_trajectory.T @ T_B_G, atol=1e-12)


def test_same_seed_is_bit_identical_and_other_seed_differs():
    a = open_sequence("synthetic/tunnel", seed=3, duration=2.0, cache=False)
    b = open_sequence("synthetic/tunnel", seed=3, duration=2.0, cache=False)
    c = open_sequence("synthetic/tunnel", seed=4, duration=2.0, cache=False)
    assert np.array_equal(a.imu, b.imu)
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()
    ia, ib, ic = a.images(7), b.images(7), c.images(7)
    assert np.array_equal(ia[0], ib[0]) and np.array_equal(ia[1], ib[1])
    assert not np.array_equal(a.imu, c.imu)
    # another seed gives another texture, not only other noise
    from vio_gym.data.synthetic.texture import atlas_pyramid

    ta, tc = atlas_pyramid(a.params, 3)[0], atlas_pyramid(c.params, 4)[0]
    assert np.mean(np.abs(ta.astype(int) - tc.astype(int))) > 10
    assert np.mean(np.abs(ia[0].astype(int) - ic[0].astype(int))) > 5


def test_cached_frames_equal_rendered_frames():
    seq = open_sequence("synthetic/tunnel", seed=3, duration=2.0)
    fresh = seq.render(7)
    cached = seq.images(7)
    assert np.array_equal(cached[0], fresh[0]) and np.array_equal(cached[1], fresh[1])
    assert not cached[0].flags.writeable


def test_short_sequence_is_prefix_of_longer():
    short = open_sequence("synthetic/winding", seed=2, duration=2.0)
    longer = open_sequence("synthetic/winding", seed=2, duration=6.0)
    n = len(short.imu)
    assert np.array_equal(short.imu, longer.imu[:n])
    assert np.array_equal(short.ground_truth.T, longer.ground_truth.T[:n])
    assert np.array_equal(short.images(30)[0], longer.images(30)[0])


def test_imu_options(tunnel):
    exact = open_sequence("synthetic/tunnel", seed=0, duration=4.0, imu_noise=False, imu_bias=False)
    assert np.array_equal(exact.imu, exact.imu_clean)
    biased = open_sequence("synthetic/tunnel", seed=0, duration=4.0, imu_noise=False)
    bias = (biased.imu - biased.imu_clean)[:, 1:]
    assert np.allclose(bias, bias[0]) and np.abs(bias[0]).max() > 1e-4
    np.testing.assert_allclose(bias[0], np.r_[biased.gyro_bias[0], biased.accel_bias[0]])
    given = open_sequence("synthetic/tunnel", seed=0, duration=4.0, imu_noise=False,
                          gyro_bias=[0.01, 0, 0], accel_bias=[0, 0, 0.2])
    np.testing.assert_allclose((given.imu - given.imu_clean)[0, 1:], [0.01, 0, 0, 0, 0, 0.2], atol=1e-15)
    # the default: white noise at the stated density, plus bias
    resid = (tunnel.imu - tunnel.imu_clean)[:, 1:4] - tunnel.gyro_bias
    sigma = tunnel.calibration.imu.gyro_noise_density * np.sqrt(200.0)
    assert np.std(resid) == pytest.approx(sigma, rel=0.1)


def test_walking_motion_is_legged_robot_like():
    seq = open_sequence("synthetic/tunnel", seed=1, duration=20.0, imu_noise=False, imu_bias=False)
    t = seq.imu_times
    speed = np.linalg.norm(seq.motion.velocity(t)[:, :2], axis=1)
    assert speed.min() > 0.45 and speed.max() < 1.05
    # vertical bob: the dominant frequency of the vertical acceleration lies in 1.5..3 Hz
    az = seq.motion.acceleration(t)[:, 2]
    spec = np.abs(np.fft.rfft(az - az.mean()))
    f = np.fft.rfftfreq(len(az), 1 / 200.0)
    assert 1.5 <= f[np.argmax(spec)] <= 3.0
    # the IMU feels gravity: mean specific force magnitude ~ g
    assert np.mean(np.linalg.norm(seq.imu_clean[:, 4:], axis=1)) == pytest.approx(GRAVITY_MAGNITUDE, rel=0.02)


def test_winding_turns_more_than_straight():
    def heading_change(name):
        seq = open_sequence(f"synthetic/{name}", seed=0, duration=60.0, imu_noise=False, imu_bias=False)
        v = seq.motion.velocity(np.arange(0.0, 60.0, 0.01))[:, :2]
        v = v.reshape(-1, 200, 2).mean(axis=1)  # 2 s means: the gait sway averages out
        heading = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
        return heading.max() - heading.min()

    straight, winding = heading_change("straight"), heading_change("winding")
    assert straight < np.deg2rad(10)
    assert winding > np.deg2rad(45)


def test_standstill_option_starts_at_rest():
    seq = open_sequence("synthetic/straight", seed=0, duration=3.0, standstill=1.0,
                        imu_noise=False, imu_bias=False)
    still = seq.imu_clean[seq.imu_times < 0.9]
    np.testing.assert_allclose(np.linalg.norm(still[:, 4:], axis=1), GRAVITY_MAGNITUDE, atol=1e-6)
    assert np.abs(still[:, 1:4]).max() < 1e-6


def test_images_have_trackable_texture_and_dark_is_darker_and_noisier(tunnel):
    left = tunnel.images(40)[0]
    corners = cv2.goodFeaturesToTrack(left, 500, 0.01, 8)
    assert corners is not None and len(corners) > 150
    dark = open_sequence("synthetic/dark", seed=0, duration=4.0).images(40)[0]
    assert dark.mean() < 0.7 * left.mean()
    # noise: high-pass energy relative to the signal level
    def rel_noise(img):
        f = img.astype(np.float32)
        return np.std(f - cv2.GaussianBlur(f, (5, 5), 1.5)) / max(f.mean(), 1.0)

    assert rel_noise(dark) > 1.3 * rel_noise(left)


def test_custom_calibration_is_rendered_and_reported(tmp_path, tunnel):
    cal = tunnel.calibration
    cams = tuple(c.replace(width=376, height=240, intrinsics=(190.0, 190.0, 188.0, 120.0),
                           distortion_model="equidistant", distortion=(0.01, -0.002, 0.0, 0.0))
                 for c in cal.cameras)
    custom = cal.replace(cameras=cams)
    path = tmp_path / "rig.yaml"
    custom.to_yaml(path)
    seq = open_sequence("synthetic/tunnel", seed=0, duration=1.0, calibration=str(path))
    assert seq.calibration == Calibration.from_yaml(path)
    assert seq.images(0)[0].shape == (240, 376)
    assert seq.fingerprint() != open_sequence("synthetic/tunnel", seed=0, duration=1.0).fingerprint()


@pytest.mark.parametrize(
    "kwargs, error, field",
    [({"duration": -1.0}, SequenceError, "duration"), ({"duration": 0}, SequenceError, "duration"),
     ({"seed": -2}, SequenceError, "seed"), ({"seed": 1.5}, SequenceError, "seed"),
     ({"imu_noise": "maybe"}, SequenceError, "imu_noise"), ({"light_powr": 1.0}, SequenceError, "params"),
     ({"speed_min": "fast"}, SequenceError, "speed_min"), ({"gt_frame": "map"}, SequenceError, "gt_frame"),
     ({"calibration": "/nonexistent/rig.yaml"}, CalibrationError, None)],
)
def test_bad_options_raise_typed_errors(kwargs, error, field):
    with pytest.raises(error) as exc:
        open_sequence("synthetic/tunnel", **kwargs)
    if field:
        assert exc.value.field == field


def test_flags_accept_strings_from_the_command_line():
    seq = open_sequence("synthetic/straight", duration=1.0, imu_noise="false", imu_bias="no")
    assert np.array_equal(seq.imu, seq.imu_clean)


def test_unknown_preset_names_the_closest():
    with pytest.raises(SequenceError, match="synthetic/tunnel"):
        open_sequence("synthetic/tunel")
    with pytest.raises(SequenceError):
        synthetic.open_sequence("cave")


def test_frame_index_out_of_range(tunnel):
    with pytest.raises(IndexError):
        tunnel.images(len(tunnel))
