"""EuRoC folders as users have them: read right, or refused in one line (issue 26).

An IMU file without samples or beside the frames is refused as the bag source refuses
it; every assumption (IMU rate, ground-truth frame, bit depth of 16-bit PNGs) is one
DataWarning; a byte-order mark is not part of the first row.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from data_helpers import tiny_sequence

from vio_gym.data.euroc import EurocSequence
from vio_gym.data.export import export_euroc
from vio_gym.errors import DataWarning, SequenceError

REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "euroc_v1_01_micro"


def folder(tmp_path, n: int = 12) -> Path:
    return export_euroc(tiny_sequence(n=n), tmp_path / "V1_test")


def opened(root, **kw) -> tuple[EurocSequence, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seq = EurocSequence(root, cache=False, **kw)
    return seq, [str(w.message) for w in caught if issubclass(w.category, DataWarning)]


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vio_gym.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def rewrite_imu(root: Path, keep) -> Path:
    csv = root / "mav0" / "imu0" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([lines[0], *keep(lines[1:])]) + "\n")
    return csv


# -- IMU ---------------------------------------------------------------------------------------
def test_an_imu_file_with_only_its_header_is_refused(tmp_path):
    root = folder(tmp_path)
    rewrite_imu(root, lambda rows: [])
    with pytest.raises(SequenceError, match=r"imu0/data\.csv: imu: no IMU samples"):
        EurocSequence(root, cache=False)


def test_an_imu_beside_the_frames_is_refused_in_one_line_exit_2(tmp_path):
    root = folder(tmp_path)
    csv = rewrite_imu(root, lambda rows: [f"{int(r.split(',', 1)[0]) + 100_000_000_000},{r.split(',', 1)[1]}"
                                          for r in rows])  # 100 s after the frames
    with pytest.raises(SequenceError, match="no IMU samples overlap the frames"):
        EurocSequence(root, cache=False)
    proc = cli("run", "gt_replay", f"euroc:{root}")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if not ln.startswith("vio-gym: warning")]
    assert errors == [f"vio-gym: error: {csv}: imu: no IMU samples overlap the frames: "
                      + errors[0].split("overlap the frames: ", 1)[1]]
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_an_imu_covering_part_of_the_frames_is_a_warning(tmp_path):
    root = folder(tmp_path)
    seq = tiny_sequence(n=12)
    half = int(round(seq.frame_times[6] * 1e9))
    rewrite_imu(root, lambda rows: [r for r in rows if int(r.split(",", 1)[0]) >= half])
    back, notes = opened(root)
    assert len(back) == 12
    assert any("the IMU covers only 6 of the 12 frames" in n for n in notes), notes


def test_a_missing_imu_sensor_yaml_uses_the_measured_rate_and_says_so(tmp_path):
    root = folder(tmp_path)
    (root / "mav0" / "imu0" / "sensor.yaml").unlink()
    back, notes = opened(root)
    assert back.calibration.imu.rate == 200.0
    assert any("imu0/sensor.yaml: imu: file not found: IMU rate 200 Hz measured" in n
               and "default noise figures" in n for n in notes), notes


def test_an_imu_rate_the_data_contradicts_is_a_warning(tmp_path):
    root = folder(tmp_path)
    yml = root / "mav0" / "imu0" / "sensor.yaml"
    text = yml.read_text()
    assert "rate_hz: 200" in text
    yml.write_text(text.replace("rate_hz: 200.0", "rate_hz: 100.0").replace("rate_hz: 200", "rate_hz: 100"))
    back, notes = opened(root)
    assert back.calibration.imu.rate == 100.0
    assert any("says the IMU runs at 100 Hz, its data at 200.0 Hz" in n for n in notes), notes
    _, clean = opened(folder(tmp_path / "again"))
    assert clean == []


# -- ground-truth frame ------------------------------------------------------------------------
def test_ground_truth_without_its_frame_warns_that_identity_is_assumed(tmp_path):
    root = folder(tmp_path)
    (root / "mav0" / "state_groundtruth_estimate0" / "sensor.yaml").unlink()
    back, notes = opened(root)
    assert back.calibration.T_B_G_assumed
    np.testing.assert_array_equal(back.calibration.T_B_G, np.eye(4))
    assert any("T_B_G = identity assumed" in n and "T_B_G" in n for n in notes), notes
    given, notes = opened(root, T_B_G=tiny_sequence().calibration.T_B_G)
    assert not given.calibration.T_B_G_assumed and notes == []


def test_a_calibration_without_T_B_G_takes_the_folders_ground_truth_frame(tmp_path):
    seq = tiny_sequence()
    root = folder(tmp_path)
    d = seq.calibration.to_dict()
    del d["T_B_G"]  # as a Kalibr camchain: no ground-truth frame
    back, notes = opened(root, calibration=d)
    np.testing.assert_allclose(back.calibration.T_B_G, seq.calibration.T_B_G, atol=1e-15)
    assert not back.calibration.T_B_G_assumed and notes == []


# -- byte-order mark ---------------------------------------------------------------------------
def test_a_byte_order_mark_in_the_csv_and_yaml_files_keeps_every_row(tmp_path):
    root = folder(tmp_path)
    for rel in ("cam0/data.csv", "cam1/data.csv", "imu0/data.csv"):
        f = root / "mav0" / rel
        f.write_text(f.read_text(), encoding="utf-8-sig")
    for rel in ("cam0/sensor.yaml", "imu0/sensor.yaml", "state_groundtruth_estimate0/sensor.yaml"):
        f = root / "mav0" / rel  # as EuRoC writes them: an OpenCV %YAML:1.0 directive first
        f.write_text("%YAML:1.0\n" + f.read_text(), encoding="utf-8-sig")
    back, notes = opened(root)
    ref = tiny_sequence()
    assert back.calibration == ref.calibration
    np.testing.assert_array_equal(back.frame_times, ref.frame_times)
    np.testing.assert_array_equal(back.imu, ref.imu)
    assert notes == []


# -- 16-bit images -----------------------------------------------------------------------------
def write_12bit(root: Path, seed: int = 0) -> dict[Path, np.ndarray]:
    """Replace every PNG by a 16-bit PNG holding 12-bit data (0..4095), as a 12-bit camera writes."""
    rng = np.random.default_rng(seed)
    out = {}
    for side in ("cam0", "cam1"):
        for f in sorted((root / "mav0" / side / "data").iterdir()):
            img = rng.integers(0, 4096, (48, 64), dtype=np.uint16)
            img[0, 0] = 4095
            assert cv2.imwrite(str(f), img)
            out[f] = img
    return out


def test_12_bit_data_in_16_bit_pngs_is_read_with_its_bit_depth(tmp_path):
    root = folder(tmp_path)
    truth = write_12bit(root)
    back, notes = opened(root)
    a, b = back.images(3)
    f0 = sorted((root / "mav0" / "cam0" / "data").iterdir())[3]
    np.testing.assert_array_equal(a, (truth[f0] >> 4).astype(np.uint8))
    assert a.max() == 255  # not the near-black image of a >> 8 (at most 15)
    assert any("largest value in the first 20 frame(s) is 4095, so 12-bit data is assumed (>> 4" in n
               for n in notes), notes
    asked, notes = opened(root, mono16_shift=8)  # said explicitly: no warning, as asked
    np.testing.assert_array_equal(asked.images(3)[0], (truth[f0] >> 8).astype(np.uint8))
    assert notes == []
    assert asked.fingerprint() != back.fingerprint()  # the 8-bit frames differ: so do their cache keys


def test_mono16_shift_out_of_range_is_refused(tmp_path):
    root = folder(tmp_path)
    with pytest.raises(SequenceError, match="mono16_shift: must be an integer 0..8"):
        EurocSequence(root, mono16_shift=12)


# -- the real micro sequence -------------------------------------------------------------------
@pytest.mark.skipif(not REAL.is_dir(), reason="shared EuRoC micro sequence absent")
def test_the_real_micro_sequence_warns_only_about_its_missing_cam1_files(tmp_path):
    root = tmp_path / "micro"
    shutil.copytree(REAL, root, ignore=shutil.ignore_patterns("*.png"))
    for side in ("cam0", "cam1"):  # the images themselves: links, not copies
        for f in (REAL / "mav0" / side / "data").iterdir():
            (root / "mav0" / side / "data" / f.name).symlink_to(f)
    seq, notes = opened(root)
    assert len(seq) == 95 and not seq.calibration.T_B_G_assumed
    assert len(notes) == 1 and "4 of 99 rows name an image that is not in data/" in notes[0], notes
