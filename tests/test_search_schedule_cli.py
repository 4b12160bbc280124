"""vio-gym search schedule: the minimal failing schedule, runs in the result store; bad input exit 2."""

from __future__ import annotations

import json

import pytest

from vio_gym.cli import main
from vio_gym.sweep import ResultStore

SCRIPTED = "vio_gym.testing.scripted:ScriptedEvents"
OPTS = ["-o", "duration=3", "-o", "imu_noise=false", "-o", "imu_bias=false"]
BASE = ["search", "schedule", "--allow-import", "--estimator", SCRIPTED, "--config",
        json.dumps({"max_accel_step": 0.25}), *OPTS]


@pytest.mark.slow
def test_schedule_search_writes_the_minimal_schedule_and_its_runs(tmp_path, capsys):
    out = tmp_path / "search"
    args = [*BASE, "--dim", "b_a=ImuBias.magnitude:0:0.5:0.1,sensor=accel", "--onset-step", "0.5",
            "--duration-step", "1", "--max-events", "2", "--max-examples", "15", "--out", str(out),
            "--json", str(tmp_path / "schedule.json")]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "minimal failing schedule: b_a 0.3 at" in text
    result = json.loads((tmp_path / "schedule.json").read_text())
    assert result["found"] and len(result["events"]) == 1
    (event,) = result["events"]
    assert event["level"] == pytest.approx(0.3)
    # the bias changes (its onset, or its end: a step back down) within a grid step of
    # the end of the estimator's 1 s initialisation
    changes = [event["onset"]] + ([] if event["duration"] is None else [event["onset"] + event["duration"]])
    assert any(abs(c - 1.0) <= 0.5 for c in changes)
    assert result["perturbations"][0]["at"] == event["onset"]
    with ResultStore(out) as store:
        rows = store.rows()
    assert len(rows) == result["executed"] and {r["protocol"] for r in rows} == {"search-schedule"}
    assert {r["status"] for r in rows} == {"ok", "failed"}


@pytest.mark.parametrize("extra, flag", [
    (["--max-events", "0"], "--max-events"),
    (["--onset-step", "-1"], "--onset-step"),
    (["--max-strength", "2"], "--max-strength"),
    (["--horizon", "nan"], "--horizon"),
    (["--max-examples", "0"], "--max-examples"),
])
def test_bad_flags_exit_2_naming_the_flag(tmp_path, capsys, extra, flag):
    out = tmp_path / "nothing"
    args = [*BASE, "--dim", "ImuBias.magnitude:0:0.5:0.1,sensor=accel", *extra, "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and flag in err, err
    assert not out.exists()


def test_horizon_needed_without_a_duration(tmp_path, capsys):
    out = tmp_path / "nothing"
    assert main(["search", "schedule", "--dim", "ImuBias.magnitude:0:0.5:0.1,sensor=accel", "--out", str(out)]) == 2
    assert "--horizon" in capsys.readouterr().err
    assert not out.exists()


GOOD_SPACE = """\
dimensions:
  - b_a=ImuBias.magnitude:0:0.5:0.05,sensor=accel
  - {axis: Occlusion.rate, low: 0, high: 0.8, resolution: 0.1, label: occluder, style: black}
horizon: 3
onset_step: 0.5
budget: {max_events: 2, max_duration: 2.5}
"""


def test_a_space_file_is_read_and_checked(tmp_path):
    from vio_gym.search.schedule import load_schedule_space

    path = tmp_path / "space.yaml"
    path.write_text(GOOD_SPACE)
    space = load_schedule_space(path)
    assert [d.label for d in space["dimensions"]] == ["b_a", "occluder"]
    assert space["dimensions"][1].axis.fixed == {"style": "black"}
    assert space["horizon"] == 3.0 and space["onset_step"] == 0.5
    assert space["budget"].max_events == 2 and space["budget"].max_duration == 2.5


@pytest.mark.parametrize("text, field", [
    (GOOD_SPACE.replace("horizon: 3", "horizon: -3"), "horizon"),
    (GOOD_SPACE.replace("max_events: 2", "max_events: 0"), "budget.max_events"),
    (GOOD_SPACE.replace("max_events: 2", "max_event: 2"), "budget.max_event"),
    (GOOD_SPACE.replace("Occlusion.rate", "Occlusion.rat"), "dimensions[1]"),
    (GOOD_SPACE.replace("low: 0,", "low: 0.5,"), "dimensions[1]"),
    (GOOD_SPACE.replace("style: black", "style: /etc/passwd"), "dimensions[1]"),
    (GOOD_SPACE.replace("horizon: 3", "horizons: 3"), "horizons"),
    ("dimensions: []\n", "dimensions"),
])
def test_a_bad_space_file_exits_2_naming_file_and_field(tmp_path, capsys, text, field):
    path = tmp_path / "space.yaml"
    path.write_text(text)
    out = tmp_path / "nothing"
    assert main([*BASE, "--space", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "space.yaml" in err and field in err, err
    assert not out.exists()


@pytest.mark.slow
def test_the_space_file_fills_the_flags_not_given(tmp_path, capsys):
    path = tmp_path / "space.yaml"
    path.write_text(GOOD_SPACE)
    out = tmp_path / "search"
    assert main([*BASE, "--space", str(path), "--max-events", "1", "--max-examples", "2", "--out", str(out),
                 "--json", str(tmp_path / "r.json")]) == 0
    result = json.loads((tmp_path / "r.json").read_text())
    # max_events from the flag, max_duration from the file
    assert result["budget"] == {"max_events": 1, "max_strength": 1.0, "max_duration": 2.5, "max_energy": None}
    assert result["runs"] >= 1
