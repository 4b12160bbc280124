"""Fresh virtual environments with a regular (non-editable) install, for the packaging
tests: a wheel built from the tree, installed with pip as a user installs from an index.

The dependencies (numpy, scipy, gymnasium, ...) are not downloaded again: the new venv
reads them from the test venv's site-packages through a ``.pth`` path line (a plain path
entry, so that folder's own ``.pth`` files -- the editable install's finder among them --
are not run; vio_gym itself comes from the wheel in the new venv, whose metadata is found
first). Everything else is the ordinary pip flow, offline.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900, **kw)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def clean_env(**extra: str) -> dict[str, str]:
    """The environment without anything that would put the repository or the test venv
    on a child's import path."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(extra)
    return env


def source_tree(dest: Path) -> Path:
    """A copy of the repository's files (tracked and new, not ignored), so a build never
    writes ``build/`` or ``*.egg-info`` into the working tree."""
    files = _run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT).stdout
    for rel in filter(None, files.split("\0")):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    return dest


def build_wheel(shared: Path) -> Path:
    """The vio-gym wheel built from the tree, once per test session (shared by xdist
    workers through a lock in ``shared``)."""
    shared.mkdir(parents=True, exist_ok=True)
    with open(shared / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        wheels = sorted((shared / "dist").glob("vio_gym-*.whl"))
        if wheels:
            return wheels[0]
        tree = source_tree(shared / "src")
        _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
              "-w", str(shared / "dist"), str(tree)], env=clean_env())
        return sorted((shared / "dist").glob("vio_gym-*.whl"))[0]


def make_venv(path: Path) -> Path:
    """A new venv at ``path`` whose dependencies come from the test venv; its python."""
    _run([sys.executable, "-m", "venv", "--without-pip", str(path)], env=clean_env())
    python = path / "bin" / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    Path(purelib, "vio_gym_test_dependencies.pth").write_text("\n".join(deps) + "\n")
    return python


def pip_install(python: Path, *targets: str | Path, build_isolation: bool = False) -> None:
    """``pip install --no-deps --no-index TARGETS`` into ``python``'s venv (pip of the test
    venv, driving the new interpreter)."""
    cmd = [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q"]
    if not build_isolation:
        cmd.append("--no-build-isolation")
    _run(cmd + [str(t) for t in targets], env=clean_env())


def session_dir(tmp_path_factory) -> Path:
    """A folder shared by every xdist worker of this test session (and by no other session)."""
    base = tmp_path_factory.getbasetemp()
    return (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "vio_gym_packaging"
