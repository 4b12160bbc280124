"""A fresh install and a fresh clone: the wheel carries every data file the code reads,
and nothing in the tree names a path of this machine.

The wheel is built from the tree and installed (not editable) into a new venv outside
the repository; from a folder outside the repository it lists every shipped external
spec and runs a scenario that says ``levels: paper`` (see ``tests/_venvs.py`` for how the
venv gets its dependencies offline).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from _venvs import ROOT, build_wheel, clean_env, make_venv, pip_install, session_dir

SCENARIO = """\
name: installed
sequences:
  - id: synthetic/tunnel
    options: {duration: 1.0}
estimators: [gt_replay]
levels: paper                 # the bundled level tables, from a folder outside the repository
baseline: false
protocols:
  oat:
    kind: oat
    parameters:
      f: {levels: [0.95, 1.05]}
      b_a: {levels: [-1.0]}
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    wheel = build_wheel(session_dir(tmp_path_factory))
    python = make_venv(tmp_path_factory.mktemp("wheel_venv") / "venv")
    pip_install(python, wheel)
    return python


@pytest.mark.slow
def test_the_wheel_ships_every_spec_and_the_bundled_scenarios(installed, tmp_path):
    import zipfile

    names = zipfile.ZipFile(build_wheel(session_dir_of(installed))).namelist()
    shipped = sorted(p.name for p in (ROOT / "adapters" / "external" / "specs").glob("*.yaml"))
    assert shipped and all(f"vio_gym_adapters/external/specs/{n}" in names for n in shipped)
    assert "vio_gym/scenarios/levels/paper.yaml" in names
    for p in (ROOT / "scenarios").glob("*.yaml"):
        assert f"vio_gym/scenarios/{p.name}" in names
    where = subprocess.run([str(installed), "-c", "import vio_gym, vio_gym_adapters; print(vio_gym.__file__);"
                            "print(vio_gym_adapters.__file__)"], capture_output=True, text=True, cwd=tmp_path,
                           env=clean_env(), check=True).stdout.split()
    venv = installed.parent.parent
    assert all(Path(w).resolve().is_relative_to(venv.resolve()) for w in where), where  # not the tree
    listed = subprocess.run([str(installed.parent / "vio-gym"), "list", "estimators"], capture_output=True,
                            text=True, cwd=tmp_path, env=clean_env(), timeout=300)
    assert listed.returncode == 0, listed.stderr
    assert "spec not found" not in listed.stdout
    for name in ("openvins", "schurvins", "airslam", "orbslam3_upstream"):
        line = next(ln for ln in listed.stdout.splitlines() if ln.startswith(name))
        assert "spec not found" not in line, line


@pytest.mark.slow
def test_an_installed_vio_gym_runs_a_scenario_with_levels_paper_from_outside_the_tree(installed, tmp_path):
    outside = Path(tempfile.mkdtemp(prefix="vio_gym_outside_"))
    try:
        assert not outside.resolve().is_relative_to(ROOT)
        (outside / "mine.yaml").write_text(SCENARIO)
        cli = str(installed.parent / "vio-gym")
        run = subprocess.run([cli, "sweep", "mine.yaml", "--out", "out", "--workers", "1", "--quiet"],
                             capture_output=True, text=True, cwd=outside, env=clean_env(), timeout=600)
        assert run.returncode == 0, run.stderr
        assert "3 runs: 0 already finished, 3 run now (0 failed, 0 errors)" in run.stdout
        table = subprocess.run([cli, "results", "out"], capture_output=True, text=True, cwd=outside,
                               env=clean_env(), timeout=300)
        assert table.returncode == 0 and table.stdout.count(" ok ") + table.stdout.count(" ok\n") >= 1
        dry = subprocess.run([cli, "sweep", "smoke", "--dry-run"], capture_output=True, text=True, cwd=outside,
                             env=clean_env(), timeout=300)  # a bundled scenario by its name
        assert dry.returncode == 0 and re.search(r"^\d+ runs \(", dry.stdout, re.M), dry.stderr
    finally:
        import shutil

        shutil.rmtree(outside, ignore_errors=True)


def session_dir_of(python: Path) -> Path:
    """The folder holding the session's wheel (the venv's sibling ``vio_gym_packaging``)."""
    for parent in python.parents:
        cand = parent / "vio_gym_packaging"
        if cand.is_dir():
            return cand
        cand = parent.parent / "vio_gym_packaging"
        if cand.is_dir():
            return cand
    raise AssertionError("no session folder")


def _machine_paths() -> list[str]:
    """Absolute paths that exist only on this machine: the folders above the repository
    (not the generic top-level ones every Linux has), the home folder, and the base
    interpreter's prefix when it is not a system one."""
    generic = {"/", "/tmp", "/usr", "/opt", "/var", "/home", "/root", "/srv", "/mnt", "/media", "/etc"}
    out = set()
    for p in [ROOT, *ROOT.parents]:
        if str(p) not in generic:
            out.add(str(p))
    home = str(Path.home())
    if home not in generic:
        out.add(home)
    for prefix in {sys.base_prefix, sys.prefix}:
        if not prefix.startswith(("/usr", "/opt/homebrew")) and prefix not in generic:
            out.add(prefix)
    return sorted(out, key=len, reverse=True)


def test_no_file_of_the_tree_names_a_path_of_this_machine():
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True)
    if files.returncode != 0:
        pytest.skip("not a git checkout")
    # an absolute path of this machine: one of its folders as a path prefix (followed by
    # '/' or the end of the path), not as a substring of a longer name
    needles = [re.compile(re.escape(p) + r"(?=/|[\s'\"`)\]]|$)") for p in _machine_paths()]
    # a user's home on any machine (spelt in two parts, so this line is not one)
    static = re.compile("/" + r"home/[a-z_][a-z0-9_-]*/")
    found = []
    for rel in filter(None, files.stdout.split("\0")):
        if rel == "bench/RESULTS.md":
            continue  # a record of what ran, written by the benches (see its sections)
        path = ROOT / rel
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        for n, line in enumerate(text.splitlines(), start=1):
            if static.search(line) or any(rx.search(line) for rx in needles):
                found.append(f"{rel}:{n}: {line.strip()[:120]}")
    assert not found, "paths of this machine in the tree:\n" + "\n".join(found)


def test_the_machine_path_check_would_catch_one(tmp_path):
    paths = _machine_paths()
    assert paths, "no machine-specific folder found above the repository"
    line = f'evo = "{paths[-1]}/venv/bin/evo_ape"'
    rx = re.compile(re.escape(paths[-1]) + r"(?=/|[\s'\"`)\]]|$)")
    assert rx.search(line)
    assert os.path.isabs(paths[-1])
