"""find_failure: hypothesis finds which axes break the scripted estimator, then thresholds."""

from __future__ import annotations

import pytest
from search_helpers import scripted_evaluator

from vio_gym.search import dimension, find_failure, parse_dimension

BOX = [
    dimension("ExtrinsicRotationError.angle", -2.0, 2.0, 0.01, label="R_IC"),
    dimension("ImuBias.magnitude", 0.0, 0.5, 0.001, label="b_a", sensor="accel"),
    dimension("FocalLengthError.scale", 0.9, 1.1, 0.001, label="f"),
    dimension("PrincipalPointError.offset", -20.0, 20.0, 0.1, label="c_p"),
]


def test_failure_search_reports_only_the_axes_that_matter_and_their_thresholds():
    ev = scripted_evaluator()
    res = find_failure(ev, BOX, max_examples=30, tol=[0.01, 0.005, None, None])
    assert set(res.axes) == {"R_IC", "b_a"}
    for e in res.examples:  # each cause alone, shrunk to its boundary (within a grid step or two)
        assert len(e.levels) == 1 and not e.trial.passed
    levels = {k: v for e in res.examples for k, v in e.levels.items()}
    assert abs(levels["R_IC"]) == pytest.approx(0.7, abs=0.021)
    assert levels["b_a"] == pytest.approx(0.25, abs=0.003)
    assert abs(res.thresholds["R_IC"].threshold) == pytest.approx(0.7, abs=0.01)
    assert res.thresholds["b_a"].threshold == pytest.approx(0.25, abs=0.005)
    assert set(res.thresholds) == {"R_IC", "b_a"}
    assert res.executed < len(res.runs)  # shrinking revisits came from the cache


def test_a_box_inside_the_bounds_has_no_failure():
    box = {"R_IC": ("ExtrinsicRotationError.angle", -0.6, 0.6, 0.01), "f": ("FocalLengthError.scale", 0.95, 1.05)}
    res = find_failure(scripted_evaluator(), box, max_examples=12)
    assert not res.found and res.axes == () and res.thresholds == {}
    assert 0 < res.executed <= 12


def test_dimension_text_form():
    d = parse_dimension("b_a=ImuBias.magnitude:0:0.5:0.001,sensor=accel,axis=z")
    assert d.label == "b_a" and (d.low, d.high, d.resolution) == (0.0, 0.5, 0.001)
    assert d.axis.entry(0.2) == {"name": "ImuBias", "sensor": "accel", "axis": "z", "magnitude": 0.2}
    assert d.snap(0.12345) == 0.123
    with pytest.raises(Exception, match="identity"):
        parse_dimension("FocalLengthError.scale:1.01:1.1")
    with pytest.raises(Exception, match="no argument"):
        parse_dimension("ImuBias.magnitud:0:1")
