"""Bad input: one clear error naming the file and the field or topic; CLI exit 2, no traceback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml
from data_helpers import calibration, stereo_messages, tiny_sequence, write_raw_bag

from vio_gym.data import open_sequence
from vio_gym.data.export import export_bag, export_euroc
from vio_gym.data.rosbag import BagSequence
from vio_gym.data.rosbag.messages import MessageFactory
from vio_gym.errors import BagError, CalibrationError, SequenceError


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vio_gym.cli", *args], capture_output=True, text=True, timeout=120)


def assert_clean_failure(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vio-gym: error: "), proc.stderr
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture
def good_bag(tmp_path):
    path = tmp_path / "good.bag"
    export_bag(tiny_sequence(), path)
    return path


@pytest.mark.parametrize("ros_version", [1, 2])
def test_truncated_bag(tmp_path, ros_version):
    path = tmp_path / ("t.bag" if ros_version == 1 else "t")
    export_bag(tiny_sequence(), path, ros_version=ros_version, sidecar=False)
    f = path if ros_version == 1 else next(path.glob("*.mcap"))
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError) as exc:
        BagSequence(path, calibration=calibration())
    assert f.name in str(exc.value)  # the damaged file itself (the .mcap inside a ROS 2 folder)
    assert "truncated" in str(exc.value)
    assert_clean_failure(cli("inspect", str(path)), path.name)


def test_missing_topic_lists_topics_and_closest(good_bag):
    with pytest.raises(BagError) as exc:
        open_sequence(f"bag:{good_bag}", topics={"cam0": "/alphasense_driver_ros/cam_0", "cam1": "/alphasense_driver_ros/cam1",
                                                  "imu": "/alphasense_driver_ros/imu"})
    msg = str(exc.value)
    assert str(good_bag) in msg and "topics.cam0" in msg
    assert "closest match: /alphasense_driver_ros/cam0" in msg
    assert "/alphasense_driver_ros/imu [sensor_msgs/Imu]" in msg  # the topics that exist


def test_unsupported_encoding(tmp_path):
    fac = MessageFactory(1)
    msgs = stereo_messages(fac, n=3)
    for m in msgs:
        if m[1] == "sensor_msgs/msg/Image":
            m[3].encoding = "bayer_rggb8"
    write_raw_bag(tmp_path / "enc.bag", msgs)
    with pytest.raises(BagError) as exc:
        BagSequence(tmp_path / "enc.bag", calibration=calibration())
    msg = str(exc.value)
    assert "enc.bag" in msg and "/alphasense_driver_ros/cam0.encoding" in msg and "bayer_rggb8" in msg


def test_image_size_not_matching_calibration(tmp_path, good_bag):
    calfile = tmp_path / "cal.yaml"
    calibration(width=80, height=60).to_yaml(calfile)
    for cache in (True, False):
        with pytest.raises(BagError) as exc:
            open_sequence(f"bag:{good_bag}", calibration=calfile, cache=cache)
        msg = str(exc.value)
        assert "64x48" in msg and "80x60" in msg and "cal.yaml" in msg and "/alphasense_driver_ros/cam0" in msg


def test_timestamps_going_backwards(tmp_path):
    fac = MessageFactory(1)
    write_raw_bag(tmp_path / "back.bag", stereo_messages(fac, n=6, backwards_at=4))
    with pytest.raises(BagError) as exc:
        BagSequence(tmp_path / "back.bag", calibration=calibration())
    msg = str(exc.value)
    assert "back.bag" in msg and "backwards" in msg and "/alphasense_driver_ros/cam" in msg


def test_nan_in_imu(tmp_path):
    fac = MessageFactory(1)
    write_raw_bag(tmp_path / "nan.bag", stereo_messages(fac, n=4, imu_nan_at=13))
    with pytest.raises(BagError) as exc:
        BagSequence(tmp_path / "nan.bag", calibration=calibration())
    msg = str(exc.value)
    assert "nan.bag" in msg and "/alphasense_driver_ros/imu" in msg and "linear_acceleration.y" in msg
    assert "IMU message 13" in msg


def test_calibration_yaml_missing_key(tmp_path, good_bag):
    from vio_gym.data.kalibr import camchain_dict
    from vio_gym.data.sevensense import sevensense_dict

    cal = calibration()
    k = camchain_dict(cal)
    del k["cam1"]["intrinsics"]
    (tmp_path / "camchain.yaml").write_text(yaml.safe_dump(k))
    s = sevensense_dict(cal, layout="mapping")
    del s["cameras"][0]["camera"]["distortion"]["parameters"]
    (tmp_path / "seven.yaml").write_text(yaml.safe_dump(s))
    vendor = sevensense_dict(cal)  # the Alphasense's own layout: ncameras is a list of rigs
    del vendor["ncameras"][0]["cameras"][1]["camera"]["intrinsics"]
    (tmp_path / "7s_sensors.yaml").write_text(yaml.safe_dump(vendor))
    v = cal.to_dict()
    del v["cameras"][0]["height"]
    (tmp_path / "own.yaml").write_text(yaml.safe_dump(v))
    for name, field in (("camchain.yaml", "cam1.intrinsics"), ("seven.yaml", "cameras[0].camera.distortion.parameters"),
                        ("7s_sensors.yaml", "ncameras[0].cameras[1].camera.intrinsics"), ("own.yaml", "cam0.height")):
        with pytest.raises(CalibrationError) as exc:
            open_sequence(f"bag:{good_bag}", calibration=tmp_path / name)
        assert name in str(exc.value) and field in str(exc.value) and "missing key" in str(exc.value)


def test_euroc_errors_name_file_and_line(tmp_path):
    seq = tiny_sequence()
    root = export_euroc(seq, tmp_path / "eu")
    imu_csv = root / "mav0" / "imu0" / "data.csv"
    lines = imu_csv.read_text().splitlines()
    good = list(lines)
    lines[5] = lines[5].split(",")[0] + ",nan,0,0,0,0,0"
    imu_csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(SequenceError) as exc:
        open_sequence(f"euroc:{root}")
    assert "imu0/data.csv:6" in str(exc.value) and "NaN" in str(exc.value)
    good[7], good[8] = good[8], good[7]
    imu_csv.write_text("\n".join(good) + "\n")
    with pytest.raises(SequenceError, match=r"data.csv:9.*backwards"):
        open_sequence(f"euroc:{root}")


def test_cli_reports_bag_errors_in_one_line(tmp_path, good_bag):
    assert_clean_failure(cli("inspect", str(tmp_path / "nope.bag")), "nope.bag", "not found")
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    assert_clean_failure(cli("inspect", str(tmp_path / "junk.bag")), "junk.bag")
    out = tmp_path / "x"
    assert_clean_failure(cli("export", f"bag:{good_bag}", str(out), "-o", "topics={cam0: /cam_left, cam1: /alphasense_driver_ros/cam1, imu: /alphasense_driver_ros/imu}"),
                         "topics.cam0", "closest match")
    assert not out.exists()


def test_exporters_refuse_to_overwrite(tmp_path, good_bag):
    seq = tiny_sequence()
    with pytest.raises(SequenceError, match="not overwriting"):
        export_bag(seq, good_bag)
    before = good_bag.read_bytes()
    assert np.frombuffer(before[:4], np.uint8).size == 4 and good_bag.read_bytes() == before


def test_malformed_sidecar_yaml_names_file_and_line(good_bag):
    from vio_gym.data.rosbag.source import sidecar_path

    side = sidecar_path([good_bag])
    assert side.is_file()
    side.write_text("id: bag/good\ntopics: {cam0: /a\nground_truth: x\n")
    with pytest.raises(SequenceError) as exc:
        open_sequence(f"bag:{good_bag}")
    assert f"{side.name}:" in str(exc.value) and "malformed YAML" in str(exc.value)
    assert exc.value.line is not None


def test_export_option_with_bad_yaml_is_one_line_and_exit_2(tmp_path, capsys):
    from vio_gym.cli import main

    out = tmp_path / "x"
    assert main(["export", "synthetic/straight", str(out), "-o", "duration=[1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--option duration" in err and "malformed YAML" in err
    assert main(["export", "synthetic/straight", str(out), "-o", "=3"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert not out.exists()


def test_array_sequence_rejects_imu_rows_that_are_not_t_w_a():
    from vio_gym.data.memory import ArraySequence

    seq = tiny_sequence()
    frames = np.stack([np.stack(seq.images(i)) for i in range(len(seq))])
    with pytest.raises(SequenceError, match=r"\(M, 7\).*got \(\d+, 6\)") as exc:
        ArraySequence(seq.frame_times, frames, seq.imu[:, :6], seq.calibration)
    assert exc.value.field == "imu"
    assert ArraySequence(seq.frame_times, frames, np.zeros(0), seq.calibration).imu.shape == (0, 7)


def test_euroc_malformed_sensor_and_offset_yaml_are_named(tmp_path):
    root = export_euroc(tiny_sequence(), tmp_path / "eu")
    mav = root / "mav0" if (root / "mav0").is_dir() else root
    sensor = mav / "cam1" / "sensor.yaml"
    good = sensor.read_text()
    d = yaml.safe_load(good)
    d["resolution"] = "wide"
    sensor.write_text(yaml.safe_dump(d))
    with pytest.raises(CalibrationError) as exc:
        open_sequence(f"euroc:{root}")
    assert exc.value.file == str(sensor)
    sensor.write_text(good)
    for text, field in (("- 0.1\n", None), ("time_offset: soon\n", "time_offset")):
        (mav / "vio_gym.yaml").write_text(text)
        with pytest.raises(CalibrationError) as exc:
            open_sequence(f"euroc:{root}")
        assert exc.value.file == str(mav / "vio_gym.yaml") and exc.value.field == field
    (mav / "vio_gym.yaml").write_text("time_offset: 0.004\n")
    assert open_sequence(f"euroc:{root}").calibration.time_offset == 0.004


def test_ground_truth_tum_files_read_as_eval_reads_them(tmp_path):
    from vio_gym.data.groundtruth import read_ground_truth
    from vio_gym.trajectory_formats import read_trajectory

    gt = tiny_sequence().ground_truth
    text = gt.to_tum_text()
    ns = "\n".join(
        f"{int(round(float(line.split()[0]) * 1e9)) + 1_400_000_000_000_000_000} {line.split(' ', 1)[1]}"
        if not line.startswith("#") else line for line in text.strip().splitlines())
    (tmp_path / "gt.tum").write_text(ns + "\n")
    ours, evals = read_ground_truth(tmp_path / "gt.tum"), read_trajectory(tmp_path / "gt.tum")
    np.testing.assert_array_equal(ours.t, evals.t)
    assert ours.t[0] == pytest.approx(1.4e9 + gt.t[0])  # nanoseconds read as seconds
    np.testing.assert_allclose(ours.T, gt.T, atol=1e-8)


@pytest.mark.parametrize("scheme, option, hint", [("bag", "strat", "start"), ("euroc", "stereo_tol", None)])
def test_unknown_source_option_is_named_with_the_known_ones(tmp_path, good_bag, scheme, option, hint):
    path = good_bag if scheme == "bag" else export_euroc(tiny_sequence(), tmp_path / "eu")
    with pytest.raises(SequenceError) as exc:
        open_sequence(f"{scheme}:{path}", **{option: 1})
    msg = exc.value.message
    assert exc.value.field == "sequence_options" and repr(option) in msg and "known: " in msg
    assert "path" not in msg.split("known: ")[1].split(", ")
    assert hint is None or f"did you mean {hint!r}" in msg
