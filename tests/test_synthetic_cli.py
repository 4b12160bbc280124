"""``vio-gym synth``: the folder it writes and its handling of bad input."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from vio_gym.calibration import Calibration
from vio_gym.cli import main
from vio_gym.data import open_sequence
from vio_gym.trajectory import Trajectory


def test_synth_writes_a_complete_sequence_folder(tmp_path):
    out = tmp_path / "seq"
    assert main(["synth", "straight", "--out", str(out), "--duration", "0.5", "-q",
                 "-p", "light_power=0.8"]) == 0
    seq = open_sequence("synthetic/straight", seed=0, duration=0.5, light_power=0.8)
    left = sorted((out / "cam0").glob("*.png"))
    assert len(left) == len(list((out / "cam1").glob("*.png"))) == len(seq) == 11
    img = cv2.imread(str(left[5]), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint8 and np.array_equal(img, seq.images(5)[0])
    imu = np.loadtxt(out / "imu.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(imu, seq.imu, atol=1e-8)
    frames = np.loadtxt(out / "frames.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(frames[:, 1], seq.frame_times, atol=1e-9)
    gt = Trajectory.from_tum(out / "groundtruth.txt")
    np.testing.assert_allclose(gt.positions, seq.ground_truth.positions, atol=1e-8)
    assert Calibration.from_yaml(out / "calibration.yaml") == seq.calibration
    assert "synthetic/straight" in (out / "sequence.yaml").read_text()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


@pytest.mark.parametrize(
    "args, needle",
    [(["synth", "cave", "--out", "X"], "unknown synthetic preset"),
     (["synth", "tunnel", "--out", "X", "--duration", "-3"], "duration"),
     (["synth", "tunnel", "--out", "X", "-p", "speed_min"], "KEY=VALUE"),
     (["synth", "tunnel", "--out", "X", "-p", "speed_min=fast"], "speed_min")],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, needle):
    args = [a.replace("X", str(tmp_path / "o")) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert not (tmp_path / "o").exists()


def test_malformed_calibration_is_one_line_and_exit_2(tmp_path):
    """Through the real console entry point, in a fresh process."""
    bad = tmp_path / "rig.yaml"
    bad.write_text("cameras:\n  - width: 720\n    height: -5\n    intrinsics: [1, 1, 0, 0]\n")
    r = subprocess.run([sys.executable, "-m", "vio_gym.cli", "synth", "tunnel", "--out",
                        str(tmp_path / "o"), "--calibration", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "rig.yaml" in r.stderr and "height" in r.stderr
    assert not (tmp_path / "o").exists()


def test_existing_output_is_kept(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["synth", "tunnel", "--out", str(out), "--duration", "1", "-q"]) == 2
    assert (out / "keep.txt").read_text() == "mine"


def test_output_folder_that_cannot_be_created_is_one_line_and_exit_2(tmp_path, capsys):
    blocker = tmp_path / "plain_file"
    blocker.write_text("not a folder")
    out = blocker / "seq"
    assert main(["synth", "straight", "--out", str(out), "--duration", "0.2", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("vio-gym: error: ") and str(blocker) in err


def test_force_in_the_current_folder_is_refused_and_its_file_stays(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["synth", "straight", "--out", ".", "--force", "--duration", "0.2", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is the current folder; --force never replaces it" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("where", ["parent", "home", "foreign"])
def test_force_replaces_no_folder_vio_gym_did_not_write(tmp_path, monkeypatch, capsys, where):
    inner = tmp_path / "a" / "b"
    inner.mkdir(parents=True)
    (tmp_path / "a" / "keep.txt").write_text("mine")
    monkeypatch.chdir(inner)
    monkeypatch.setenv("HOME", str(tmp_path / ("a" if where == "home" else "elsewhere")))
    target = {"parent": "..", "home": str(tmp_path / "a"), "foreign": str(tmp_path / "a")}[where]
    if where == "foreign":
        monkeypatch.chdir(tmp_path)
    assert main(["synth", "straight", "--out", target, "--force", "--duration", "0.2", "-q"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert {"parent": "a parent of the current folder", "home": "is the home folder",
            "foreign": "was not written by vio-gym"}[where] in err
    assert (tmp_path / "a" / "keep.txt").read_text() == "mine" and inner.is_dir()


def test_force_replaces_a_folder_synth_wrote(tmp_path):
    out = tmp_path / "seq"
    assert main(["synth", "straight", "--out", str(out), "--duration", "0.2", "-q"]) == 0
    assert (out / ".vio_gym_output").is_file()
    assert main(["synth", "straight", "--out", str(out), "--duration", "0.3", "-q", "--force"]) == 0
    assert len(list((out / "cam0").glob("*.png"))) == 7
