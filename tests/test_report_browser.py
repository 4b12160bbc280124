"""The report and the cards in a real browser (headless Chromium from Debian): the page
renders, every image loads, nothing overflows at 1280 px.

The report is the demo's layout (``scenarios/demo.yaml``: five one-at-a-time parameters,
a 3 x 3 occlusion grid) run by two scripted estimators, one of which never initialises
past its bounds, so the page holds failed and never-initialised runs, galleries of failed
runs and long failure reasons -- what made the old page overflow. A page that does
overflow is caught (the check can fail).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml
from _browser import Browser, chromium_path, serve

from vio_gym.cli import main
from vio_gym.sweep import ResultStore, execute_run
from vio_gym.sweep.scenario import parse_scenario, scenario_summary

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.slow,  # 140 runs in process, a report, two cards and a browser: ~40 s CPU
    pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed (apt-get install chromium)"),
]
SCRIPTED = "vio_gym.testing.scripted:ScriptedReplay"


@pytest.fixture(scope="module")
def demo_like(tmp_path_factory) -> Path:
    data = yaml.safe_load((ROOT / "scenarios" / "demo.yaml").read_text())
    data.update(
        name="demo-scripted", seeds=[0, 1],
        sequences=[{"id": "synthetic/tunnel", "options": {"duration": 2.0, "imu_noise": False, "imu_bias": False}}],
        estimators=[
            {"name": SCRIPTED, "label": "filter_like", "config": {
                "max_rotation_deg": 0.7, "max_accel_bias": 0.25, "max_focal_ratio": 0.06, "position_noise": 0.01}},
            {"name": SCRIPTED, "label": "never_inits", "config": {
                "max_rotation_deg": 1.5, "max_principal_point_px": 30, "max_focal_ratio": 0.03, "trigger_time": 0.0,
                "position_noise": 0.02}},
        ],
        levels="paper",
    )
    sc = parse_scenario(data, allow_import=True)
    out = tmp_path_factory.mktemp("browser") / "results"
    specs = sc.expand()
    with ResultStore(out, create=True) as store:
        store.begin(sc.name, yaml.safe_dump(data), scenario_summary(sc), specs)
        for spec in specs:
            store.write(execute_run(spec))
    assert main(["report", str(out)]) == 0
    assert main(["card", str(out)]) == 0
    return out


def test_report_renders_every_image_loads_nothing_overflows_at_1280(demo_like, tmp_path):
    with serve(demo_like) as url, Browser(tmp_path / "profile") as b:
        b.open(f"{url}/report/index.html")
        page = b.check()
        shot = b.screenshot(tmp_path / "report.png")
        keep = os.environ.get("VIO_GYM_KEEP_SCREENSHOTS")
        if keep:
            (Path(keep) / "report.png").write_bytes(shot.read_bytes())
    assert page["title"] == "vio-gym report: demo-scripted"
    srcs = {i["src"] for i in page["images"]}
    assert {"sensitivity_oat.png", "heatmap_occlusion.png", "gallery_oat_filter_like.png",
            "gallery_oat_never_inits.png"} <= srcs
    assert all(i["ok"] for i in page["images"]), [i for i in page["images"] if not i["ok"]]
    assert all(i["shownWidth"] <= 1280 for i in page["images"])
    assert page["scrollWidth"] <= page["width"] == 1280
    assert page["overflowing"] == []
    assert shot.stat().st_size > 50_000  # a page with figures, not a blank one


def test_cards_render_without_overflow(demo_like, tmp_path):
    cards = sorted(p.name for p in (demo_like / "cards").glob("*.html") if p.name != "index.html")
    assert cards == ["filter_like--synthetic_tunnel.html", "never_inits--synthetic_tunnel.html"]
    with serve(demo_like) as url, Browser(tmp_path / "profile") as b:
        for name in (*cards, "index.html"):
            b.open(f"{url}/cards/{name}")
            page = b.check()
            assert page["scrollWidth"] <= 1280 and page["overflowing"] == [], (name, page["overflowing"])
        b.screenshot(tmp_path / "card.png")


def test_the_check_catches_a_page_that_overflows(tmp_path):
    wide = "".join(f"<td>cell-{i}-with-a-long-unbreakable-name</td>" for i in range(40))
    (tmp_path / "wide.html").write_text(f"<!DOCTYPE html><html><body><table><tr>{wide}</tr></table>"
                                        "<img src='missing.png'></body></html>")
    with serve(tmp_path) as url, Browser(tmp_path / "profile") as b:
        b.open(f"{url}/wide.html")
        page = b.check()
    assert page["scrollWidth"] > 1280 and page["overflowing"]
    assert [i["ok"] for i in page["images"]] == [False]


def test_card_statements_match_the_figures(demo_like):
    """Every level a card counts as failed by the failure rule is a failure marker at that
    level in the report's sensitivity figure, and every marker is a level the card counts."""
    import json

    from vio_gym.report import analysis
    from vio_gym.report.figures import sensitivity_figure

    with ResultStore(demo_like) as st:
        rows = st.rows()
    curves = analysis.curves(rows, "oat", "penalised_rmse")
    for path in sorted((demo_like / "cards").glob("*.json")):
        card = json.loads(path.read_text())
        for p in card["parameters"]:
            (c,) = [c for c in curves[p["parameter"]] if c.label == card["label"]]
            fig = sensitivity_figure({p["parameter"]: [c]}, metric="penalised_rmse", layout=[p["parameter"]])
            ax = fig.axes[0]
            marked = {float(x) for coll in ax.collections if coll.get_gid() in ("failed", "never-initialised")
                      for x, _ in coll.get_offsets()}
            by_rule = {float(lv["level"]) for lv in p["levels"]
                       if any(r.startswith(("lost", "never initialised", "crash", "divergence"))
                              for r in lv["reasons"])}
            assert marked == by_rule, (card["label"], p["parameter"], marked, by_rule)
            # the first failing level each side is one the card found not tolerated
            for side in ("below", "above"):
                if p[side]["reached"]:
                    (lv,) = [lv for lv in p["levels"] if lv["level"] == p[side]["failing"]]
                    assert lv["passed"] < lv["runs"]
