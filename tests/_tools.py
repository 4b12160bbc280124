"""Tools installed with the project (console scripts of the test extra), found the way a
fresh clone's ``make test`` can: next to the interpreter running the tests, since the
suite runs as ``.venv/bin/python -m pytest`` with no venv activated (PATH may not have it)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest


def installed_tool(name: str) -> str:
    """The path of console script ``name`` installed beside ``sys.executable`` (else on
    PATH). A tool of the test extra that is missing fails the test: a skip would hide a
    missing install step."""
    here = Path(sys.executable).parent / name
    if here.is_file():
        return str(here)
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed next to {sys.executable} nor on PATH "
                    "(it comes with the test extra: pip install -e '.[test]')")
    return found
