"""vio-gym search: runs land in a sweep result store that reports read; bad input is exit 2."""

from __future__ import annotations

import json

import pytest
from search_helpers import BOUNDS, SCRIPTED

from vio_gym.cli import main
from vio_gym.errors import VioGymError
from vio_gym.search import Evaluator
from vio_gym.sweep import ResultStore

OPTS = ["-o", "duration=2", "-o", "imu_noise=false", "-o", "imu_bias=false"]


def test_threshold_then_worst_case_write_one_store(tmp_path, capsys):
    out = tmp_path / "search"
    args = ["search", "threshold", "--allow-import", "--estimator", SCRIPTED, "--config", json.dumps(BOUNDS), *OPTS,
            "--axis", "ExtrinsicRotationError.angle", "--limit", "2", "--tol", "0.02", "--out", str(out),
            "--json", str(tmp_path / "th.json")]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "ExtrinsicRotationError.angle: threshold 0.6" in text and "0.703125 fails" in text
    th = json.loads((tmp_path / "th.json").read_text())
    assert th["threshold"] == pytest.approx(0.7, abs=0.02) and th["bracket"][0] <= 0.7 < th["bracket"][1]
    with ResultStore(out) as store:
        rows = store.rows()
    assert len(rows) == th["runs"] and {r["protocol"] for r in rows} == {"search-threshold"}
    assert {r["status"] for r in rows} == {"ok", "failed"}
    assert all(r["parameter"] == "ExtrinsicRotationError.angle" for r in rows)

    assert main(["search", "worst", "--allow-import", "--estimator", SCRIPTED, "--config", json.dumps(BOUNDS), *OPTS,
                 "--dim", "R=ExtrinsicRotationError.angle:-1:1:0.01", "--budget", "5", "--out", str(out)]) == 0
    with ResultStore(out) as store:
        rows = store.rows()
    protocols = [r["protocol"] for r in rows]
    assert protocols.count("search-threshold") == th["runs"] and protocols.count("search-worst") >= 2


def test_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys):
    out = tmp_path / "nothing"
    assert main(["search", "threshold", "--axis", "Nope.angle", "--limit", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown perturbation 'Nope'" in err
    assert main(["search", "worst", "--dim", "ImuBias.magnitude:0", "--out", str(out)]) == 2
    assert "low:high" in capsys.readouterr().err
    assert main(["search", "worst", "--dim", "ImuBias.magnitude:0:1", "--budget", "0", "--out", str(out)]) == 2
    assert not out.exists()  # nothing written for a refused search


def test_a_store_needs_named_estimator_and_sequence(tmp_path):
    from vio_gym_adapters.baselines import GroundTruthReplay

    with pytest.raises(VioGymError, match="named by strings"):
        Evaluator(GroundTruthReplay, "synthetic/tunnel", store=tmp_path / "s")
