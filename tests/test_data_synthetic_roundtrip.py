"""The real synthetic tunnel through every writer and back; every source steps as a VioEnv."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.data import open_sequence
from vio_gym.data.export import export_bag, export_euroc

CERBERUS_CAM0 = "/alphasense_driver_ros/cam0"


@pytest.fixture(scope="module")
def tunnel():
    seq = open_sequence("synthetic/tunnel", duration=1.5, seed=3)
    yield seq
    seq.close()


def assert_same(a, b):
    assert len(a) == len(b) and len(a) > 10
    np.testing.assert_array_equal(b.frame_times, a.frame_times)
    for i in range(len(a)):
        for x, y in zip(a.images(i), b.images(i)):
            np.testing.assert_array_equal(x, y)
    lo, hi = b.frame_times[0] - 1.0, b.frame_times[-1] + 1.0
    np.testing.assert_array_equal(b.imu, a.imu[(a.imu[:, 0] >= lo) & (a.imu[:, 0] <= hi)])
    g = a.ground_truth.slice(lo, hi)
    np.testing.assert_array_equal(b.ground_truth.t, g.t)
    np.testing.assert_array_equal(b.ground_truth.positions, g.positions)
    np.testing.assert_allclose(b.ground_truth.T, g.T, atol=2e-16 * 8)
    assert b.calibration == a.calibration


@pytest.mark.parametrize("kw", [dict(ros_version=1), dict(ros_version=1, image_format="png"),
                                dict(ros_version=2, storage="mcap"), dict(ros_version=2, image_format="png")])
def test_tunnel_through_bag_is_bit_exact(tmp_path, tunnel, kw):
    path = tmp_path / ("t.bag" if kw["ros_version"] == 1 else "t")
    export_bag(tunnel, path, topics="cerberus", **kw)
    back = open_sequence(f"bag:{path}")
    assert back.topics.cam0.startswith(CERBERUS_CAM0) and back.topics.imu == "/alphasense_driver_ros/imu"
    assert_same(tunnel, back)
    back.close()


def test_tunnel_through_euroc_is_bit_exact(tmp_path, tunnel):
    root = export_euroc(tunnel, tmp_path / "tunnel")
    assert_same(tunnel, open_sequence(f"euroc:{root}"))


def test_tunnel_jpeg_bag_within_tolerance(tmp_path, tunnel):
    export_bag(tunnel, tmp_path / "j.bag", image_format="jpeg", jpeg_quality=90)
    back = open_sequence(f"bag:{tmp_path / 'j.bag'}")
    assert len(back) == len(tunnel)
    import cv2

    for i in range(0, len(back), 5):
        for x, y in zip(tunnel.images(i), back.images(i)):
            # the loss is exactly the jpeg codec's, and small: PSNR above 35 dB at quality 90
            ok, buf = cv2.imencode(".jpg", x, [cv2.IMWRITE_JPEG_QUALITY, 90])
            np.testing.assert_array_equal(y, cv2.imdecode(buf, cv2.IMREAD_UNCHANGED))
            rmse = np.sqrt(np.mean((x.astype(float) - y) ** 2))
            assert 0 < rmse and 20 * np.log10(255 / rmse) > 35


@pytest.mark.parametrize("fmt", ["ros1", "ros2", "euroc", "ros1-nocache"])
def test_every_source_steps_as_a_vio_env(tmp_path, tunnel, fmt):
    from gymnasium.utils.env_checker import check_env

    from vio_gym.env import VioEnv

    if fmt == "euroc":
        spec, opts = f"euroc:{export_euroc(tunnel, tmp_path / 'e')}", {}
    else:
        path = tmp_path / ("b.bag" if fmt.startswith("ros1") else "b")
        export_bag(tunnel, path, ros_version=1 if fmt.startswith("ros1") else 2, image_format="png")
        spec, opts = f"bag:{path}", ({"cache": False} if fmt.endswith("nocache") else {})
    env = VioEnv(spec, sequence_options=opts)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs["cam0"].shape == (540, 720) and info["calibration"] == tunnel.calibration
    np.testing.assert_array_equal(obs["cam0"], tunnel.images(0)[0])
    env.close()
