"""find_threshold on an estimator whose cliff is known: |dtheta_RIC| > 0.7 deg, |b_a| > 0.25 m/s^2."""

from __future__ import annotations

import pytest
from search_helpers import scripted_evaluator

from vio_gym.errors import VioGymError
from vio_gym.search import Criterion, find_threshold


def _consistent(th):
    """Every level judged at or below the bracket's passing end passed, beyond its failing end failed."""
    lo, hi = th.bracket
    for level, failed in th.levels:
        if abs(level - th.identity) <= abs(lo - th.identity):
            assert not failed, (level, th)
        if abs(level - th.identity) >= abs(hi - th.identity):
            assert failed, (level, th)


@pytest.mark.parametrize("limit, boundary", [(2.0, 0.7), (-2.0, -0.7)])
def test_threshold_of_the_extrinsic_rotation_is_0_7_degrees(limit, boundary):
    th = find_threshold(scripted_evaluator(), "ExtrinsicRotationError.angle", limit, tol=0.01)
    assert th.found
    assert th.threshold == pytest.approx(boundary, abs=0.01)
    lo, hi = th.bracket
    assert abs(lo) <= 0.7 + 1e-9 < abs(hi) + 1e-9 and abs(hi - lo) <= 0.01
    _consistent(th)
    assert len(th.runs) == len(th.levels) <= 12


def test_threshold_of_the_accelerometer_bias_is_0_25_over_three_directions():
    axis = {"name": "ImuBias", "sensor": "accel", "axis": "seed", "magnitude": "$level"}
    th = find_threshold(scripted_evaluator(), axis, 1.0, tol=0.005, seeds=[0, 1, 2])
    assert th.threshold == pytest.approx(0.25, abs=0.005)
    lo, hi = th.bracket
    assert lo <= 0.25 + 3e-4 and hi >= 0.25 - 3e-4 and hi - lo <= 0.005  # the bias is measured to ~3e-4
    assert len(th.runs) == 3 * len(th.levels)
    assert {t.seed for t in th.runs} == {0, 1, 2}
    _consistent(th)


def test_no_failure_up_to_the_limit_and_failure_at_the_identity_are_reported():
    ev = scripted_evaluator()
    th = find_threshold(ev, "FocalLengthError.scale", 1.2)
    assert not th.found and th.threshold is None and th.bracket == (1.2, None)
    assert "no failure up to 1.2" in str(th)
    always = scripted_evaluator(criterion=Criterion(max_rmse=-1.0))
    th = find_threshold(always, "ExtrinsicRotationError.angle", 2.0)
    assert th.bracket == (None, 0.0) and th.threshold == 0.0 and len(th.runs) == 1


def test_a_repeated_search_is_served_from_the_run_cache():
    ev = scripted_evaluator()
    first = find_threshold(ev, "ExtrinsicRotationError.angle", 2.0, tol=0.05)
    executed = ev.executed
    again = find_threshold(ev, "ExtrinsicRotationError.angle", 2.0, tol=0.05)
    assert ev.executed == executed and again.bracket == first.bracket
    assert ev.cache.hits >= len(again.runs)


def test_bad_limits_are_refused():
    with pytest.raises(VioGymError, match="identity"):
        find_threshold(scripted_evaluator(), "FocalLengthError.scale", 1.0)
    with pytest.raises(VioGymError, match="unknown perturbation"):
        find_threshold(scripted_evaluator(), "FocalError.scale", 1.1)
