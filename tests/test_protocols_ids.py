"""Protocol kinds as modules changed nothing: every scenario of ``scenarios/`` (as it was
when the fixture was recorded, with the scenario parser before the split, commit 6d25c62)
expands to the same runs with the same ids, the same design points and the same summary.

The fixture ``tests/test_protocols_ids.json`` holds the scenario files' text and, per
scenario, the run count and digests of the ordered run ids, of :meth:`Scenario.design_runs`
and of :func:`scenario_summary`. The files are written to a temporary folder and parsed
there, so later edits of ``scenarios/`` do not make this test fail.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pytest

from vio_gym.errors import VioGymError

FIXTURE = Path(__file__).with_name("test_protocols_ids.json")


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def digest_scenario(path: Path) -> dict[str, Any] | None:
    """Run count and digests of a scenario's expansion, or None if it is no scenario."""
    from vio_gym.sweep.scenario import load_scenario, scenario_summary

    try:
        s = load_scenario(path, check_estimators=False)
    except VioGymError as exc:
        if "unknown key" in exc.message and not exc.field.startswith(("protocols", "sequences", "estimators")):
            return None  # a claims or rig file, not a scenario
        raise
    ids = [r.run_id for r in s.expand()]
    summary = scenario_summary(s)
    summary.pop("path")
    return {
        "runs": len(ids),
        "first": ids[:3],
        "ids": _sha("\n".join(ids)),
        "designs": _sha(json.dumps(s.design_runs(), sort_keys=True)),
        "summary": _sha(json.dumps(summary, sort_keys=True, default=str)),
    }


def _fixture() -> dict[str, Any]:
    return json.loads(FIXTURE.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def copied(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("scenarios_copy")
    for rel, text in _fixture()["files"].items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text, encoding="utf-8")
    return root


@pytest.mark.parametrize("rel", sorted(_fixture()["expected"]))
def test_same_runs_same_ids(rel: str, copied: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(copied)  # relative paths in the scenarios resolve as in the repository
    expected = _fixture()["expected"][rel]
    got = digest_scenario(Path(rel))
    assert got is not None
    assert got["runs"] == expected["runs"]
    assert got["first"] == expected["first"]
    assert got["ids"] == expected["ids"]
    assert got["designs"] == expected["designs"]
    assert got["summary"] == expected["summary"]


def test_fixture_covers_every_kind() -> None:
    """The recorded scenarios use every protocol kind the parser knew (so each module's
    expansion is compared with the old branch)."""
    import yaml

    kinds = set()
    for rel, text in _fixture()["files"].items():
        data = yaml.safe_load(text)
        if rel in _fixture()["expected"]:
            kinds |= {p.get("kind") for p in data["protocols"].values()}
    assert {"oat", "grid", "list", "morris", "sobol"} <= kinds
