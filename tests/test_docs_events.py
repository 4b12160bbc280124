"""``docs/events.md`` is run: every ``python`` block, in order, in one namespace."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "events.md"
SECTIONS = ("Schedules", "Event metrics", "Real-time playback", "Searches over time and the Adversary")


def python_blocks(text: str) -> list[tuple[str, str]]:
    """``(section, code)`` of every python block, in page order."""
    out = []
    section = ""
    for m in re.finditer(r"^## ([^\n]+)$|^```python\n(.*?)^```", text, re.S | re.M):
        if m.group(1) is not None:
            section = m.group(1).strip()
        else:
            out.append((section, m.group(2)))
    return out


def test_the_events_page_has_its_sections():
    text = DOC.read_text(encoding="utf-8")
    heads = [h.strip() for h in re.findall(r"^## ([^\n]+)$", text, re.M)]
    for s in SECTIONS:
        assert s in heads, s
    assert any(sec == "Schedules" for sec, _ in python_blocks(text))


def test_every_code_block_of_the_events_page_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # nothing the page writes lands in the repository
    namespace: dict = {"__name__": "docs_events"}
    for i, (section, block) in enumerate(python_blocks(DOC.read_text(encoding="utf-8"))):
        try:
            exec(compile(block, f"{DOC.name} block {i}", "exec"), namespace)  # noqa: S102 - our own page
        except Exception as exc:  # pragma: no cover - the message says which block broke
            raise AssertionError(
                f"docs/events.md block {i} (section {section!r}) failed: {type(exc).__name__}: {exc}\n{block}"
            ) from exc
