"""Event metrics end to end (issue 29): real scheduled events, through run_episode, a sweep's
record.json and results table, the report's timeline and the card.

The sweep plays ``ScriptedEvents`` (a ground-truth replay that loses track when more than
40 % of the image is black for over 1 s): a 0.5 s burst it tolerates and a 2 s burst it
does not, so each event's outcome is known. ``msckf`` meets a real 3 deg extrinsic bump.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import matplotlib.image
import pytest
import yaml

from vio_gym.cli import main

pytestmark = pytest.mark.slow  # a 3-run sweep, a report and a card; msckf on 10 s of tunnel

SCRIPTED = "vio_gym.testing.scripted:ScriptedEvents"
OPTIONS = {"duration": 6.0, "imu_noise": False, "imu_bias": False}
SHORT = {"name": "Occlusion", "rate": 0.6, "style": "black", "at": "1.5 s", "for": "0.5 s"}
LONG = {"name": "Occlusion", "rate": 0.6, "style": "black", "at": "3 s", "for": "2 s"}


def scenario(tmp: Path) -> Path:
    data = {
        "name": "events-e2e",
        "sequences": [{"id": "synthetic/tunnel", "options": OPTIONS}],
        "estimators": [{"name": SCRIPTED, "label": "scripted",
                        "config": {"max_occlusion": 0.4, "max_occlusion_duration": 1.0}}],
        "seeds": [0],
        "failure_rule": {"lost_timeout": 1.0},
        "timeout": 300,
        "baseline": True,
        "protocols": {"bursts": {"kind": "list", "runs": [
            {"label": "short", "perturbations": [SHORT]},
            {"label": "short_then_long", "perturbations": [SHORT, LONG]}]}},
    }
    path = tmp / "events.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("events")
    out = tmp / "results"
    assert main(["sweep", str(scenario(tmp)), "--out", str(out), "--allow-import", "--quiet"]) == 0
    assert main(["report", str(out)]) == 0
    assert main(["card", str(out)]) == 0
    return out


def records(results: Path) -> dict[str, dict]:
    out = {}
    for p in (results / "runs").glob("*/record.json"):
        doc = json.loads(p.read_text())
        out[doc["spec"]["tags"].get("parameter") or doc["spec"]["tags"].get("protocol")] = doc
    return out


def test_record_json_holds_each_event_with_its_metrics_and_a_timeline(results):
    recs = records(results)
    base = recs["baseline"]
    assert "events" not in base and "event0_outcome" not in base["metrics"]
    short = recs["short"]
    (e,) = short["events"]
    assert (e["wrapper"], e["argument"], e["level"], e["kind"]) == ("Occlusion", "rate", 0.6, "window")
    assert (e["start"], e["end"]) == (1.5, 2.0)
    assert e["outcome"] == "unaffected" and e["recovery_time"] == 0.0 and e["growth_2s"] < 1e-6
    both = recs["short_then_long"]
    first, second = both["events"]
    assert first["outcome"] == "unaffected"  # the later failure is the later event's
    assert second["outcome"] == "failed" and second["failure_reason"] == "lost"
    # lost once black has lasted over 1 s (from 4.0 s), failed after 1 s more
    assert 2.0 <= second["failure_after"] <= 2.2
    assert both["status"] == "failed"
    assert both["failure_time"] == pytest.approx(both["metrics"]["mission_start"] + 3.0 + second["failure_after"])
    tl = both["timeline"]
    assert len(tl["t"]) == len(tl["status"]) == len(tl["rate"]) == len(tl["error"]) > 50
    assert 2 in tl["status"]  # LOST frames before the failure
    assert both["metrics"]["event1_outcome"] == "failed"
    assert both["metrics"]["event1_label"] == "Occlusion rate 0.6 at 3 s for 2 s"


def test_results_table_report_and_card_show_the_events(results):
    with open(results / "report" / "results.csv", newline="") as fh:
        rows = {r["parameter"] if r["protocol"] != "baseline" else "baseline": r
                for r in csv.DictReader(fh)}
    assert rows["short_then_long"]["event1_outcome"] == "failed"
    assert rows["short"]["event0_outcome"] == "unaffected"
    assert rows["baseline"].get("event0_outcome", "") == ""
    rep = results / "report"
    with open(rep / "events.csv", newline="") as fh:
        ev = list(csv.DictReader(fh))
    assert sorted(r["outcome"] for r in ev) == ["failed", "unaffected", "unaffected"]
    pngs = sorted(rep.glob("timeline_*.png"))
    assert len(pngs) == 2
    page = (rep / "index.html").read_text()
    for p in pngs:
        img = matplotlib.image.imread(p)
        assert img.shape[0] > 400 and img.shape[1] > 800 and img[..., :3].std() > 0.01
        assert f"src='{p.name}'" in page
    assert "Events: scheduled faults" in page
    (card,) = sorted((results / "cards").glob("*.md"))
    text = card.read_text()
    assert "## Scheduled events" in text
    assert "Unaffected by Occlusion rate 0.6 at 1.5 s for 0.5 s" in text
    assert "Does not recover from Occlusion rate 0.6 at 3 s for 2 s on 1 of 1 runs: 1 failed (lost)" in text


def test_msckf_meets_a_real_extrinsic_bump():
    """A 3 deg bump of the camera mount at 5 s: msckf's error rate and its error 1 s after
    the onset grow far beyond what the same run shows unperturbed for a virtual event at
    the same onset."""
    from vio_gym.env import VioEnv
    from vio_gym.estimators import make_estimator
    from vio_gym.metrics.events import body_truth_of, score_events
    from vio_gym.run import run_episode
    from vio_gym.wrappers import perturb

    def env():
        return VioEnv("synthetic/tunnel", sequence_options={"duration": 10.0})

    bumped = perturb(env(), [{"name": "ExtrinsicRotationError", "angle": 3.0, "at": "5 s"}])
    res = run_episode(bumped, make_estimator("msckf"), seed=0)
    (e,) = res.events
    assert (e["wrapper"], e["start"], e["models"]) == ("ExtrinsicRotationError", 5.0, "world")
    assert e["tracking_at_onset"] and e["anchor_time"] == pytest.approx(5.0)
    json.dumps(res.to_dict()["events"], allow_nan=False)
    clean_env = env()
    clean = run_episode(clean_env, make_estimator("msckf"), seed=0)
    virtual = {**e, "wrapper": "none", "level": 0.0}
    (c,) = score_events(clean.record, body_truth_of(clean_env.unwrapped.sequence), [virtual],
                        float(clean_env.unwrapped.frame_times[0]))
    # (the unperturbed run's rate may pass the bound on its own noise: it is the yardstick here)
    said = {k: (e[k], c[k]) for k in ("outcome", "peak_rate", "rate_bound", "growth_1s", "growth_2s")}
    assert e["outcome"] in ("recovered", "does not recover", "failed"), said
    assert e["peak_rate"] > 3 * c["peak_rate"], said
    grown = e["growth_1s"] if e["growth_1s"] is not None else math.inf
    assert grown > 3 * c["growth_1s"], said
