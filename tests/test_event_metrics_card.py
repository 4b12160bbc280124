"""The card's event statements say only what the runs' event columns show (issue 29)."""

from __future__ import annotations

from vio_gym.card.events import ANCHOR, event_statements, html_section, markdown_section

BUMP = "ExtrinsicRotationError angle 1.5 deg at 10 s"
BURST = "Occlusion rate 0.6 at 10 s for 3 s"


def row(run_id: str, status: str = "ok", **event) -> dict:
    return {"run_id": run_id, "status": status, **{f"event0_{k}": v for k, v in event.items()}}


def test_recovers_within_the_slowest_recovery():
    rows = [row("a", label=BUMP, outcome="recovered", recovery_time=2.1, growth_2s=0.05, offset_position=0.03,
                offset_heading=-0.4, reinitialisations=0),
            row("b", label=BUMP, outcome="recovered", recovery_time=1.2, growth_2s=0.02, offset_position=0.01,
                offset_heading=0.2, reinitialisations=0),
            row("c", label=BUMP, outcome="unaffected", recovery_time=0.0, growth_2s=0.01)]
    (s,) = event_statements(rows)
    assert s.text.startswith(f"Recovers from {BUMP} within 2.1 s (3 of 3 runs")
    assert "lasting offset up to 0.03 m and 0.4 deg of heading" in s.text
    assert s.anchor == ANCHOR and s.run_ids == ("a", "b", "c")


def test_does_not_recover_names_failures_and_ignores_unreached_runs():
    rows = [row("a", status="failed", label=BURST, outcome="failed", failure_after=1.3, failure_reason="lost"),
            row("b", label=BURST, outcome="does not recover"),
            row("c", label=BURST, outcome="recovered", recovery_time=3.4),
            row("d", status="failed", label=BURST, outcome="not reached"),
            row("e", status="error", label=BURST, outcome="failed")]
    (s,) = event_statements(rows)
    assert s.text.startswith(f"Does not recover from {BURST} on 2 of 3 runs: 1 failed (lost) 1.3 s after the onset")
    assert "1 tracked on with the error rate above its bound" in s.text
    assert "1 recovered within 3.4 s" in s.text
    assert "1 run ended or had lost track before the onset" in s.text
    assert "e" not in s.run_ids  # a harness error is no evidence


def test_unaffected_and_no_evidence():
    rows = [row("a", label=BUMP, outcome="unaffected", growth_2s=0.004),
            row("b", label=BURST, outcome="not reached")]
    s_bump, s_burst = sorted(event_statements(rows), key=lambda s: s.text)[::-1]
    assert s_burst.text.startswith(f"No evidence about {BURST}")
    assert s_bump.text.startswith(f"Unaffected by {BUMP}")
    md = "\n".join(markdown_section([s_bump, s_burst]))
    assert f'<a id="{ANCHOR}"></a>' in md and "`a`" in md
    assert "id='events'" in "".join(html_section([s_bump]))


def test_runs_without_events_make_no_statement():
    assert event_statements([{"run_id": "a", "status": "ok", "ate_rmse": 0.1}]) == []
    assert markdown_section([]) == [] and html_section([]) == []
