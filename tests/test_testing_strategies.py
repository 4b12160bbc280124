"""Strategies: bounded, buildable, identity simplest, shrinking stops at the boundary."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, find, given, settings

from vio_gym.testing import strategies as vst
from vio_gym.wrappers import perturb
from vio_gym.wrappers.testing import tiny_env

FAST = settings(max_examples=15, deadline=None, database=None, suppress_health_check=list(HealthCheck))


@pytest.mark.parametrize("name", sorted(vst.STRATEGIES))
def test_every_strategy_builds_wrappers_and_its_simplest_value_is_the_identity(name):
    strategy = vst.perturbation(name)
    simplest = find(strategy, lambda e: True, settings=FAST)
    assert simplest["name"] == name and vst.is_identity(simplest)

    @FAST
    @given(strategy)
    def builds(entry):
        env = perturb(tiny_env(frames=3), [entry])
        env.reset(seed=0)

    builds()


def test_levels_stay_in_bounds_on_their_grid():
    @FAST
    @given(vst.level(0.89, 1.12, identity=1.0, resolution=0.001))
    def check(v):
        assert 0.89 <= v <= 1.12 and abs(round((v - 1.0) / 0.001) * 0.001 - (v - 1.0)) < 1e-12

    check()


@pytest.mark.parametrize("lo, hi, identity, res, fails, boundary", [
    (-2.0, 2.0, 0.0, 0.01, lambda v: v > 0.7, 0.71),
    (-2.0, 2.0, 0.0, 0.01, lambda v: v < -0.7, -0.71),
    (0.0, 0.5, 0.0, 0.001, lambda v: v > 0.25, 0.251),
    (0.89, 1.12, 1.0, 0.001, lambda v: v < 0.95, 0.949),
])
def test_shrinking_stops_at_the_smallest_failing_grid_point(lo, hi, identity, res, fails, boundary):
    found = find(vst.level(lo, hi, identity=identity, resolution=res), fails,
                 settings=settings(FAST, max_examples=200))
    assert found == pytest.approx(boundary)


def test_a_stack_shrinks_to_the_one_entry_that_matters():
    stack = vst.perturbations(vst.extrinsic_rotation(max_angle=2.0), vst.imu_bias(max_magnitude=0.5),
                              vst.focal_length(), vst.time_offset())
    assert find(stack, lambda s: True, settings=FAST) == []
    shrunk = find(stack, lambda s: any(e["name"] == "ImuBias" and e["magnitude"] > 0.25 for e in s),
                  settings=settings(FAST, max_examples=300))
    assert shrunk == [{"name": "ImuBias", "sensor": "accel", "magnitude": 0.251, "axis": "seed"}]


def test_time_offset_is_put_innermost():
    stack = vst.perturbations(vst.imu_bias(max_magnitude=0.5), vst.time_offset())
    drawn = find(stack, lambda s: len(s) == 2, settings=settings(FAST, max_examples=200))
    assert [e["name"] for e in drawn] == ["TimeOffset", "ImuBias"]
    perturb(tiny_env(frames=3), drawn).reset(seed=0)


def test_seeds_and_occlusion():
    assert find(vst.seeds(2), lambda s: True, settings=FAST) == 0
    occ = find(vst.occlusion(max_rate=0.5), lambda e: e["rate"] > 0.2, settings=settings(FAST, max_examples=200))
    assert occ["rate"] == pytest.approx(0.205) and occ["dynamics"] == 1.0
    with pytest.raises(Exception, match="no strategy"):
        vst.perturbation("ImuBais")


@pytest.mark.parametrize("module", ["vio_gym.search", "vio_gym.testing.strategies", "vio_gym.testing.tracking",
                                    "vio_gym.testing.scripted"])
def test_docstring_examples(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
