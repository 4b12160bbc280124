"""The stateful schedule search finds a known mid-run failure and shrinks it to that event."""

from __future__ import annotations

import math

import pytest

from vio_gym.errors import VioGymError
from vio_gym.search import Evaluator, ScheduleBudget, dimension, find_schedule_failure
from vio_gym.search.schedule import level_grid

SCRIPTED = "vio_gym.testing.scripted:ScriptedEvents"
QUIET = {"imu_noise": False, "imu_bias": False}


def evaluator(config, duration, **kw):
    return Evaluator(SCRIPTED, "synthetic/tunnel", estimator_config=config,
                     sequence_options={"duration": duration, **QUIET}, **kw)


def test_level_grid_weakest_first_without_identity():
    d = dimension("ExtrinsicRotationError.angle", -0.2, 0.3, 0.1)
    assert level_grid(d) == [0.1, -0.1, 0.2, -0.2, 0.3]
    assert level_grid(d, 0.5) == [0.1, -0.1]


@pytest.mark.slow
def test_accel_bias_step_after_init_is_found_and_shrunk_to_it():
    """ScriptedEvents fails on an accelerometer bias step > 0.25 m/s^2 with its onset after
    its 1 s initialisation (a bias there from the start is absorbed). Among bias and a
    harmless gyro bias, the search returns one accelerometer event within one grid step
    of 0.25 m/s^2 and of 1 s."""
    ev = evaluator({"max_accel_step": 0.25}, 4.0)
    dims = [dimension("ImuBias.magnitude", 0.0, 0.5, 0.05, sensor="accel", label="b_a"),
            dimension("ImuBias.magnitude", 0.0, 0.01, 0.002, sensor="gyro", label="b_g")]
    found = find_schedule_failure(ev, dims, horizon=4.0, onset_step=0.5, budget=ScheduleBudget(max_events=3),
                                  max_examples=40)
    assert found.found, found
    assert len(found.events) == 1
    (event,) = found.events
    assert event.label == "b_a"
    assert 0.25 < event.level <= 0.25 + 0.05 + 1e-9
    assert abs(event.onset - 1.0) <= 0.5 + 1e-9
    assert "failed" in " ".join(found.trial.violations)
    # the minimal schedule is a spec list with at / for, and it fails as run
    entry = found.perturbations[0]
    assert entry["name"] == "ImuBias" and entry["at"] == event.onset
    assert not ev(list(found.perturbations)).passed
    # the same event at its onset one grid step weaker passes: it is minimal in level
    weaker = {**entry, "magnitude": round(event.level - 0.05, 9)}
    assert ev([weaker]).passed
    # the shrinker's revisits came from the run cache
    assert found.executed < len(found.runs)
    assert ev.cache.hits > 0


@pytest.mark.slow
def test_black_occluder_over_40_percent_for_over_1_s_is_found():
    ev = evaluator({"max_occlusion": 0.4, "max_occlusion_duration": 1.0}, 4.0)
    dims = [dimension("Occlusion.rate", 0.0, 0.8, 0.1, style="black", label="occluder")]
    found = find_schedule_failure(ev, dims, horizon=4.0, onset_step=0.5, budget=ScheduleBudget(max_events=2),
                                  max_examples=30)
    assert found.found, found
    (event,) = found.events
    # the bound is on the black share measured in the image: the occluder's (to 0.5 % of
    # the image) plus the tunnel's own black pixels (~0.15 %), so 40 % may count as over
    assert abs(event.level - 0.4) <= 0.1 + 1e-9
    assert event.duration is not None and 1.0 < event.duration <= 1.5 + 1e-9
    shorter = {**found.perturbations[0], "for": 1.0}
    assert ev([shorter]).passed
    weaker = {**found.perturbations[0], "rate": round(event.level - 0.1, 9)}
    assert ev([weaker]).passed


def test_budget_bounds_what_is_searched():
    """Strength capped below the bound: nothing fails, and no run went beyond the budget."""
    ev = evaluator({"max_accel_step": 0.25}, 3.0)
    dims = [dimension("ImuBias.magnitude", 0.0, 0.5, 0.05, sensor="accel")]
    budget = ScheduleBudget(max_events=2, max_strength=0.4, max_duration=2.0)
    found = find_schedule_failure(ev, dims, horizon=3.0, onset_step=1.0, budget=budget, max_examples=8)
    assert not found.found and found.trial is None
    assert found.runs
    for trial in found.runs:
        assert len(trial.perturbations) <= 2
        total = 0.0
        for e in trial.perturbations:
            assert e["magnitude"] <= 0.2 + 1e-9
            total += min(e.get("for", math.inf), 3.0 - e["at"])  # seconds within the mission
        assert total <= 2.0 + 1e-9
    assert found.to_dict()["found"] is False


def test_bad_arguments_name_the_field():
    ev = evaluator({"max_accel_step": 0.25}, 3.0)
    dims = [dimension("ImuBias.magnitude", 0.0, 0.5, 0.05, sensor="accel")]
    with pytest.raises(VioGymError) as e:
        find_schedule_failure(ev, dims, horizon=0.0)
    assert e.value.field == "horizon"
    with pytest.raises(VioGymError) as e:
        ScheduleBudget(max_events=0)
    assert e.value.field == "max_events"
    with pytest.raises(VioGymError) as e:
        ScheduleBudget(max_energy=math.nan)
    assert e.value.field == "max_energy"
    with pytest.raises(VioGymError) as e:
        find_schedule_failure(ev, dims, horizon=3.0, budget=ScheduleBudget(max_strength=0.01))
    assert e.value.field == "space"
