"""The README's main job in small: ``vio-gym sweep scenarios/smoke.yaml`` then
``vio-gym report``, end to end, and what the report's files hold."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib.image
import pytest

from vio_gym.cli import main

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow  # 22 runs and a report: ~20-70 s wall here, depending on load


def warm_frame_cache(duration: float) -> None:
    """Render the tunnel's frames once here, so run processes read them from the cache."""
    from vio_gym.data import open_sequence

    seq = open_sequence("synthetic/tunnel", duration=duration)
    for i in range(len(seq.frame_times)):
        seq.images(i)
    seq.close()


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    warm_frame_cache(3.0)
    out = tmp_path_factory.mktemp("smoke") / "results"
    assert main(["sweep", str(ROOT / "scenarios" / "smoke.yaml"), "--out", str(out), "--quiet"]) == 0
    assert main(["report", str(out)]) == 0
    return out


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_report_files_are_real_pngs_and_a_page_that_links_them(smoke):
    rep = smoke / "report"
    names = {p.name for p in rep.iterdir()}
    expected = {"index.html", "results.csv", "sensitivity_oat.png", "thresholds_oat.csv",
                "heatmap_occlusion.png", "heatmap_occlusion.csv",
                "gallery_oat_gt_replay.png", "gallery_oat_dead_reckoning.png"}
    assert expected <= names
    page = (rep / "index.html").read_text()
    for png in (n for n in expected if n.endswith(".png")):
        img = matplotlib.image.imread(rep / png)
        assert img.shape[0] > 300 and img.shape[1] > 300
        assert img[..., :3].std() > 0.01  # not a blank canvas
        assert f"src='{png}'" in page
    assert "22 of 22 planned runs finished" in page


def test_results_table_holds_every_run_with_its_metrics(smoke, tmp_path):
    rows = read_csv(smoke / "report" / "results.csv")
    assert len(rows) == 22  # 2 estimators x (baseline + 6 oat + 4 grid)
    # dead reckoning under 10x the nominal accelerometer bias drifts off silently (over 1 m and
    # 0.3 of the distance travelled): the default rule ends its track there (a failed run)
    failed = [(r["label"], r["parameter"], r["level"]) for r in rows if r["status"] != "ok"]
    assert failed == [("dead_reckoning", "b_a", "1.0")]
    assert [r["reason"].split(":")[0] for r in rows if r["status"] != "ok"] == ["silent_divergence"]
    gt = [r for r in rows if r["label"] == "gt_replay"]
    assert all(float(r["ate_rmse"]) < 1e-6 for r in gt)  # replaying the truth is exact
    dr = {(r["parameter"], r["level"]): float(r["ate_rmse"]) for r in rows
          if r["label"] == "dead_reckoning" and r["protocol"] == "oat"}
    assert dr[("b_a", "1.0")] > 3 * dr[("b_a", "0.0")]  # 10x the nominal bias hurts dead reckoning
    assert dr[("f", "0.95")] == pytest.approx(dr[("f", "1.0")])  # a camera belief it never reads
    # the CLI export gives the same rows
    assert main(["results", str(smoke), "--csv", str(tmp_path / "t.csv")]) == 0
    assert [r["run_id"] for r in read_csv(tmp_path / "t.csv")] == [r["run_id"] for r in rows]


def test_threshold_table_has_a_row_per_estimator_and_parameter(smoke):
    rows = read_csv(smoke / "report" / "thresholds_oat.csv")
    assert sorted((r["estimator"], r["parameter"]) for r in rows) == [
        ("dead_reckoning", "b_a"), ("dead_reckoning", "f"), ("gt_replay", "b_a"), ("gt_replay", "f")]
    by = {(r["estimator"], r["parameter"]): r for r in rows}
    ba = by[("dead_reckoning", "b_a")]
    assert float(ba["nominal"]) == 0.0 and ba["failed"] == "1" and ba["runs"] == "3"
    # b_a = 1 diverges silently (its track ends there) with over 3 x the nominal error: not
    # tolerated by the one criterion of card, report and gate, so the table says so too
    assert float(ba["threshold_high"]) == 1.0 and ba["bracket_high"] == "[0, 1]"
    assert 0.5 < float(ba["coverage_mean"]) < 1.0  # the diverged run's coverage ends at its divergence
    assert float(ba["rel_rmse_max"]) > 3 and float(ba["rel_rmse_max_level"]) == 1.0


def test_heatmap_table_is_the_rate_by_dynamics_grid(smoke):
    rows = read_csv(smoke / "report" / "heatmap_occlusion.csv")
    cells = sorted((r["estimator"], float(r["rate"]), float(r["dynamics"])) for r in rows)
    assert cells == sorted((e, p, d) for e in ("dead_reckoning", "gt_replay")
                           for p in (10.0, 50.0) for d in (1.0, 10.0))


def test_gallery_runs_are_stored_with_their_trajectories(smoke):
    plan = json.loads((smoke / "plan.json").read_text())
    assert len(plan["runs"]) == 22
    for run in plan["runs"]:
        doc = json.loads((smoke / "runs" / run["run_id"] / "record.json").read_text())
        assert set(doc["files"]) == {"trajectory", "ground_truth"}
        assert doc["versions"]["vio_gym"] and doc["versions"]["numpy"]
        # the stack as the wrappers recorded it: every asked-for argument, defaults added
        asked = run["spec"]["perturbations"]
        recorded = doc["perturbation_spec"]
        assert len(recorded) == len(asked)
        for a, r in zip(asked, recorded):
            assert {k: r[k] for k in a} == a


def test_rerun_of_a_finished_sweep_runs_nothing(smoke, capsys):
    assert main(["sweep", str(ROOT / "scenarios" / "smoke.yaml"), "--out", str(smoke)]) == 0
    assert "22 already finished, 0 to run" in capsys.readouterr().err
