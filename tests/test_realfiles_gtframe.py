"""A ground truth in another frame than the IMU, with nothing saying which (issue 26).

Reported: a calibration without a ground-truth frame assumed T_B_G = identity without a
word, and the run then reported a 1 m "silent divergence" beside an 8.6 mm ATE. The ATE
aligns positions and never sees the truth frame's orientation; the silent-divergence
test compares the motion since a segment start in the body frame, so a truth mount
turned 30 deg fakes an error of 2 sin(15 deg) = 0.52 of the distance travelled. With
T_B_G assumed the test is skipped with a warning; with T_B_G given it runs as before.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from data_helpers import H, W, calibration
from scipy.spatial.transform import Rotation

from vio_gym.data.memory import ArraySequence
from vio_gym.env import VioEnv
from vio_gym.errors import DataWarning
from vio_gym.estimator import Estimate, Status
from vio_gym.geometry import make_T
from vio_gym.run.episode import run_episode
from vio_gym.trajectory import Trajectory

MOUNT = make_T(Rotation.from_euler("z", 30, degrees=True), [0.0, 0.0, 0.0])  # truth frame turned 30 deg


def body_poses(t: np.ndarray) -> np.ndarray:
    """A walk along x at 1 m/s with a gentle sway: 8 m in 8 s."""
    return np.stack([make_T(Rotation.from_euler("z", 0.1 * np.sin(ti), degrees=False), [ti, 0.2 * np.sin(ti), 0.0])
                     for ti in t])


class TrueBody:
    """An estimator that knows the body poses exactly (a perfect VIO)."""

    def __init__(self, t: np.ndarray) -> None:
        self.truth = Trajectory(t, body_poses(t))

    def reset(self, calibration, seed=None) -> None:
        pass

    def step(self, observation) -> Estimate:
        t = float(observation["t"])
        return Estimate(self.truth.interpolate(np.array([t])).T[0], Status.OK)

    def final_trajectory(self):
        return None

    def close(self) -> None:
        pass


def play(T_B_G_assumed: bool, T_B_G: np.ndarray):
    ft = np.arange(81) / 10.0  # 8 s at 10 Hz
    frames = np.zeros((ft.size, 2, H, W), dtype=np.uint8)
    ti = np.arange(-10, 810) / 100.0
    imu = np.c_[ti, np.zeros((ti.size, 3)), np.tile([0.0, 0.0, 9.81], (ti.size, 1))]
    gt = Trajectory(ft, body_poses(ft) @ MOUNT)  # the truth as recorded: T_W_G = T_W_B T_B_G
    cal = calibration().replace(T_B_G=T_B_G, T_B_G_assumed=T_B_G_assumed)
    seq = ArraySequence(ft, frames, imu, cal, gt, id="memory/mounted-truth")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = VioEnv(seq)
        result = run_episode(env, TrueBody(ft), seed=0)
    return result, [str(w.message) for w in caught if issubclass(w.category, DataWarning)]


def test_an_assumed_truth_frame_skips_the_silent_divergence_test_with_a_warning():
    result, notes = play(True, np.eye(4))
    assert result.record.silent_divergence is None
    assert result.metrics["ate_rmse"] < 1e-9  # positions agree: the ATE never saw the mount
    assert any("T_B_G: assumed identity for memory/mounted-truth, so the silent-divergence test" in n for n in notes), notes


def test_the_same_identity_stated_still_runs_the_test():
    # what an assumed identity did before: a perfect estimate "silently diverged"
    result, notes = play(False, np.eye(4))
    sd = result.record.silent_divergence
    assert sd is not None and sd.error > 1.0
    assert sd.error == pytest.approx(2 * np.sin(np.radians(15)) * sd.travelled, rel=0.1)
    assert result.metrics["ate_rmse"] < 1e-9
    assert not any("silent-divergence test" in n for n in notes)


def test_the_true_truth_frame_given_runs_the_test_and_finds_nothing():
    result, notes = play(False, MOUNT)
    assert result.record.silent_divergence is None
    assert result.metrics["ate_rmse"] < 1e-9
    assert not any("silent-divergence test" in n for n in notes)


def test_only_a_recorded_calibration_file_assumes_the_truth_frame(tmp_path):
    """A vio_gym YAML without T_B_G read for a recording assumes it; the same file read as a
    synthetic rig (``Calibration.from_yaml``) does not: there the identity is the truth."""
    import yaml

    from vio_gym.calibration import Calibration
    from vio_gym.data.calibration_files import load_calibration

    d = calibration().to_dict()
    del d["T_B_G"]
    f = tmp_path / "rig.yaml"
    f.write_text(yaml.safe_dump(d))
    assert load_calibration(f).T_B_G_assumed and load_calibration(d).T_B_G_assumed
    assert not Calibration.from_yaml(f).T_B_G_assumed
    stated = calibration().to_dict()
    assert not load_calibration(stated).T_B_G_assumed
    back = Calibration.from_dict(load_calibration(f).to_dict())  # the flag survives a round trip
    assert back.T_B_G_assumed and back == load_calibration(f)
    assert not load_calibration(f).replace(T_B_G=MOUNT).T_B_G_assumed
