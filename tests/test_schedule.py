"""Schedules (vio_gym.wrappers.schedule): the factor of every form, its grammar errors,
events and the live schedule the Adversary sets."""

from __future__ import annotations

import numpy as np
import pytest

from vio_gym.errors import PerturbationError
from vio_gym.wrappers.schedule import CONSTANT, Event, LiveSchedule, Schedule, parse_time


def test_constant_is_one_everywhere():
    assert CONSTANT.constant and Schedule.from_spec({}).constant and Schedule.from_spec(None).constant
    assert CONSTANT.factors(np.array([-1.0, 0.0, 5.0, 1e6])).tolist() == [1.0] * 4
    assert CONSTANT.events("ImuBias", 0, "magnitude", 0.1, "measurement") == []


def test_step_and_window():
    s = Schedule.from_spec({"at": "10 s"})
    assert [s.factor(t) for t in (0.0, 9.99, 10.0, 10.0 - 1e-12, 100.0)] == [0, 0, 1, 1, 1]
    w = Schedule.from_spec({"at": 8.0, "for": "3000 ms"})
    assert [w.factor(t) for t in (7.9, 8.0, 10.9, 11.0, 12.0)] == [0, 1, 1, 0, 0]
    assert Schedule.from_spec({"for": 2}).factor(1.0) == 1.0  # from 0
    assert Schedule.from_spec(w.to_dict()) == w


def test_ramp_up_down_monotone():
    up = Schedule.from_spec({"ramp": ["5 s", "20 s"]})
    t = np.linspace(0, 30, 301)
    f = up.factors(t)
    assert f[0] == 0.0 and f[-1] == 1.0 and np.all(np.diff(f) >= 0)
    assert up.factor(12.5) == pytest.approx(0.5)
    down = Schedule.from_spec({"ramp": {"start": 5, "end": 20, "from": 1, "to": 0}})
    g = down.factors(t)
    assert g[0] == 1.0 and g[-1] == 0.0 and np.all(np.diff(g) <= 0)
    assert Schedule.from_spec(down.to_dict()) == down
    (ev,) = down.events("ImuBias", 0, "magnitude", 0.4, "measurement")
    assert (ev.start, ev.end) == (0.0, 20.0)


def test_pulses():
    s = Schedule.from_spec({"at": 2, "pulses": {"period": "1 s", "width": "200 ms", "count": 3}})
    on = [t for t in np.round(np.arange(0, 6, 0.1), 6) if s.factor(t) == 1.0]
    assert on == [2.0, 2.1, 3.0, 3.1, 4.0, 4.1]
    evs = s.events("Occlusion", 1, "rate", 0.6, "measurement")
    assert [(e.start, e.end) for e in evs] == [(2.0, 2.2), (3.0, 3.2), (4.0, 4.2)]


def test_profiles_linear_and_held():
    lin = Schedule.from_spec({"profile": [[5, 0], [10, 1], [15, 0.5]]})
    assert [lin.factor(t) for t in (0, 5, 7.5, 10, 12.5, 15, 99)] == [0, 0, 0.5, 1, 0.75, 0.5, 0.5]
    held = Schedule.from_spec({"steps": [[5, 0.25], [10, 1], [15, 0]]})
    assert [held.factor(t) for t in (0, 5, 7.5, 10, 14.9, 15, 99)] == [0, 0.25, 0.25, 1, 1, 0, 0]
    assert Schedule.from_spec({"profile": {"knots": [[5, 0.25], [10, 1]], "interpolation": "hold"}}).factor(7) == 0.25
    (ev,) = held.events("ImuBias", 0, "magnitude", 0.4, "measurement")
    assert (ev.kind, ev.start, ev.end) == ("profile", 5.0, 15.0)
    (ev,) = lin.events("ImuBias", 0, "magnitude", 0.4, "measurement")
    assert (ev.start, ev.end) == (5.0, None)
    for s in (lin, held):
        assert Schedule.from_spec(s.to_dict()) == s


def test_knot_levels_through_callback():
    s = Schedule.from_spec({"profile": [[0, "0.75 deg"], [1, "1.5 deg"]]},
                           to_fraction=lambda text, field: float(text.split()[0]) / 1.5)
    assert s.factor(0.0) == 0.5 and s.factor(1.0) == 1.0


@pytest.mark.parametrize("spec, field", [
    ({"at": -1}, "at"), ({"at": "10 parsecs"}, "at"), ({"at": True}, "at"), ({"at": float("nan")}, "at"),
    ({"at": 1, "ramp": [0, 1]}, "at"), ({"for": 0}, "for"), ({"ramp": [3, 1]}, "ramp"),
    ({"ramp": [1]}, "ramp"), ({"ramp": {"start": 0}}, "ramp.end"), ({"ramp": {"start": 0, "end": 1, "by": 2}}, "ramp.by"),
    ({"pulses": {"period": 1, "width": 2, "count": 1}}, "pulses.width"),
    ({"pulses": {"period": 1, "width": 0.5}}, "pulses.count"),
    ({"pulses": {"period": 1, "width": 0.5, "count": 0}}, "pulses.count"),
    ({"profile": []}, "profile"), ({"profile": [[1, 0.5], [1, 0.6]]}, "profile[1]"),
    ({"profile": [[1, 2.0]]}, "profile[0]"), ({"steps": [[0, 1]], "ramp": [0, 1]}, "steps"),
    ({"profile": {"knots": [[0, 1]], "interpolation": "cubic"}}, "profile.interpolation"),
    ({"at": 1, "for": 1, "pulses": {"period": 1, "width": 0.5, "count": 2}}, "for"),
    ({"onset": 1}, "onset"),
])
def test_grammar_errors_name_the_key(spec, field):
    with pytest.raises(PerturbationError) as exc:
        Schedule.from_spec(spec)
    assert exc.value.field == field
    assert "\n" not in str(exc.value)


def test_parse_time_units():
    assert parse_time("500 ms", "at") == 0.5
    assert parse_time("2 min", "at") == 120.0
    assert parse_time(3, "at") == 3.0


def test_event_round_trip_and_label():
    e = Schedule.from_spec({"at": 10}).events("ExtrinsicRotationError", 2, "angle", 1.5, "world")[0]
    assert e.label() == "ExtrinsicRotationError angle 1.5 deg at 10 s"
    d = e.to_dict()
    assert Event.from_dict({**d, "recovery_time": 2.1}) == e
    w = Schedule.from_spec({"at": 8, "for": 3}).events("Occlusion", 0, "rate", 0.6, "measurement")[0]
    assert w.label() == "Occlusion rate 0.6 at 8 s for 3 s"
    with pytest.raises(PerturbationError):
        Event.from_dict({**d, "kind": "earthquake"})


def test_live_schedule():
    s = LiveSchedule()
    assert s.factor(0.0) == 0.0
    s.set(0.5, from_time=1.0)
    s.set(1.0, from_time=2.0)
    s.set(0.0, from_time=3.0)
    assert [s.factor(t) for t in (0.5, 1.0, 1.5, 2.5, 3.5)] == [0, 0.5, 0.5, 1, 0]
    with pytest.raises(PerturbationError):
        s.set(0.2, from_time=2.5)
    with pytest.raises(PerturbationError):
        s.set(1.5, from_time=4.0)
    (ev,) = s.events("Occlusion", 0, "rate", 0.6, "measurement")
    assert (ev.start, ev.end) == (1.0, 3.0)
    replay = Schedule.from_spec(s.to_dict())
    t = np.linspace(0, 5, 51)
    assert np.array_equal(replay.factors(t), s.factors(t))
    s.reset()
    assert s.factor(2.5) == 0.0
