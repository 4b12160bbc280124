"""docs/data.md's CERBERUS route, run as written: the commands and the Python block are
parsed from the document, so the document cannot drift from what works.

The route: ``vio-gym synth tunnel --layout cerberus`` (a fresh archive, its defaults),
``vio-gym cerberus list``, ``vio-gym cerberus segments`` with the rule scaled to the
archive (its printed catalog must be the document's, line for line), ``vio-gym run msckf
cerberus/seq0`` with that rule as ``-o rule=…``, then the same from Python (the pair a
run reads, an ATE). It writes the default 360x270 archive, so it is slow (about 30 s of
CPU); the parse check is quick.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "data.md"
SECTION = "### A CERBERUS-faithful archive for tests"


def route() -> tuple[list[tuple[list[str], list[str]]], str]:
    """``([(argv, expected output lines), ...], python block)`` of the section's route."""
    text = DOC.read_text(encoding="utf-8")
    assert SECTION in text, f"{DOC.name} lost its section {SECTION!r}"
    section = text[text.index(SECTION):]
    section = section[: section.index("\n## ")] if "\n## " in section else section
    console = re.search(r"```console\n(.*?)```", section, re.S)
    python = re.search(r"```python\n(.*?)```", section, re.S)
    assert console and python, "the route's console and python blocks are missing"
    steps: list[tuple[list[str], list[str]]] = []
    for line in console.group(1).splitlines():
        if line.startswith("$ "):
            steps.append((shlex.split(line[2:]), []))
        elif line.strip():
            assert steps, f"output before the first command: {line!r}"
            steps[-1][1].append(line)
    return steps, python.group(1)


def test_the_route_is_the_documented_one():
    """The route holds the verbs the task documents, in order, on one archive folder."""
    steps, python = route()
    verbs = [argv[:3] for argv, _ in steps]
    assert verbs == [["vio-gym", "synth", "tunnel"], ["vio-gym", "cerberus", "list"],
                     ["vio-gym", "cerberus", "segments"], ["vio-gym", "run", "msckf"]]
    out = steps[0][0][steps[0][0].index("--out") + 1]
    assert all(out in argv or f"archive={out}" in argv for argv, _ in steps[1:])
    assert f'archive="{out}"' in python
    assert steps[2][1][-1].endswith("min in total")  # the catalog the segments verb prints


def run_route(tmp_path: Path) -> str:
    steps, python = route()
    env = os.environ | {"VIO_GYM_CACHE": str(tmp_path / "cache")}
    env.pop("VIO_GYM_CERBERUS", None)
    for argv, expected in steps:
        assert argv[0] == "vio-gym"
        proc = subprocess.run([sys.executable, "-m", "vio_gym.cli", *argv[1:]], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, f"{shlex.join(argv)}: {proc.stderr}"
        if expected:
            assert proc.stdout.splitlines() == expected, f"{shlex.join(argv)} prints otherwise:\n{proc.stdout}"
        if argv[1] == "run":
            assert "outcome    ok" in proc.stdout and "truth      interpolated" in proc.stdout, proc.stdout
            ate = float(re.search(r"ATE\s+([0-9.]+) m", proc.stdout).group(1))
            assert 0.001 < ate < 0.03, proc.stdout  # the document: about 1.4 cm, bounded below 3 cm
    printed = io.StringIO()
    cwd = Path.cwd()
    os.chdir(tmp_path)
    try:
        with contextlib.redirect_stdout(printed):
            exec(compile(python, f"{DOC.name} (python block)", "exec"), {})
    finally:
        os.chdir(cwd)
    return printed.getvalue()


def check_python_output(printed: str) -> None:
    cams, ate = printed.strip().splitlines()
    assert cams == "['/alphasense_driver_ros/cam0', '/alphasense_driver_ros/cam1']"  # the pair a run reads
    assert 0.001 < float(ate) < 0.03


@pytest.mark.slow
def test_the_documented_route_exactly_as_written(tmp_path, monkeypatch):
    monkeypatch.setenv("VIO_GYM_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("VIO_GYM_CERBERUS", raising=False)
    check_python_output(run_route(tmp_path))
