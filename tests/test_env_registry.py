"""The estimator registry and the `vio-gym run` / `vio-gym list` commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_env_support import synthetic  # noqa: F401

from vio_gym.cli import main
from vio_gym.errors import EstimatorError
from vio_gym.estimator import Estimate
from vio_gym.estimators import (
    estimator_names,
    estimator_status,
    make_estimator,
    register_estimator,
)


def test_entry_point_estimators_are_listed():
    names = estimator_names()
    assert {"gt_replay", "dead_reckoning"} <= set(names)


def test_unknown_estimator_names_the_closest():
    with pytest.raises(EstimatorError, match="did you mean 'gt_replay'"):
        make_estimator("gt_replya")


def test_a_bad_config_key_lists_the_accepted_keys():
    with pytest.raises(EstimatorError, match=r"bad config.*position_noise"):
        make_estimator("gt_replay", positon_noise=0.1)
    with pytest.raises(EstimatorError, match="final"):
        make_estimator("gt_replay", final="best")


def test_status_reports_availability_with_a_reason_and_never_raises():
    status = estimator_status()
    assert status["gt_replay"] == (True, "")
    for name, (ok, why) in status.items():
        assert isinstance(ok, bool) and (ok or why), name


def test_in_process_registration_and_available_hook():
    class Still:
        @staticmethod
        def available():
            return False, "needs a licence"

        def reset(self, calibration, seed=None):
            pass

        def step(self, obs):
            return Estimate(np.eye(4))

        def close(self):
            pass

    register_estimator("test_still", Still)
    assert "test_still" in estimator_names()
    assert estimator_status()["test_still"] == (False, "needs a licence")
    assert isinstance(make_estimator("test_still"), Still)


def test_list_commands(capsys):
    assert main(["list", "envs"]) == 0
    out = capsys.readouterr().out
    assert "vio_gym/SyntheticTunnel-v0" in out and "vio_gym/SyntheticDark-v0" in out
    assert main(["list", "estimators"]) == 0
    assert "gt_replay" in capsys.readouterr().out


def test_run_command_reports_an_unknown_estimator_as_exit_code_2(capsys):
    assert main(["run", "gt_replya", "synthetic/tunnel"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'gt_replay'" in err


@pytest.mark.usefixtures("synthetic")
def test_run_command_prints_ate_coverage_and_timing(capsys, tmp_path):
    code = main(["run", "gt_replay", "vio_gym/SyntheticTunnel-v0", "--duration", "3",
                 "-o", "imu_noise=false", "-o", "imu_bias=false",
                 "-c", "failure_time=1.0", "--save", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "FAILED: lost at t=2.000" in out and "ATE" in out and "coverage" in out and "ms/frame" in out
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["metrics"]["failure_reason"] == "lost"
    assert (tmp_path / "online.tum").read_text().count("\n") == 1 + 20  # header + frames 0..0.95 s
    assert main(["run", "dead_reckoning", "synthetic/tunnel", "--duration", "3",
                 "-o", "imu_noise=false", "-o", "imu_bias=false"]) == 0
    assert "outcome    ok" in capsys.readouterr().out


def test_run_with_a_save_folder_that_cannot_be_made_fails_before_the_run(capsys, tmp_path):
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    assert main(["run", "gt_replay", "synthetic/straight", "--duration", "0.5",
                 "--save", str(blocker / "out")]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and str(blocker) in cap.err
