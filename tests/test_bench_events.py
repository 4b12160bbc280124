"""bench/bench_events.py: one real run per case, scored per event, and the section it writes."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(ROOT / "bench"))
    spec = importlib.util.spec_from_file_location("bench_events", ROOT / "bench" / "bench_events.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow  # two 4 s runs of the rendered tunnel: ~5 s idle, minutes at a load of 20
def test_episode_scores_the_scheduled_event_and_the_baseline_a_virtual_one(bench):
    onset = 2.0
    burst = [{"name": "Occlusion", "rate": 0.6, "style": "black", "at": f"{onset:g} s", "for": "1 s"}]
    jobs = {case: {"key": f"gt_replay/{case}/0", "estimator": "gt_replay", "case": case, "seed": 0,
                   "duration": 4.0, "perturbations": perts, "onset": onset}
            for case, perts in (("baseline", []), ("burst", burst))}
    runs = {j["key"]: bench.episode(j) for j in jobs.values()}
    base, hit = runs["gt_replay/baseline/0"], runs["gt_replay/burst/0"]
    (b,) = base["events"]
    (e,) = hit["events"]
    assert b["wrapper"] == "none" and b["start"] == onset and b["outcome"] == "unaffected"
    assert (e["wrapper"], e["start"], e["end"]) == ("Occlusion", onset, onset + 1.0)
    assert e["outcome"] == "unaffected"  # the ground-truth replay does not look at the images
    assert e["growth_1s"] == pytest.approx(0.0, abs=1e-9)
    record = {"duration_s": 4.0, "seeds": [0], "estimators": ["gt_replay"], "skipped": {"openvins": "not built"},
              "runs": runs, "workers": 1, "wall_s": 1.0,
              "load_end": "1.0/1.0/1.0"}
    md = bench.markdown(record)
    assert md.startswith("## Faults in time: event metrics (`bench/bench_events.py`)")
    assert "`openvins` skipped: not built" in md
    assert md.count("| `gt_replay` |") == 2 + 1  # two runs, one side-by-side row
    assert "60 % occluder, 10-13 s" in md  # the bench's own case titles


def test_cases_schedule_each_fault_at_the_onset(bench):
    from vio_gym.wrappers.schedule import Schedule

    for case, perts in bench.CASES.items():
        for p in perts:
            keys = {k: v for k, v in p.items() if k in ("at", "for")}
            assert Schedule.from_spec(keys).onset() == pytest.approx(bench.ONSET), case
