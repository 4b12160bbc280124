"""`run_sweep` called from Python bounds its timeout as the scenario file and the CLI do."""

from __future__ import annotations

import pytest

from vio_gym.errors import VioGymError
from vio_gym.sweep import run_sweep
from vio_gym.sweep.scenario import parse_scenario


@pytest.mark.parametrize("timeout", [1e300, 0.5, -1.0, float("nan")])
def test_a_timeout_out_of_bounds_is_refused_before_anything_is_written(tmp_path, timeout):
    sc = parse_scenario({"name": "b", "sequences": [{"id": "synthetic/straight", "options": {"duration": 1.0}}],
                         "estimators": ["gt_replay"], "seeds": [0],
                         "protocols": {"base": {"kind": "list", "runs": [{"label": "n", "perturbations": []}]}}})
    with pytest.raises(VioGymError, match="--timeout"):
        run_sweep(sc, tmp_path / "out", timeout=timeout, progress=False)  # 1e300: every run an OverflowError
    assert not (tmp_path / "out").exists()
