"""``docs/testing.md`` is run: every ``python`` block, in order, in one namespace."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "testing.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


def test_the_testing_page_exists_and_covers_its_topics():
    text = DOC.read_text(encoding="utf-8")
    for topic in ("assert_tracks", "strategies", "pytest_plugin", "shrink", "What it costs"):
        assert topic in text, topic
    assert len(python_blocks(text)) >= 8


def test_every_code_block_of_the_testing_page_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # nothing the page writes lands in the repository
    namespace: dict = {"__name__": "docs_testing"}
    for i, block in enumerate(python_blocks(DOC.read_text(encoding="utf-8"))):
        try:
            exec(compile(block, f"{DOC.name} block {i}", "exec"), namespace)  # noqa: S102 - our own page
        except Exception as exc:  # pragma: no cover - the message says which block broke
            raise AssertionError(f"docs/testing.md block {i} failed: {type(exc).__name__}: {exc}\n{block}") from exc
    # the shrinking section found the boundary it says it finds
    assert 0.7 < namespace["shrunk"][0]["angle"] <= 0.72
