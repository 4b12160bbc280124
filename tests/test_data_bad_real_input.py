"""Bad real input, caught every time: exit 2, one line naming the file and the field, and
nothing written or lost.

The cases a CERBERUS or EuRoC user meets on day one: a calibration whose image size is
not the bag's, with the bag's index already in the cache; a frame in the middle of a
recording with another size; a EuRoC folder without cam1; a corrupt PNG in the middle; a
frame replaced in place.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
from data_helpers import (
    FRAME_NS,
    IMU_NS,
    T0_NS,
    calibration,
    image_msg,
    tiny_sequence,
    write_raw_bag,
)

from vio_gym.data import open_sequence
from vio_gym.data.euroc import EurocSequence
from vio_gym.data.export import export_bag, export_euroc
from vio_gym.data.rosbag import BagSequence
from vio_gym.data.rosbag.messages import MessageFactory
from vio_gym.errors import SequenceError


def cli(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vio_gym.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


def one_error_line(proc: subprocess.CompletedProcess, *needles: str) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("vio-gym: warning")]
    assert len(errors) == 1 and errors[0].startswith("vio-gym: error: "), proc.stderr
    for n in needles:
        assert n in errors[0], errors[0]
    return errors[0]


def wrong_size_calibration(path, width=80, height=60):
    cal = calibration()
    cal = cal.replace(cameras=tuple(c.replace(width=width, height=height) for c in cal.cameras))
    cal.to_yaml(path)
    return path


# -- bags: the calibration's image size against a warm cache ----------------------------------------
@pytest.mark.parametrize("compression", [None, "lz4"])  # zero-copy index / decoded frame cache
def test_warm_cache_with_a_mismatched_calibration_is_exit_2_naming_bag_and_topic(tmp_path, compression):
    bag = tmp_path / "run.bag"
    export_bag(tiny_sequence(n=20), bag, compression=compression)
    ok = cli("run", "gt_replay", f"bag:{bag}")  # warms the cache (index, and frames for lz4)
    assert ok.returncode == 0, ok.stderr
    wrong = wrong_size_calibration(tmp_path / "wrong.yaml")
    save = tmp_path / "out"
    line = one_error_line(cli("run", "msckf", f"bag:{bag}", "-o", f"calibration={wrong}", "--save", save),
                          str(bag), "/alphasense_driver_ros/cam0", "64x48", "80x60", "wrong.yaml")
    assert "IndexError" not in line
    assert not (save / "result.json").exists()
    again = cli("run", "gt_replay", f"bag:{bag}")  # the cache still serves the right calibration
    assert again.returncode == 0 and "outcome    ok" in again.stdout


def test_a_mid_sequence_frame_of_another_size_is_exit_2_naming_the_topic(tmp_path):
    fac = MessageFactory(1)
    rng = np.random.default_rng(3)
    msgs = []
    for i in range(12):
        ns = T0_NS + i * FRAME_NS
        for side, topic in enumerate(("/alphasense_driver_ros/cam0", "/alphasense_driver_ros/cam1")):
            shape = (40, 56) if (i == 7 and side == 1) else (48, 64)
            img = rng.integers(0, 256, shape, dtype=np.uint8)
            msgs.append((topic, "sensor_msgs/msg/Image", ns + side, image_msg(fac, img, ns)))
        for j in range(10):
            k = T0_NS + i * FRAME_NS + j * IMU_NS - 20 * IMU_NS
            msgs.append(("/alphasense_driver_ros/imu", "sensor_msgs/msg/Imu", k, fac.imu(np.r_[0.0, rng.normal(size=6)], k, "imu")))
    msgs.sort(key=lambda m: m[2])
    bag = write_raw_bag(tmp_path / "odd.bag", msgs)
    cal = tmp_path / "cal.yaml"
    calibration().to_yaml(cal)
    gt = tmp_path / "gt.tum"
    tiny_sequence(n=12).ground_truth.to_tum(gt)
    for cached in ("true", "false"):  # caught when indexed, or when frame 7 is served
        one_error_line(cli("run", "gt_replay", f"bag:{bag}", "-o", f"calibration={cal}", "-o", f"ground_truth={gt}",
                           "-o", f"cache={cached}"), str(bag), "/alphasense_driver_ros/cam1", "56x40", "64x48")
    # through the Python API every frame is checked too, cold or warm
    for _ in range(2):
        with pytest.raises(SequenceError, match="56x40"):
            BagSequence(bag, calibration=calibration())


# -- EuRoC ----------------------------------------------------------------------------------------------
@pytest.fixture
def euroc(tmp_path):
    return export_euroc(tiny_sequence(n=60), tmp_path / "eu")


def test_a_mid_sequence_euroc_frame_of_another_size_is_exit_2_and_export_writes_nothing(tmp_path, euroc):
    frame = sorted((euroc / "mav0" / "cam0" / "data").iterdir())[50]
    cv2.imwrite(str(frame), np.zeros((40, 56), np.uint8))
    one_error_line(cli("run", "gt_replay", f"euroc:{euroc}"), frame.name, "cam0.resolution", "56x40", "64x48")
    out = tmp_path / "out.bag"
    one_error_line(cli("export", f"euroc:{euroc}", out, "--format", "ros1"), frame.name, "cam0.resolution")
    assert not out.exists() and not list(tmp_path.glob(".out.bag*"))  # nothing half-written


def test_a_corrupt_image_in_the_middle_is_one_line_naming_the_file(tmp_path, euroc):
    frame = sorted((euroc / "mav0" / "cam1" / "data").iterdir())[30]
    frame.write_bytes(frame.read_bytes()[:40])  # a truncated PNG
    one_error_line(cli("run", "gt_replay", f"euroc:{euroc}"), str(frame), "data", "cannot read image")
    out = tmp_path / "copy"
    one_error_line(cli("export", f"euroc:{euroc}", out), str(frame))
    assert not out.exists()


def test_a_euroc_folder_without_cam1_is_an_error_unless_mono_is_asked(tmp_path, euroc):
    shutil.rmtree(euroc / "mav0" / "cam1")
    one_error_line(cli("run", "gt_replay", f"euroc:{euroc}"), str(euroc / "mav0"), "cam1", "mono=True")
    seq = open_sequence(f"euroc:{euroc}", mono=True)
    assert len(seq.calibration.cameras) == 1
    out = tmp_path / "mono.bag"
    proc = cli("export", f"euroc:{euroc}", out, "--format", "ros1", "-o", "mono=true")
    assert proc.returncode == 0, proc.stderr
    from vio_gym.cli.inspect import inspect_bag

    topics = {r["topic"] for r in inspect_bag([str(out)])["topics"]}
    assert "/alphasense_driver_ros/cam0" in topics and "/alphasense_driver_ros/cam1" not in topics  # not cam0 as cam1
    back = BagSequence(out)
    assert back.topics.cam1 is None and len(back.calibration.cameras) == 1


def test_the_euroc_fingerprint_covers_every_frame(euroc):
    seq = tiny_sequence(n=60)
    first = EurocSequence(euroc)
    first.images(50)  # cached
    frame = sorted((euroc / "mav0" / "cam0" / "data").iterdir())[50]
    new = np.full((48, 64), 7, np.uint8)
    cv2.imwrite(str(frame), new)  # replaced in place: same name, new bytes (size/mtime)
    second = EurocSequence(euroc)
    assert second.fingerprint() != first.fingerprint()
    np.testing.assert_array_equal(second.images(50)[0], new)  # the new pixels, not the cached ones
    np.testing.assert_array_equal(first.images(50)[0], seq.images(50)[0])  # the old reader keeps its entry
